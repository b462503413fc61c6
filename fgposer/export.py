"""Results out: a run's poses as BVH (animation tools), TRC, MOT and STO (OpenSim).

A run folder (``fgposer run``) holds ``poses.npz``: the root poses and joint angles of the
online estimate (and the smoothed one for a window method) and the body model's dimensions.
:func:`load_run` reads them back; :func:`export` writes one format:

- ``bvh``: our skeleton with its rest offsets, root translation and per-joint Euler
  rotations, Y up, cm or m (:func:`fgposer.io.bvh.write_bvh`);
- ``trc``: the joint centres as OpenSim markers, Y up, m (:func:`fgposer.io.trc.write_trc`);
- ``mot``: joint angles in degrees with OpenSim coordinate names where ours map
  (:mod:`fgposer.io.mot`);
- ``sto``: the bones' orientations as an OpenSense quaternion table
  (:func:`fgposer.io.opensense.write_orientations_sto`).

docs/exports.md says how each opens in Blender, MotionBuilder, Unity and OpenSim.
"""

from __future__ import annotations

import dataclasses
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgposer.body import Skeleton, forward_kinematics
from fgposer.errors import FgposerError, MissingFileError
from fgposer.geometry import matrix_to_quat_wxyz

FORMATS = ("bvh", "trc", "mot", "sto")
SUFFIXES = {"bvh": ".bvh", "trc": ".trc", "mot": ".mot", "sto": "_orientations.sto"}


@dataclass(frozen=True, eq=False)
class RunPoses:
    """One estimate of a run: F frames.

    Attributes:
        skeleton: the body model the run estimated (its dimensions from poses.npz).
        t_s: (F,) s; T_world_pelvis: (F, 4, 4); q: (F, D) rad; which: "online" or
            "smoothed"; source: the poses.npz read.
    """

    skeleton: Skeleton
    t_s: np.ndarray
    T_world_pelvis: np.ndarray
    q: np.ndarray
    which: str
    source: Path

    @property
    def rate_hz(self) -> float:
        from fgposer.timing import sample_rate_hz

        return float(sample_rate_hz(self.t_s, fallback=60.0))


def load_run(run_dir: str | os.PathLike, smoothed: bool = False) -> RunPoses:
    """The online (or ``smoothed``) estimate of the run in ``run_dir``.

    FgposerError naming the file and the field for a folder that is not a run, a poses.npz
    without the smoothed estimate (a per-frame method has none), without the body model's
    dimensions (written before exports existed: run it again), or with non-finite poses.
    """
    run_dir = Path(run_dir)
    path = run_dir / "poses.npz"
    if not path.is_file():
        raise MissingFileError(f"{run_dir}: expected an fgposer run folder (with poses.npz, "
                               f"as `fgposer run` writes), found no {path.name}")
    which = "smoothed" if smoothed else "online"
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise FgposerError(f"{path}: cannot read as an npz archive ({exc})") from None
    if f"T_world_pelvis_{which}" not in data:
        hint = " (a per-frame method has no smoothed estimate: export it without --smoothed)" \
            if smoothed else ""
        raise FgposerError(f"{path}: no T_world_pelvis_{which}{hint}")
    for key in ("skeleton_offsets", "skeleton_height_m", "dof_names", "t_s",
                f"joint_angles_{which}"):
        if key not in data:
            raise FgposerError(f"{path}: no {key}; this run was written before fgposer could "
                               f"export it, run it again")
    skeleton = Skeleton.from_height(float(data["skeleton_height_m"]))
    if "skeleton_scales" in data:  # the proportions fitted to the hold (since issue 24)
        names = [str(n) for n in data.get("skeleton_scale_names", [])]
        scales = np.asarray(data["skeleton_scales"], dtype=float).ravel()
        if len(names) != len(scales) or not np.isfinite(scales).all() or (scales <= 0).any():
            raise FgposerError(f"{path}: skeleton_scales: expected a positive factor for each "
                               f"of skeleton_scale_names ({len(names)}), got {len(scales)}")
        try:
            skeleton = skeleton.with_body_scales(dict(zip(names, scales.tolist(), strict=True)))
        except FgposerError as exc:
            raise FgposerError(f"{path}: skeleton_scale_names: {exc}") from None
    offsets = np.asarray(data["skeleton_offsets"], dtype=float)
    if offsets.shape != skeleton.offsets.shape or not np.isfinite(offsets).all():
        raise FgposerError(f"{path}: skeleton_offsets: expected finite {skeleton.offsets.shape}"
                           f", got {offsets.shape}")
    if tuple(str(n) for n in data["dof_names"]) != skeleton.dof_names:
        raise FgposerError(f"{path}: dof_names: expected this fgposer's body model's "
                           f"{skeleton.n_dof} DoF, got {len(data['dof_names'])} others")
    skeleton = dataclasses.replace(skeleton, offsets=offsets)
    t_s = np.asarray(data["t_s"], dtype=float)
    T = np.asarray(data[f"T_world_pelvis_{which}"], dtype=float)
    q = np.asarray(data[f"joint_angles_{which}"], dtype=float)
    if T.shape != (len(t_s), 4, 4) or q.shape != (len(t_s), skeleton.n_dof) or not len(t_s):
        raise FgposerError(f"{path}: expected {len(t_s)} frames of T_world_pelvis_{which} "
                           f"(F, 4, 4) and joint_angles_{which} (F, {skeleton.n_dof}), got "
                           f"{T.shape} and {q.shape}")
    bad = ~(np.isfinite(T).all(axis=(1, 2)) & np.isfinite(q).all(axis=1))
    if bad.any():
        raise FgposerError(f"{path}: {which} poses not finite at {int(bad.sum())} frames "
                           f"(first: frame {int(np.flatnonzero(bad)[0])})")
    return RunPoses(skeleton, t_s, T, q, which, path)


