"""Milliseconds per frame of the estimator, median and p95, on one core.

    .venv/bin/python tools/bench_speed.py [--seconds 30] [--lags 10] [--seed 0] [--config W]

A simulated walk (13 IMUs, one camera, realistic noise) is calibrated once, then estimated by
the paper's per-frame method (``full``, Levenberg-Marquardt) and by the fixed-lag window at
each lag; the time per frame covers building the frame's factors and solving (the term-cost
bookkeeping after each frame is not counted). Threads are limited to one before numpy loads.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402

import numpy as np  # noqa: E402

from fgposer.estimator.methods import load_method  # noqa: E402
from fgposer.imu import load_sensor_layout  # noqa: E402
from fgposer.pipeline import estimate_methods  # noqa: E402
from fgposer.sim.cameras import cameras_for_motion  # noqa: E402
from fgposer.sim.noise import load_noise_profile  # noqa: E402
from fgposer.sim.simulate import simulate  # noqa: E402
from fgposer.sim.walk import WalkParams, make_walk  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--lags", default="10", help="comma-separated lags for fixed-lag")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--config", help="a weights file on top of the presets' (as run's)")
    args = parser.parse_args()
    motion = make_walk(WalkParams(duration_s=args.seconds))
    sim = simulate(motion, load_sensor_layout("totalcapture13"), cameras_for_motion(motion, 1),
                   load_noise_profile("realistic"), args.seed)
    runs = [("full", None)] + [("fixed-lag", int(lag)) for lag in args.lags.split(",")]
    print(f"{len(motion.t_s)} frames at {motion.rate_hz:.0f} Hz, one core")
    methods = [load_method(name, config=args.config, lag=lag) for name, lag in runs]
    estimates, _ = estimate_methods(sim.recording, methods, motion.skeleton)
    for (name, lag), est in zip(runs, estimates, strict=True):
        ms = est.solve_ms
        label = name if lag is None else f"{name} (lag {lag})"
        print(f"{label:22s} {np.median(ms):6.2f} ms/frame median, {np.percentile(ms, 95):6.2f}"
              f" p95, {np.max(ms):6.1f} max")


if __name__ == "__main__":
    main()
