"""Faults survived, with numbers: the bench's walk and one CMU clip, each fault of
``fgposer.sim.faults.FAULTS`` injected mid-take, one at a time.

    .venv/bin/python tools/reliability.py -o reliability-out [--quick]
        [--data ../shared/data] [--bvh CLIP.bvh] [--methods fixed-lag,full]

Each take is simulated as the bench does (``fgposer.bench.suite``'s first walk: 60 s, or
20 s with ``--quick``; seed 1, the realistic noise profile, 13 IMUs ``totalcapture13``, one
camera), calibrated once on the undisturbed take, and run by every method on the undisturbed
take and on each faulted one with that calibration (every fault starts after the protocol).
Per fault and method: the frames newly flagged (against the undisturbed run), the peak
per-frame global error from the fault's start to 2 s after its end (the undisturbed run's
peak there beside it; for a fault on an IMU, its bone's orientation error too), and the
recovery time (``fgposer.sim.faults.recovery_time_s``: from the fault's end until the
per-frame error is within max(20 %, 1 cm) of the undisturbed run's and stays there for 0.5 s;
target <= 1 s). Writes ``reliability.md`` (printed too) and
``reliability.json`` (the numbers and the per-frame error curves) to the output folder.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from fgposer.bench import suite
from fgposer.body import forward_kinematics
from fgposer.estimator.methods import load_method
from fgposer.estimator.results import truth_frames
from fgposer.flags import FLAG_NAMES, Flag
from fgposer.imu import load_sensor_layout
from fgposer.metrics import orientation_errors_deg
from fgposer.pipeline import estimate_methods, load_motion
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.faults import FAULTS, frame_errors_cm, mid_take_start_s, recovery_time_s
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams

SEED, NOISE, SENSORS, CAMERAS = 1, "realistic", "totalcapture13", 1
TARGET_S = 1.0  # recovery target
PEAK_AFTER_S = 2.0  # the peak is taken from the fault's start to this long after its end
CMU_CLIP = "walk_start_stop_cmu131_01.bvh"  # the longest walking clip (8.3 s)


def takes(args):
    """(label, motion) for the bench's walk and the CMU clip."""
    seq = suite(args.data, quick=args.quick, seed=SEED)[0]
    _, path, seconds = seq.motion.split(":")  # "walk:<path>:<seconds>", as the bench reads it
    yield seq.name, load_motion("walk", walk=WalkParams(path=path, duration_s=float(seconds)))[0]
    bvh = Path(args.bvh) if args.bvh else Path(args.data) / "bvh" / CMU_CLIP
    if bvh.is_file():
        yield bvh.stem, load_motion(str(bvh))[0]
    else:
        print(f"no CMU clip at {bvh}: the walk only", file=sys.stderr)


def new_flags(flags: np.ndarray, baseline: np.ndarray) -> dict[str, int]:
    """Frames carrying each flag that the undisturbed run's frame at that time lacks."""
    fresh = flags & ~baseline
    return {name: int(((fresh & bit) > 0).sum()) for bit, name in FLAG_NAMES.items()
            if ((fresh & bit) > 0).any()}


