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


@pytest.fixture(scope="session")
def estimates():
    """A 6 s simulated walk (seed 3, one camera) and its estimates by ``full`` and
    ``fixed-lag``, calibrated once: (recording, [estimate, estimate]). Session-scoped (~20 s
    to compute; test_viz, test_viz_sinks, test_screenshot and test_contact_gate read it, none
    changes it: they pass ``dataclasses.replace`` copies on)."""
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


def fgposer_in_process(*args: str, cwd=None):
    """``python -m fgposer *args`` run in this process (``fgposer.cli.main``): its exit code,
    stdout and stderr as ``subprocess.run`` gives them. A new interpreter costs ~5 s a command
    here (measured: ``python -m fgposer info`` 5.8 s, most of it importing scipy.signal), and the
    tests of user mistakes and exports run dozens; test_cli.py keeps the real subprocess."""
    import contextlib
    import io
    import subprocess

    from fgposer.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            contextlib.chdir(cwd or Path.cwd()):
        try:
            code = main(list(args))
        except SystemExit as stop:  # argparse's own errors: exit code 2, usage on stderr
            code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    return subprocess.CompletedProcess(["fgposer", *args], code, out.getvalue(),
                                       err.getvalue())
