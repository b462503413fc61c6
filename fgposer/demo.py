"""``fgposer demo``: the procedural walk, simulated with realistic noise, estimated by the
IMU-only reference, the paper's per-frame method and our fixed-lag window."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from fgposer.estimator.methods import load_method
from fgposer.estimator.results import write_estimate
from fgposer.estimator.run import Estimator
from fgposer.imu import load_sensor_layout
from fgposer.io.atomic import staged_directory
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import save_simulation, simulate
from fgposer.sim.walk import WalkParams, make_walk
from fgposer.viz import write_timeline

DEMO_METHODS = ("imu-only", "full", "fixed-lag")


def run_demo(out: str | Path, duration_s: float = 60.0, seed: int = 0,
             methods: tuple[str, ...] = DEMO_METHODS,
             progress: Callable[[str], Callable[[int, int], None]] | None = None) -> list[dict]:
    """Simulate the walk (13 IMUs, one camera, realistic noise), run ``methods`` on it and
    write everything under ``out``: the recording, per method its poses, flags, costs and
    metrics, and ``timeline.rrd`` with the methods side by side. Returns each method's
    metrics."""
    motion = make_walk(WalkParams(duration_s=duration_s, path="circle"))
    sim = simulate(motion, load_sensor_layout("totalcapture13"), cameras_for_motion(motion, 1),
                   load_noise_profile("realistic"), seed=seed)
    results, estimates = [], []
    calibration = None
    for name in methods:
        estimator = Estimator(sim.recording, load_method(name), motion.skeleton, calibration)
        calibration = estimator.calibration  # calibrate once, use it for every method
        est = estimator.run(progress(name) if progress else None)
        estimates.append(est)
    # written whole at the end: a rerun replaces the last demo, an interrupted one leaves it
    with staged_directory(out, "timeline.rrd", "an fgposer demo output") as stage:
        save_simulation(sim, stage / "recording")
        results = [write_estimate(est, sim.recording, stage / est.method) for est in estimates]
        write_timeline(stage / "timeline.rrd", sim.recording, estimates)
    return results