def nearest(t_query: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Index into t_s (increasing) of the nearest time to each of t_query."""
    j = np.clip(np.searchsorted(t_s, t_query), 1, len(t_s) - 1)
    return np.where(np.abs(t_s[j - 1] - t_query) <= np.abs(t_s[j] - t_query), j - 1, j)


def errors_cm(est, rec) -> np.ndarray:
    """(F,) the estimate's per-frame global error (online poses), cm."""
    return frame_errors_cm(rec, est.skeleton, est.t_s, est.T_online, est.q_online)


def bone_errors_deg(est, rec, segment: str, T=None, q=None) -> np.ndarray:
    """(F,) orientation error, deg, of the bone ``segment`` (online poses, or T, q)."""
    skel = est.skeleton
    idx = truth_frames(rec, est.t_s)
    bone = skel.joint_index(segment)
    R_est = forward_kinematics(skel, est.T_online if T is None else T,
                               est.q_online if q is None else q).R_world_joint[:, [bone]]
    R_true = forward_kinematics(skel, rec.truth.T_world_pelvis[idx],
                                rec.truth.joint_angles[idx]).R_world_joint[:, [bone]]
    return orientation_errors_deg(R_est, R_true)[:, 0]


def score(est, rec, base: dict, start_s: float, end_s: float, sensor: str | None) -> dict:
    """One faulted run against the undisturbed run of the same method (``base``: its times,
    errors, flags and poses); ``sensor``: the IMU the fault hits, if one."""
    err = errors_cm(est, rec)
    j = nearest(est.t_s, base["t_s"])
    base_err = base["error_cm"][j]
    # Flags against the undisturbed run at the same time, but NO_KEYPOINTS against the same
    # camera frame (a clock step re-stamps the frames; the others keep every frame's time).
    by_time = base["flags"][j]
    by_frame = base["flags"] if len(est.t_s) == len(base["t_s"]) else by_time
    base_flags = (by_frame & Flag.NO_KEYPOINTS) | (by_time & ~Flag.NO_KEYPOINTS)
    window = (est.t_s >= start_s) & (est.t_s <= end_s + PEAK_AFTER_S)
    recovery = recovery_time_s(est.t_s, err, base_err, end_s)
    bone = {}
    if sensor is not None:
        segment = rec.imus[sensor].segment
        bone_err = bone_errors_deg(est, rec, segment)
        base_bone = bone_errors_deg(est, rec, segment, base["T"][j], base["q"][j])
        bone = {"bone": segment, "bone_peak_deg": float(bone_err[window].max()),
                "bone_peak_undisturbed_deg": float(base_bone[window].max())}
    return {
        "new_flags": new_flags(est.flags, base_flags),
        "peak_cm": float(err[window].max()),
        "peak_undisturbed_cm": float(base_err[window].max()),
        **bone,
        "mean_after_cm": float(err[est.t_s >= end_s].mean()),
        "mean_after_undisturbed_cm": float(base_err[est.t_s >= end_s].mean()),
        "recovery_s": None if np.isnan(recovery) else recovery,
        "t_s": np.round(est.t_s, 4).tolist(),
        "error_cm": np.round(err, 2).tolist(),
    }


def run_take(label: str, motion, methods: list[str]) -> dict:
    sim = simulate(motion, load_sensor_layout(SENSORS), cameras_for_motion(motion, CAMERAS),
                   load_noise_profile(NOISE), SEED)
    rec = sim.recording
    configs = [load_method(m) for m in methods]
    tic = time.perf_counter()
    estimates, calibration = estimate_methods(rec, configs, motion.skeleton)
    print(f"{label}: undisturbed, {time.perf_counter() - tic:.0f} s", file=sys.stderr)
    out = {"take": label, "duration_s": float(rec.duration_s), "faults": {}, "methods": {}}
    for m, est in zip(methods, estimates, strict=True):
        err = errors_cm(est, rec)
        out["methods"][m] = {"t_s": est.t_s, "error_cm": err, "flags": est.flags,
                             "T": est.T_online, "q": est.q_online,
                             "global_mpjpe_cm": float(err.mean())}
    for name, fault in FAULTS.items():
        start = mid_take_start_s(rec, fault.duration_s)
        end = start + fault.duration_s
        faulted = fault.apply(rec, start)
        tic = time.perf_counter()
        runs, _ = estimate_methods(faulted, configs, motion.skeleton, calibration)
        print(f"{label}: {name}, {time.perf_counter() - tic:.0f} s", file=sys.stderr)
        out["faults"][name] = {
            "summary": fault.summary, "start_s": start, "end_s": end,
            "methods": {m: score(est, faulted, out["methods"][m], start, end,
                                 fault.params.get("sensor"))
                        for m, est in zip(methods, runs, strict=True)}}
    for doc in out["methods"].values():  # JSON-able
        del doc["T"], doc["q"]
        for key in ("t_s", "error_cm", "flags"):
            doc[key] = np.round(doc[key], 4).tolist()
    return out


def _flags_cell(flags: dict[str, int]) -> str:
    return ", ".join(f"{name} {n}" for name, n in flags.items()) or "none"


def markdown(take: dict) -> str:
    lines = [f"### {take['take']} ({take['duration_s']:.1f} s)\n",
             "Undisturbed global MPJPE (online): " + ", ".join(
                 f"{m} {doc['global_mpjpe_cm']:.1f} cm" for m, doc in take["methods"].items())
             + ".\n",
             "| fault | window s | method | new flags (frames) | peak cm (undisturbed) "
             "| its bone's peak deg (undisturbed) | recovery s | <= 1 s? |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, f in take["faults"].items():
        window = (f"{f['start_s']:.2f}-{f['end_s']:.2f}" if f["end_s"] > f["start_s"]
                  else f"from {f['start_s']:.2f}")
        for m, r in f["methods"].items():
            rec_s = r["recovery_s"]
            bone = (f"{r['bone']} {r['bone_peak_deg']:.1f} ({r['bone_peak_undisturbed_deg']:.1f})"
                    if "bone" in r else "-")
            lines.append(
                f"| {name} | {window} | {m} | {_flags_cell(r['new_flags'])} "
                f"| {r['peak_cm']:.1f} ({r['peak_undisturbed_cm']:.1f}) | {bone} "
                f"| {'not recovered' if rec_s is None else f'{rec_s:.2f}'} "
                f"| {'yes' if rec_s is not None and rec_s <= TARGET_S else 'no'} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", default="reliability-out", help="output folder")
    parser.add_argument("--quick", action="store_true", help="the bench's quick walk (20 s)")
    parser.add_argument("--data", default="../shared/data", help="the shared data folder")
    parser.add_argument("--bvh", default=None, help=f"the CMU clip (default bvh/{CMU_CLIP})")
    parser.add_argument("--methods", default="fixed-lag,full")
    args = parser.parse_args()
    methods = args.methods.split(",")
    tic = time.perf_counter()
    docs = [run_take(label, motion, methods) for label, motion in takes(args)]
    print(f"all takes: {(time.perf_counter() - tic) / 60:.1f} min", file=sys.stderr)
    legend = "\n".join(f"- `{f.name}`: {f.summary}" for f in FAULTS.values())
    text = (f"Seed {SEED}, noise profile `{NOISE}`, {SENSORS} (13 IMUs), {CAMERAS} camera; "
            f"calibrated once on the undisturbed take; online estimates. Faults:\n\n{legend}"
            "\n\n" + "\n".join(markdown(d) for d in docs))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "reliability.md").write_text(text)
    (out / "reliability.json").write_text(json.dumps(docs))
    print(text)


if __name__ == "__main__":
    main()
