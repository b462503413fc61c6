"""Flat cost over a long take: wall time per frame in the first and the last minute, and the
memory growth beyond the output arrays.

    .venv/bin/python tools/bench_long.py [--minutes 30] [--method fixed-lag] [--seed 1]
        [--write DIR]

A procedural walk of ``--minutes`` (13 IMUs, one camera, realistic noise) is calibrated, then
estimated frame by frame by ``Estimator.run``. Every frame's wall time and process CPU time
are taken between progress callbacks, so they count all of a frame's work, the bookkeeping
included. Targets (issue 16): last/first minute <= 1.1, and the resident memory grows from the
end of the first minute to the end of the take by <= 50 MB beyond the output arrays filled
meanwhile. The CPU-time ratio is reported beside the wall-time one: on a shared machine the
wall time also measures the neighbours. Threads are limited to one before numpy loads.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from fgposer.estimator.methods import load_method  # noqa: E402
from fgposer.estimator.run import Estimator  # noqa: E402
from fgposer.imu import load_sensor_layout  # noqa: E402
from fgposer.sim.cameras import cameras_for_motion  # noqa: E402
from fgposer.sim.noise import load_noise_profile  # noqa: E402
from fgposer.sim.simulate import simulate  # noqa: E402
from fgposer.sim.walk import WalkParams, make_walk  # noqa: E402

MB = 1024.0 * 1024.0


def _status_mb(field: str) -> float:
    """A memory figure of this process from /proc/self/status (Linux), MB."""
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith(f"{field}:"):
                return float(line.split()[1]) / 1024.0
    return float("nan")


def rss_mb() -> float:
    """This process's resident memory, MB."""
    return _status_mb("VmRSS")


def peak_rss_mb() -> float:
    """This process's peak resident memory since start or the last ``reset_peak``, MB."""
    return _status_mb("VmHWM")


def reset_peak() -> None:
    """Reset VmHWM to the current RSS (Linux: ``5`` to /proc/self/clear_refs)."""
    with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
        fh.write("5")


def estimate_bytes(est) -> int:
    """The bytes of an Estimate's per-frame arrays (what the take's length grows)."""
    arrays = [est.t_s, est.T_online, est.q_online, est.T_smoothed, est.q_smoothed, est.flags,
              est.solve_ms, est.frame_ms, *est.costs.values(), *est.diagnostics.values()]
    return int(sum(a.nbytes for a in arrays if a is not None))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--method", default="fixed-lag")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--write", default=None, metavar="DIR",
                        help="then write the outputs (poses, frames.csv, metrics, the timeline) "
                             "to DIR and report the memory peak while writing")
    args = parser.parse_args()
    start = time.perf_counter()
    motion = make_walk(WalkParams(duration_s=60.0 * args.minutes))
    sim = simulate(motion, load_sensor_layout("totalcapture13"), cameras_for_motion(motion, 1),
                   load_noise_profile("realistic"), args.seed)
    estimator = Estimator(sim.recording, load_method(args.method), motion.skeleton)
    print(f"{args.minutes:g} min walk, seed {args.seed}, {motion.n_frames} frames at "
          f"{motion.rate_hz:.0f} Hz; simulated and calibrated in "
          f"{time.perf_counter() - start:.0f} s", flush=True)

    F = estimator.meas.n_frames
    minute = int(round(60.0 * motion.rate_hz))
    wall, cpu = np.zeros(F), np.zeros(F)
    marks: dict[str, float] = {}
    last = [time.perf_counter(), time.process_time()]

    def progress(done: int, total: int) -> None:
        now, now_cpu = time.perf_counter(), time.process_time()
        wall[done - 1], cpu[done - 1] = now - last[0], now_cpu - last[1]
        last[0], last[1] = now, now_cpu
        if done == minute:
            marks["rss_1min_mb"] = rss_mb()
        if done % minute == 0:
            print(f"  minute {done // minute}: {1e3 * np.median(wall[done - minute:done]):.2f} "
                  f"ms/frame wall, {1e3 * np.median(cpu[done - minute:done]):.2f} CPU, "
                  f"{rss_mb():.0f} MB", flush=True)

    est = estimator.run(progress)
    rss_end = rss_mb()
    grown = estimate_bytes(est) * (F - minute) / F / MB
    first, final = slice(0, minute), slice(F - minute, F)
    w1, w2 = 1e3 * np.median(wall[first]), 1e3 * np.median(wall[final])
    c1, c2 = 1e3 * np.median(cpu[first]), 1e3 * np.median(cpu[final])
    growth = rss_end - marks["rss_1min_mb"]
    print(f"method {args.method}: median ms per frame, everything included")
    print(f"  first minute: {w1:.2f} wall, {c1:.2f} CPU")
    print(f"  last minute:  {w2:.2f} wall, {c2:.2f} CPU")
    print(f"  ratio last/first: wall {w2 / w1:.3f}, CPU {c2 / c1:.3f} (target <= 1.1)")
    print(f"  memory: {marks['rss_1min_mb']:.0f} MB after the first minute, {rss_end:.0f} MB at "
          f"the end: +{growth:.0f} MB, of which the output arrays filled meanwhile "
          f"{grown:.0f} MB: {growth - grown:+.0f} MB beyond them (target <= 50)")
    print(f"  real time: {1e3 / motion.rate_hz:.1f} ms per frame; the take's median "
          f"{1e3 * np.median(wall):.2f} ms, p95 {1e3 * np.percentile(wall, 95):.2f} ms")
    if args.write:
        from fgposer.estimator.results import write_estimate
        from fgposer.viz import write_timeline

        reset_peak()
        before = rss_mb()
        t0 = time.perf_counter()
        write_estimate(est, sim.recording, args.write)
        after_files = peak_rss_mb()
        write_timeline(f"{args.write}/timeline.rrd", sim.recording, [est])
        peak = peak_rss_mb()
        print(f"  writing the outputs to {args.write} ({time.perf_counter() - t0:.0f} s): "
              f"{before:.0f} MB before, peak {after_files:.0f} MB for the files and "
              f"{peak:.0f} MB with the timeline: +{peak - before:.0f} MB over the "
              f"{estimate_bytes(est) / MB:.0f} MB of the estimate's arrays (the target: no "
              f"peak that doubles memory)")


if __name__ == "__main__":
    main()
