"""``fgposer info``: the versions, the body model, the methods and noise profiles."""

from __future__ import annotations

import argparse
import json
import platform
from importlib.metadata import PackageNotFoundError, version

import fgposer

_DEPENDENCIES = ("numpy", "gtsam", "opencv-python-headless", "onnxruntime", "rerun-sdk",
                 "tomli-w")


def add_parser(subparsers, parents) -> None:
    info = subparsers.add_parser("info", help="print versions and the body model")
    info.add_argument("--height", type=float, default=1.75, metavar="M",
                      help="subject height in metres for the body model (default 1.75)")
    info.add_argument("--json", action="store_true", help="print machine-readable JSON")
    info.set_defaults(func=run)


def _versions() -> dict[str, str]:
    out = {"fgposer": fgposer.__version__, "python": platform.python_version()}
    for name in _DEPENDENCIES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def _body_summary(height_m: float) -> dict:
    import numpy as np

    from fgposer.body import LAYOUTS, Skeleton, forward_kinematics
    from fgposer.imu import available_sensor_layouts, load_sensor_layout

    skel = Skeleton.from_height(height_m)
    T = np.eye(4)
    T[2, 3] = skel.standing_root_height()
    pose = forward_kinematics(skel, T, skel.zero_pose())
    joints = []
    for j, name in enumerate(skel.joint_names):
        dofs = skel.dof_slices[j]
        joints.append({
            "name": name,
            "parent": skel.joint_names[skel.parents[j]] if skel.parents[j] >= 0 else None,
            "kind": skel.joint_kind[j],
            "from_parent_m": round(float(np.linalg.norm(skel.offsets[j])), 4),
            "tpose_world_m": [round(float(v), 4) for v in pose.p_world_joint[j]],
            "dof": {
                skel.dof_names[d][len(name) + 1:]: [round(float(v), 1)
                                                     for v in np.rad2deg(skel.rom_rad[d])]
                for d in range(dofs.start, dofs.stop)
            },
        })
    return {
        "height_m": height_m,
        "joints": skel.n_joints,
        "dof": skel.n_dof,
        "root_dof": 6,
        "skeleton": joints,
        "keypoint_layouts": {name: layout.n for name, layout in LAYOUTS.items()},
        "sensor_layouts": {name: len(load_sensor_layout(name))
                           for name in available_sensor_layouts()},
    }


def _methods_summary() -> dict[str, str]:
    """Each method preset (configs/methods, discovered) -> its backend and solver."""
    from fgposer.estimator.methods import available_methods, load_method

    out = {}
    for name in available_methods():
        m = load_method(name)
        out[name] = f"{m.backend}, {m.solver}" + (f", lag {m.lag}" if m.temporal else "")
    return out


def run(args: argparse.Namespace) -> int:
    from fgposer.sim.noise import available_noise_profiles

    versions = _versions()
    body = _body_summary(args.height)
    methods = _methods_summary()
    noise = available_noise_profiles()
    if args.json:
        print(json.dumps({"versions": versions, "body": body, "methods": methods,
                          "noise_profiles": noise}, indent=2))
        return 0
    print("fgposer " + versions.pop("fgposer"))
    for name, ver in versions.items():
        print(f"  {name:24s} {ver}")
    print(f"\nbody model for a {body['height_m']:.2f} m subject: {body['joints']} joints, "
          f"{body['dof']} joint DoF + {body['root_dof']} root DoF (zero angles = T-pose)")
    print(f"  {'joint':12s} {'parent':12s} {'kind':7s} {'from parent m':>13s}  DoF [ROM deg]")
    for joint in body["skeleton"]:
        dofs = ", ".join(f"{d} [{lo:g}, {hi:g}]" for d, (lo, hi) in joint["dof"].items())
        print(f"  {joint['name']:12s} {joint['parent'] or '-':12s} {joint['kind']:7s} "
              f"{joint['from_parent_m']:13.3f}  {dofs or '(6-DoF root pose)'}")
    print("\nkeypoint layouts: " + ", ".join(f"{k} ({n})"
                                             for k, n in body["keypoint_layouts"].items()))
    print("sensor layouts:   " + ", ".join(f"{k} ({n} IMUs)"
                                             for k, n in body["sensor_layouts"].items()))
    print("methods:          " + ", ".join(f"{k} ({v})" for k, v in methods.items()))
    print("noise profiles:   " + ", ".join(noise))
    return 0