def poses_of(est, smoothed: bool = False) -> RunPoses:
    """The online (or smoothed) poses of an Estimate, as :func:`load_run` reads them back."""
    which = "smoothed" if smoothed else "online"
    T, q = (est.T_smoothed, est.q_smoothed) if smoothed else (est.T_online, est.q_online)
    if T is None:
        raise FgposerError(f"method {est.method}: has no {which} estimate")
    return RunPoses(est.skeleton, np.asarray(est.t_s), T, q, which, Path("<estimate>"))


def parse_formats(text: str, flag: str = "--export") -> tuple[str, ...]:
    """``"bvh,trc"`` -> ("bvh", "trc"); FgposerError naming ``flag`` for an unknown one."""
    names = tuple(dict.fromkeys(f.strip().lower() for f in text.split(",") if f.strip()))
    bad = [f for f in names if f not in FORMATS]
    if not names or bad:
        raise FgposerError(f"{flag} {text!r}: expected formats among {', '.join(FORMATS)} "
                           f"separated by commas")
    return names


def export(poses: RunPoses, fmt: str, out: str | os.PathLike, unit: str = "cm") -> Path:
    """Write ``poses`` as ``fmt`` (:data:`FORMATS`) to the file ``out``; returns its path.
    ``unit`` applies to BVH lengths (m, cm or mm); TRC is in m."""
    from fgposer.io.bvh import write_bvh
    from fgposer.io.mot import write_mot
    from fgposer.io.opensense import OPENSIM_BODIES, write_orientations_sto
    from fgposer.io.trc import write_trc

    out = Path(out)
    if fmt not in FORMATS:
        raise FgposerError(f"format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    if not out.parent.is_dir():
        raise FgposerError(f"{out}: no folder {out.parent} to write it in")
    skel = poses.skeleton
    if fmt == "bvh":
        write_bvh(out, skel, poses.T_world_pelvis, poses.q, poses.rate_hz, unit=unit)
    elif fmt == "trc":
        pose = forward_kinematics(skel, poses.T_world_pelvis, poses.q)
        write_trc(out, skel.joint_names, poses.t_s, pose.p_world_joint)
    elif fmt == "mot":
        write_mot(out, skel, poses.t_s, poses.T_world_pelvis, poses.q)
    else:
        pose = forward_kinematics(skel, poses.T_world_pelvis, poses.q)
        quat = matrix_to_quat_wxyz(pose.R_world_joint)  # (F, J, 4)
        columns = {f"{OPENSIM_BODIES.get(name, name)}_imu": quat[:, j]
                   for j, name in enumerate(skel.joint_names)
                   if name in OPENSIM_BODIES}
        write_orientations_sto(out, poses.t_s, columns, poses.rate_hz)
    return out


def default_output(run_dir: str | os.PathLike, fmt: str, smoothed: bool) -> Path:
    """``RUN_DIR/poses_<online|smoothed><suffix>``, the file ``export`` writes without -o
    (and ``run --export`` writes in its folder)."""
    which = "smoothed" if smoothed else "online"
    return Path(run_dir) / f"poses_{which}{SUFFIXES[fmt]}"


def export_estimate(est, folder: str | os.PathLike, formats: tuple[str, ...],
                    unit: str = "cm") -> list[Path]:
    """Every format of ``formats`` for the online and (if any) smoothed estimate, into
    ``folder`` under :func:`default_output`'s names; returns the paths."""
    out = []
    for smoothed in (False, True):
        if smoothed and est.T_smoothed is None:
            continue
        poses = poses_of(est, smoothed)
        for fmt in formats:
            out.append(export(poses, fmt, default_output(folder, fmt, smoothed), unit))
    return out
