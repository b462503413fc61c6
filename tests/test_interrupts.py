"""Interrupts keep the work: Ctrl-C (SIGINT) or SIGTERM during the estimate stops it cleanly,
and the frames done are written as a complete, readable output marked partial; an interrupt
while writing leaves the earlier output as it was."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fgposer.estimator.methods import load_method
from fgposer.estimator.results import write_estimate
from fgposer.estimator.run import Estimator
from fgposer.imu import load_sensor_layout
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import save_simulation, simulate
from fgposer.sim.walk import WalkParams, make_walk


@pytest.fixture(scope="module")
def take():
    walk = make_walk(WalkParams(duration_s=8.0))
    return simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                    load_noise_profile("realistic"), seed=4).recording


def _stop_at(frame):
    def progress(done, total):
        if done == frame:
            raise KeyboardInterrupt

    return progress


@pytest.mark.parametrize("method", ["full", "fixed-lag"])
def test_an_interrupted_run_keeps_the_frames_done(take, method, tmp_path):
    est = Estimator(take, load_method(method)).run(_stop_at(400))
    assert est.partial and len(est.t_s) == 400 and est.frames_total > 400
    assert np.isfinite(est.T_online).all() and np.isfinite(est.q_online).all()
    if est.T_smoothed is not None:  # the window's frames keep their online values
        assert len(est.T_smoothed) == 400 and np.isfinite(est.T_smoothed).all()
    doc = write_estimate(est, take, tmp_path)
    assert doc["partial"] is True and doc["frames"] == 400
    assert doc["frames_total"] == est.frames_total
    assert json.loads((tmp_path / "metrics.json").read_text())["partial"] is True
    with (tmp_path / "frames.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 400 and {r["partial"] for r in rows} == {"1"}
    with np.load(tmp_path / "poses.npz") as npz:
        assert npz["T_world_pelvis_online"].shape == (400, 4, 4)


def test_an_interrupted_run_writes_its_timeline(take, tmp_path):
    """The timeline of a partial estimate: every camera's 2D view on the frames done (the
    keypoints cover the whole take; the estimate, its first 120 frames)."""
    from fgposer.viz import write_timeline

    est = Estimator(take, load_method("fixed-lag")).run(_stop_at(120))
    assert est.partial and len(est.t_s) == 120
    path = write_timeline(tmp_path / "timeline.rrd", take, [est], stride=10)
    assert path.stat().st_size > 0


def test_a_whole_run_is_not_partial(take, tmp_path):
    est = Estimator(take, load_method("full")).run()
    assert not est.partial
    doc = write_estimate(est, take, tmp_path)
    assert doc["partial"] is False and "frames_total" not in doc
    with (tmp_path / "frames.csv").open() as fh:
        assert {r["partial"] for r in csv.DictReader(fh)} == {"0"}


def _wait_for(proc, text, timeout_s=120.0):
    """Read proc's stderr (where the calibration is reported) until a line holds ``text``."""
    start = time.monotonic()
    for line in proc.stderr:
        if text in line:
            return
        if time.monotonic() - start > timeout_s:
            break
    pytest.fail(f"the run never printed {text!r}")


@pytest.fixture(scope="module")
def long_take(tmp_path_factory):
    """A 40 s walk on disk: long enough to be interrupted mid-estimate."""
    walk = make_walk(WalkParams(duration_s=40.0))
    sim = simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                   load_noise_profile("realistic"), seed=4)
    return save_simulation(sim, tmp_path_factory.mktemp("long") / "rec")


def _default_signals() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_the_command_line_writes_a_partial_output_on_a_signal(long_take, signum, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "fgposer", "run", str(long_take),
                             "--method", "full", "--no-rrd", "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            # as a shell starts it: a pytest-xdist worker may ignore SIGINT,
                            # and a child inherits that (Python then keeps it ignored)
                            preexec_fn=_default_signals)
    _wait_for(proc, "calibrated")
    time.sleep(3.0)  # some frames into the estimate
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    err = err.replace("\r", "\n")  # the progress bar's lines
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted at frame" in err and "marked partial" in err
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["partial"] is True and 0 < doc["frames"] < doc["frames_total"]
    with np.load(out / "poses.npz") as npz:
        assert len(npz["t_s"]) == doc["frames"]
