"""``fgposer demo``: the procedural walk, simulated with realistic noise, estimated by the
IMU-only reference, the paper's per-frame method and our fixed-lag window."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from fgposer.estimator.methods import load_method
from fgposer.imu import load_sensor_layout
from fgposer.pipeline import estimate_methods, write_comparison
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import save_simulation, simulate
from fgposer.sim.walk import WalkParams, make_walk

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
    estimates, _ = estimate_methods(
        sim.recording, [load_method(name) for name in methods], motion.skeleton,
        progress=progress)
    # written whole at the end: a rerun replaces the last demo, an interrupted one leaves it
    results = write_comparison(out, sim.recording, estimates,
                               extras=lambda stage: save_simulation(sim, stage / "recording"),
                               what="an fgposer demo output")
    return results
