"""The estimator end to end on short simulated walks: both backends, every preset, outputs,
degradation flags and the divergence guard."""

import csv
import json

import numpy as np
import pytest

from fgposer.estimator.backends import FrameSolution
from fgposer.estimator.methods import METHODS, load_method
from fgposer.estimator.problem import NO_KEYPOINTS, RESTARTED, SENSOR_MISSING
from fgposer.estimator.results import METRIC_KEYS, metrics, write_estimate
from fgposer.estimator.run import Estimator
from fgposer.imu import load_sensor_layout
from fgposer.recording import ImuStream, KeypointTrack
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk


@pytest.fixture(scope="module")
def walk():
    return make_walk(WalkParams(duration_s=7.0))


@pytest.fixture(scope="module")
def sim(walk):
    return simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                    load_noise_profile("realistic"), seed=5)


@pytest.fixture(scope="module")
def calibration(sim, walk):
    return Estimator(sim.recording, load_method("full"), walk.skeleton).calibration


def run(sim, walk, calibration, name, **kwargs):
    return Estimator(sim.recording, load_method(name, **kwargs), walk.skeleton,
                     calibration).run()


def test_calibration_finds_the_sync(calibration, sim):
    assert 1e3 * calibration.clock_offset_s == pytest.approx(40.0, abs=6.0)


@pytest.mark.parametrize("name", METHODS)
def test_every_preset_tracks_the_walk(sim, walk, calibration, name):
    est = run(sim, walk, calibration, name)
    doc = metrics(est, sim.recording)
    assert doc["frames"] == len(walk.t_s)
    assert np.isfinite(est.T_online).all() and np.isfinite(est.q_online).all()
    # the root-aligned pose follows the IMUs for every method; the camera methods also place
    # the body (the IMU-only reference drifts, by design)
    assert doc["online"]["root_aligned_mpjpe_cm"] < 5.0
    limit = 60.0 if name == "imu-only" else 15.0
    assert doc["online"]["global_mpjpe_cm"] < limit
    if name == "fixed-lag":
        assert set(doc["smoothed"]) == set(METRIC_KEYS)
        assert doc["smoothed"]["global_mpjpe_cm"] < 15.0
    else:
        assert "smoothed" not in doc


# 30 frames (0.5 s): L-BFGS costs ~0.45 s a frame here (13.5 s for these 30, 69 s for 120
# frames; the batch window 3.7 s against 22 s), and on 30 frames both stay within 0.2 cm of LM
# (measured: LM 5.46, L-BFGS 5.61, batch 2.98 cm global MPJPE online)
REFERENCE_SOLVER_FRAMES = 30


def test_lbfgs_and_batch_reference_solvers(sim, walk, calibration):
    short = walk.frames(0, REFERENCE_SOLVER_FRAMES)
    rec = simulate(short, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                   load_noise_profile("realistic"), seed=5).recording
    lm = Estimator(rec, load_method("full"), walk.skeleton, calibration).run()
    from dataclasses import replace

    lbfgs = Estimator(rec, replace(load_method("full"), solver="lbfgs"), walk.skeleton,
                      calibration).run()
    batch = Estimator(rec, replace(load_method("fixed-lag"), solver="batch"), walk.skeleton,
                      calibration).run()
    reference = metrics(lm, rec)["online"]["global_mpjpe_cm"]
    for est in (lbfgs, batch):
        assert metrics(est, rec)["online"]["global_mpjpe_cm"] < reference + 5.0


def test_a_rerun_writes_the_same_poses_npz_byte_for_byte(sim, walk, calibration, tmp_path):
    short = simulate(walk.frames(0, 240), load_sensor_layout("totalcapture13"),
                     cameras_for_motion(walk, 1), load_noise_profile("realistic"), seed=2)
    files = []
    for k in range(2):
        est = Estimator(short.recording, load_method("fixed-lag"), walk.skeleton,
                        calibration).run()
        write_estimate(est, short.recording, tmp_path / str(k))
        files.append((tmp_path / str(k) / "poses.npz").read_bytes())
    assert files[0] == files[1]
    with np.load(tmp_path / "0" / "poses.npz") as npz:  # numpy reads it as any npz
        assert npz["T_world_pelvis_online"].shape == (240, 4, 4)


