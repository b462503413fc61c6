"""Shared test fixtures: where the real data lives (../shared/data beside the repository),
and a short simulated take estimated by the per-frame and the fixed-lag method."""

from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def bvh_dir() -> Path:
    """The CMU mocap BVH clips; skips when ../shared/data is absent (a user's clone)."""
    path = SHARED_DATA / "bvh"
    if not path.is_dir():
        pytest.skip(f"real BVH data not found at {path} (../shared/data/bvh beside the "
                    f"repository); these tests need it")
    return path


@pytest.fixture(scope="module")
def estimates():
    """A 6 s simulated walk (seed 3, one camera) and its estimates by ``full`` and
    ``fixed-lag``, calibrated once: (recording, [estimate, estimate])."""
    from fgposer.estimator.methods import load_method
    from fgposer.estimator.run import Estimator
    from fgposer.imu import load_sensor_layout
    from fgposer.sim.cameras import cameras_for_motion
    from fgposer.sim.noise import load_noise_profile
    from fgposer.sim.simulate import simulate
    from fgposer.sim.walk import WalkParams, make_walk

    walk = make_walk(WalkParams(duration_s=6.0))
    sim = simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                   load_noise_profile("realistic"), seed=3)
    out, calibration = [], None
    for name in ("full", "fixed-lag"):
        estimator = Estimator(sim.recording, load_method(name), walk.skeleton, calibration)
        calibration = estimator.calibration
        out.append(estimator.run())
    return sim.recording, out
