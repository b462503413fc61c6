"""The calibration hold's camera fit on every BVH clip: how well it fits, and why not.

    nice -n 10 .venv/bin/python tools/hold_fit_report.py [FOLDER ...] [--seed 1]
        [--fixed-lag N] [--limit N] [--match TEXT]

Each clip is retargeted with the calibration protocol in front (``pipeline.load_motion``),
simulated with 13 IMUs (totalcapture13), one camera (``cameras_for_motion``), realistic noise,
and calibrated three ways: as ``fgposer run`` does (``Skeleton.from_height(height)``, the
body's proportions fitted from the hold's keypoints), the same with the fit switched off
(``fit_body=False``: the height-based proportions, as before issue 24), and with the
simulated body itself (``motion.skeleton``). Per clip and way: the fit's RMS reprojection
error as a share of the image height, the pose chosen (the simulated hold is a T-pose), the
initial root position error against the truth, cm, and the heading error, deg; for the fitted
body, its scales. ``--fixed-lag N`` also runs fixed-lag on the first N clips, with and
without the body fit, and reports the global MPJPE (online, cm).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from fgposer.body import Skeleton
from fgposer.body.skeleton import BODY_SCALES, body_scales_between
from fgposer.errors import FgposerError
from fgposer.estimator.calibration import DOUBTFUL_REPROJECTION_SHARE, calibrate
from fgposer.geometry import yaw_of
from fgposer.imu import load_sensor_layout
from fgposer.pipeline import load_motion
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate


def _row(rec, calib, t_hold_truth) -> dict:
    q = calib.report["quality"]
    T_true = rec.truth.T_world_pelvis[t_hold_truth]
    err = np.linalg.norm(calib.T_world_pelvis0[:3, 3] - T_true[:3, 3])
    dpsi = np.rad2deg(yaw_of(calib.T_world_pelvis0[:3, :3]) - yaw_of(T_true[:3, :3]))
    dpsi = (dpsi + 180.0) % 360.0 - 180.0
    return {"share": q["reprojection_share"], "pose": calib.pose, "root_cm": 100 * err,
            "psi_deg": float(dpsi), "body": calib.report.get("body_scales"),
            "verdict": q["verdict"]}


def _fixed_lag(rec, fit_body: bool) -> tuple[float, float]:
    """Fixed-lag's online global MPJPE, cm: as metrics.json gives it (the truth's angles on
    the estimator's body) and against the simulated body's own joints."""
    from fgposer.bench import true_body_mpjpe_cm
    from fgposer.estimator.methods import load_method
    from fgposer.estimator.results import metrics
    from fgposer.estimator.run import Estimator

    skeleton = Skeleton.from_height(rec.subject.height_m)
    calib = calibrate(rec, skeleton, fit_body=fit_body)
    est = Estimator(rec, load_method("fixed-lag"), skeleton=calib.skeleton or skeleton,
                    calibration=calib).run()
    return (metrics(est, rec)["online"]["global_mpjpe_cm"],
            true_body_mpjpe_cm(est.skeleton, est.t_s, est.T_online, est.q_online, rec))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="*",
                        default=["../shared/data/bvh-train", "../shared/data/bvh"])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--fixed-lag", type=int, default=0, metavar="N")
    parser.add_argument("--limit", type=int, default=0, metavar="N")
    parser.add_argument("--match", default="", metavar="TEXT",
                        help="only the clips whose file name contains TEXT")
    args = parser.parse_args(argv)
    sensors = load_sensor_layout("totalcapture13")
    noise = load_noise_profile("realistic")
    print("| clip | share % fitted / height / true body | pose | root cm fitted / height / "
          f"true | heading deg fitted / height / true | scales fitted ({', '.join(BODY_SCALES)}) "
          "| true | s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    done = 0
    for folder in args.folders:
        for path in sorted(Path(folder).glob(f"*{args.match}*.bvh")):
            if args.limit and done >= args.limit:
                break
            t0 = time.perf_counter()
            try:
                # motion beyond the range-of-motion table is let through (with a warning in
                # the retarget report): the hold, which is what is measured, is a T-pose
                motion, _ = load_motion(str(path), beyond_rom=True)
            except FgposerError as exc:
                print(f"| {path.stem} | retarget refused: {str(exc)[:80]} |||||||")
                continue
            rec = simulate(motion, sensors, cameras_for_motion(motion, 1), noise,
                           args.seed).recording
            k_hold = int(np.searchsorted(rec.truth.t_s, 0.5 * motion.events["tpose_end"]))
            height = Skeleton.from_height(rec.subject.height_m)
            rows = []
            for skel, fit in ((height, True), (height, False), (motion.skeleton, False)):
                try:
                    rows.append(_row(rec, calibrate(rec, skel, fit_body=fit), k_hold))
                except FgposerError as exc:
                    rows.append({"share": np.nan, "pose": "refused", "root_cm": np.nan,
                                 "psi_deg": np.nan, "body": None, "verdict": str(exc)})
            body = rows[0]["body"] or {}
            scales = " ".join(f"{body.get(k, np.nan):.2f}" for k in BODY_SCALES)
            true = body_scales_between(height, motion.skeleton)
            true_txt = " ".join(f"{true[k]:.2f}" for k in BODY_SCALES)

            def fmt(key, spec, rows=rows):
                return " / ".join(format(r[key] * (100 if key == "share" else 1), spec)
                                  for r in rows)
            flag = " **doubtful**" if rows[0]["share"] > DOUBTFUL_REPROJECTION_SHARE else ""
            print(f"| {path.stem[:40]} | {fmt('share', '.2f')}{flag} | "
                  f"{'/'.join(r['pose'] for r in rows)} | {fmt('root_cm', '.1f')} | "
                  f"{fmt('psi_deg', '.1f')} | {scales} | {true_txt} | "
                  f"{time.perf_counter() - t0:.0f} |", flush=True)
            if done < args.fixed_lag:
                fitted, plain = _fixed_lag(rec, True), _fixed_lag(rec, False)
                print(f"| {path.stem[:40]}: fixed-lag global MPJPE cm (metrics.json / "
                      f"against the true body) | fitted {fitted[0]:.1f} / {fitted[1]:.1f}, "
                      f"height's proportions {plain[0]:.1f} / {plain[1]:.1f} |||||||",
                      flush=True)
            done += 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