def test_outputs_have_the_promised_shape(sim, walk, calibration, tmp_path):
    est = run(sim, walk, calibration, "fixed-lag")
    doc = write_estimate(est, sim.recording, tmp_path)
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk == doc
    assert set(on_disk) == {"method", "frames", "partial", "online", "smoothed", "contact",
                            "speed", "health"}
    assert on_disk["partial"] is False
    assert {"warnings", "restart_share"} <= set(on_disk["health"])  # docs/estimator.md
    assert set(on_disk["online"]) == set(METRIC_KEYS)
    assert set(on_disk["contact"]) >= {"precision", "recall", "l", "r", "paper"}
    assert set(on_disk["speed"]) == {"ms_per_frame_median", "ms_per_frame_p95",
                                     "solve_ms_median", "counts"}
    # the frame's whole wall time includes the solve's
    assert on_disk["speed"]["ms_per_frame_median"] >= on_disk["speed"]["solve_ms_median"]
    assert on_disk["speed"]["counts"].startswith("the whole frame")
    with np.load(tmp_path / "poses.npz") as npz:
        assert npz["T_world_pelvis_online"].shape == (len(walk.t_s), 4, 4)
        assert npz["joint_positions_world_smoothed"].shape == (len(walk.t_s), 22, 3)
    with (tmp_path / "poses_online.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:8] == ["t_s", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz"]
    assert len(rows) == len(walk.t_s) + 1
    with (tmp_path / "frames.csv").open() as fh:
        header = next(csv.reader(fh))
    assert "cost_keypoints" in header and "restarted" in header


def test_degrades_instead_of_failing(sim, walk, calibration):
    """A stretch without keypoints and a sensor that stops: the estimate continues and the
    frames are flagged."""
    from dataclasses import replace

    rec = sim.recording
    track = rec.keypoints["cam0"]
    blind = (track.t_s > 4.5) & (track.t_s < 5.0)
    conf = track.conf.copy()
    conf[blind] = 0.0
    uv = track.uv_px.copy()
    uv[blind] = np.nan
    imu = rec.imus["l_forearm"]
    stop = imu.t_s < 5.5
    broken = replace(rec, keypoints={"cam0": KeypointTrack(track.layout, track.names,
                                                           track.t_s, uv, conf)},
                     imus={**rec.imus, "l_forearm": ImuStream(
                         imu.segment, imu.t_s[stop], imu.quat_wxyz[stop], imu.acc_m_s2[stop])})
    est = Estimator(broken, load_method("full"), walk.skeleton, calibration).run()
    assert np.isfinite(est.T_online).all()
    frames_blind = (est.t_s > 4.5) & (est.t_s < 5.0)
    assert (est.flags[frames_blind] & NO_KEYPOINTS).all()
    assert (est.flags[est.t_s > 5.7] & SENSOR_MISSING).all()
    doc = metrics(est, broken)
    assert doc["online"]["global_mpjpe_cm"] < 20.0


def test_divergence_guard_restarts_from_the_last_good_frame(sim, walk, calibration,
                                                            monkeypatch):
    import fgposer.estimator.run as run_module

    original = run_module.PerFrame.step
    calls = {"n": 0}

    def sometimes_wild(self, f, factors, T_init, q_init):
        solution = original(self, f, factors, T_init, q_init)
        calls["n"] += 1
        if f == 150:
            T = solution.T.copy()
            T[:3, 3] += [3.0, 0.0, 0.0]  # a solver gone wrong
            return FrameSolution(T, solution.q, solution.values)
        return solution

    monkeypatch.setattr(run_module.PerFrame, "step", sometimes_wild)
    est = Estimator(sim.recording, load_method("full"), walk.skeleton, calibration).run()
    assert est.flags[150] & RESTARTED
    assert np.linalg.norm(est.T_online[150, :3, 3] - est.T_online[149, :3, 3]) < 0.1


def test_unknown_method_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="unknown method 'fulll'"):
        load_method("fulll")
    bad = tmp_path / "m.toml"
    bad.write_text('backend = "per-frame"\nsolver = "isam2"\n')
    with pytest.raises(ValueError, match="solver: expected one of"):
        load_method(bad)


def test_imu_only_recording_runs_every_backend(sim, walk, calibration):
    """No camera at all: the per-frame and window backends go on (a numerically singular
    window is restarted, never a traceback)."""
    from dataclasses import replace

    blind = replace(sim.recording, cameras={}, keypoints={})
    for name in ("imu-only", "fixed-lag"):
        est = Estimator(blind, load_method(name), walk.skeleton, calibration).run()
        assert np.isfinite(est.T_online).all()
        if est.T_smoothed is not None:
            assert np.isfinite(est.T_smoothed).all()
            assert np.allclose(est.T_smoothed[:, 3], [0, 0, 0, 1])


def test_reference_sensor_is_found_by_its_segment(sim, walk):
    from dataclasses import replace

    renamed = {("sacrum" if k == "pelvis" else k): v for k, v in sim.recording.imus.items()}
    rec = replace(sim.recording, imus=renamed)
    estimator = Estimator(rec, load_method("full"), walk.skeleton)
    assert estimator.calibration.report["reference"] == "sacrum"


@pytest.mark.parametrize("lag", [1, 2])
def test_short_lags_run(sim, walk, calibration, lag):
    est = run(sim, walk, calibration, "fixed-lag", lag=lag)
    assert np.isfinite(est.T_smoothed).all()
