"""``--uncertainty``: the root position's marginal covariance, its world frame checked against
GTSAM on small graphs, its behaviour on a simulated walk (finite, plausible, larger with the
camera blind, never changing the estimate) and its place in the outputs."""

import csv
import json
from dataclasses import replace

import gtsam
import numpy as np
import pytest

from fgposer.estimator.backends import FixedLag, FrameSolution, root_position_cov_world
from fgposer.estimator.methods import load_method
from fgposer.estimator.problem import RESTARTED
from fgposer.estimator.results import root_sigma_cm, write_estimate
from fgposer.estimator.run import Estimator
from fgposer.factors import X
from fgposer.geometry import exp_so3
from fgposer.imu import load_sensor_layout
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.faults import camera_blind
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk

BLIND_S = (3.5, 0.8)  # the camera sees nothing from 3.5 s (walking) for 0.8 s


def _pose(rotvec, t) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3(exp_so3(np.asarray(rotvec, dtype=float))),
                       np.asarray(t, dtype=float))


def _spd(seed: int) -> np.ndarray:
    """A random anisotropic covariance (3, 3), m²: sigmas of a few cm, correlated."""
    A = np.random.default_rng(seed).normal(size=(3, 3))
    return 1e-3 * (A @ A.T + 0.1 * np.eye(3))


# --------------------------------------------------------------------- the frame convention

def test_pose3_retract_moves_the_position_by_R_v():
    """The convention the conversion rests on: Pose3.retract([w, v]) moves t by R v."""
    pose = _pose([0.4, -1.1, 0.7], [1.0, 2.0, 0.9])
    v = np.array([1e-6, -2e-6, 3e-6])
    moved = pose.retract(np.r_[0.0, 0.0, 0.0, v]).translation()
    assert np.allclose(moved - pose.translation(), pose.rotation().matrix() @ v, atol=1e-12)


def test_world_frame_covariance_matches_a_world_frame_measurement():
    """A world-frame position measurement (GPSFactor, anisotropic, correlated) on a turned
    pose with a loose translation prior: GTSAM's marginal, turned to the world frame, is the
    measurement's covariance (combined with the prior's); the body-frame block is not."""
    pose = _pose([0.4, -1.1, 0.7], [1.0, 2.0, 0.9])
    sigma_gps = _spd(0)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose3(X(0), pose, gtsam.noiseModel.Diagonal.Sigmas(
        np.r_[np.full(3, 0.01), np.full(3, 100.0)])))
    graph.add(gtsam.GPSFactor(X(0), pose.translation(),
                              gtsam.noiseModel.Gaussian.Covariance(sigma_gps)))
    values = gtsam.Values()
    values.insert(X(0), pose)
    cov6 = gtsam.Marginals(graph, values).marginalCovariance(X(0))
    world = root_position_cov_world(cov6, pose.rotation().matrix())
    # the prior's translation sigma is isotropic, so it is 100² I in the world frame too
    expected = np.linalg.inv(np.linalg.inv(sigma_gps) + np.eye(3) / 100.0**2)
    assert np.allclose(world, expected, rtol=1e-6, atol=1e-12)
    assert not np.allclose(cov6[3:, 3:], expected, rtol=0.05)  # the rotation matters
    # vectorised: (n, 6, 6) and (n, 3, 3) in, (n, 3, 3) out
    stacked = root_position_cov_world(np.stack([cov6, cov6]),
                                      np.stack([pose.rotation().matrix(), np.eye(3)]))
    assert np.allclose(stacked[0], world) and np.allclose(stacked[1], cov6[3:, 3:])


@pytest.mark.parametrize("lag", [2, 20])
def test_the_window_marginal_is_gtsams_marginal_of_the_window(lag):
    """The fixed-lag backend's covariance (iSAM2's marginalCovariance) against
    gtsam.Marginals of the smoother's own graph at its linearisation point: the same, with
    frames already marginalised (lag 2: their marginal factor included) or not (lag 20)."""
    method = replace(load_method("fixed-lag"), lag=lag)
    T0 = _pose([0.2, 0.1, 1.3], [0.5, -0.3, 0.9]).matrix()
    backend = FixedLag(method, 1.0 / 60.0, 0, T0, np.zeros(2))
    rng = np.random.default_rng(1)
    T = T0
    for f in range(6):
        T = T @ _pose(rng.normal(0, 0.1, 3), rng.normal(0, 0.05, 3)).matrix()
        gps = gtsam.GPSFactor(X(f), T[:3, 3] + rng.normal(0, 0.01, 3),
                              gtsam.noiseModel.Gaussian.Covariance(_spd(f)))
        solution = backend.step(f, [gps], T, np.zeros(2))
        poses = backend.smoothed(f, solution) + [(f, solution.T, solution.q)]
        mine = backend.root_covariance(poses)
        graph = backend.smoother.getFactors()
        marginals = gtsam.Marginals(graph, backend.smoother.getLinearizationPoint())
        for (g, Tg, _), cov in zip(poses, mine, strict=True):
            expected = root_position_cov_world(marginals.marginalCovariance(X(g)), Tg[:3, :3])
            assert np.allclose(cov, expected, rtol=1e-6, atol=1e-12)
            assert np.all(np.linalg.eigvalsh(cov) > 0)
    assert np.isnan(backend.root_covariance([(0, T0, np.zeros(2))])).all() == (lag < 5)


# --------------------------------------------------------------------- on a simulated walk

def _short(walk, n: int):
    """The first ``n`` frames of the walk, simulated as the fixture's (seed 4)."""
    return simulate(walk.frames(0, n), load_sensor_layout("totalcapture13"),
                    cameras_for_motion(walk, 1), load_noise_profile("realistic"),
                    seed=4).recording


# one worker runs this module (--dist loadgroup): its module fixture (the take and its
# fixed-lag runs with covariances)
# is computed once, not once a worker
pytestmark = pytest.mark.xdist_group("test_uncertainty")


@pytest.fixture(scope="module")
def take():
    """The first 4.5 s of a walk (seed 4), the same with the camera blind for 0.8 s, and the
    calibration (on the whole 6 s walk, as the other tests do)."""
    walk = make_walk(WalkParams(duration_s=6.0))
    rec = simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                   load_noise_profile("realistic"), seed=4).recording
    calibration = Estimator(rec, load_method("full"), walk.skeleton).calibration
    short = _short(walk, 270)
    return walk, short, camera_blind(short, *BLIND_S), calibration


@pytest.fixture(scope="module")
def fixed_lag(take):
    """fixed-lag with uncertainty on the walk and on the blind take."""
    walk, rec, blind, calibration = take
    method = load_method("fixed-lag")
    return tuple(Estimator(r, method, walk.skeleton, calibration, uncertainty=True).run()
                 for r in (rec, blind))


def test_fixed_lag_gives_plausible_covariances(fixed_lag):
    est, _ = fixed_lag
    F = len(est.t_s)
    assert est.root_cov.shape == (F, 3, 3) and est.uncertainty_ms.shape == (F,)
    ok = np.isfinite(est.root_cov).all(axis=(1, 2))
    assert ok.mean() > 0.95
    cov = est.root_cov[ok]
    assert np.allclose(cov, np.swapaxes(cov, 1, 2), atol=1e-12)
    assert (np.linalg.eigvalsh(cov)[:, 0] > 0).all()
    sigma = root_sigma_cm(est.root_cov)[ok]
    assert (sigma > 0.01).all() and (sigma < 100.0).all()  # 0.1 mm .. 1 m
    # its time is counted, and inside the frame's
    assert (est.uncertainty_ms > 0).mean() > 0.95
    assert (est.frame_ms >= est.uncertainty_ms).all()
    # an interrupted run's cut keeps it aligned
    cut = est.first(100)
    assert cut.root_cov.shape == (100, 3, 3) and cut.uncertainty_ms.shape == (100,)


@pytest.mark.parametrize("name, frames", [("fixed-lag", 60), ("full", 20)])
def test_computing_it_never_changes_the_estimate(take, name, frames):
    walk, _, _, calibration = take
    rec = _short(walk, frames)
    plain, est = (Estimator(rec, load_method(name), walk.skeleton, calibration,
                            uncertainty=u).run() for u in (False, True))
    assert plain.root_cov is None and plain.uncertainty_ms is None
    assert np.isfinite(est.root_cov).all(axis=(1, 2)).mean() > 0.95
    for a, b in ((plain.T_online, est.T_online), (plain.q_online, est.q_online),
                 (plain.T_smoothed, est.T_smoothed), (plain.q_smoothed, est.q_smoothed)):
        assert (a is None and b is None) or np.array_equal(a, b)


def test_the_covariance_grows_while_the_camera_is_blind(take, fixed_lag):
    """One camera fixes the root across its line of sight (depth along it comes from the
    feet, the IMUs and the window): blind, the same frames' sigma across the line of sight
    is far larger, and the worst direction's larger too; it shrinks back once it sees."""
    _, rec, _, _ = take
    camera = rec.cameras["cam0"]
    centre = -camera.R_cam_world.T @ camera.t_cam_world

    def across_and_worst(est):
        ray = est.T_smoothed[:, :3, 3] - centre
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        P = np.eye(3) - ray[:, :, None] * ray[:, None, :]  # onto the image plane's directions
        return 100.0 * np.sqrt(np.linalg.eigvalsh(P @ est.root_cov @ P)[:, -1]), \
            root_sigma_cm(est.root_cov)

    (across, worst), (across_blind, worst_blind) = map(across_and_worst, fixed_lag)
    start, duration = BLIND_S
    t = fixed_lag[0].t_s
    late = (t > start + 0.5 * duration) & (t < start + duration)
    assert np.isfinite(across[late]).all() and np.isfinite(across_blind[late]).all()
    assert np.median(across_blind[late]) > 1.5 * np.median(across[late])  # 2.0 measured
    # 1.09 measured; 1.4 before the window corrected the IMU world's heading: the heading's
    # own uncertainty, which a blind camera hardly changes, now leads the worst direction
    assert np.median(worst_blind[late]) > 1.05 * np.median(worst[late])
    before = t < start - 0.2
    assert np.allclose(across_blind[before], across[before], rtol=0.05)


def test_outputs_have_the_covariance_only_when_asked(take, fixed_lag, tmp_path):
    _, rec, _, _ = take
    est = fixed_lag[0]
    plain = replace(est, root_cov=None, uncertainty_ms=None)  # as a run without it gives
    for name, e in (("plain", plain), ("unc", est)):
        write_estimate(e, rec, tmp_path / name)
    with np.load(tmp_path / "unc" / "poses.npz") as npz:
        assert npz["root_position_cov_m2"].shape == (len(est.t_s), 3, 3)
        assert np.array_equal(npz["root_position_cov_m2"], est.root_cov, equal_nan=True)
    with np.load(tmp_path / "plain" / "poses.npz") as npz:
        assert "root_position_cov_m2" not in npz.files
    with (tmp_path / "unc" / "frames.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    sigma = root_sigma_cm(est.root_cov)
    assert float(rows[200]["root_sigma_cm"]) == pytest.approx(sigma[200], abs=1e-4)
    with (tmp_path / "plain" / "frames.csv").open() as fh:
        assert "root_sigma_cm" not in next(csv.reader(fh))
    doc = json.loads((tmp_path / "unc" / "metrics.json").read_text())
    assert {"uncertainty_ms_median", "uncertainty_ms_p95"} <= set(doc["speed"])
    assert doc["uncertainty"]["estimate"] == "smoothed"
    assert doc["uncertainty"]["root_sigma_cm_median"] == pytest.approx(
        np.nanmedian(sigma), rel=1e-9)
    assert 0.0 <= doc["uncertainty"]["root_inside_95pct"] <= 1.0
    assert doc["uncertainty"]["root_nees_mean"] > 0
    plain_doc = json.loads((tmp_path / "plain" / "metrics.json").read_text())
    assert "uncertainty" not in plain_doc and "uncertainty_ms_median" not in plain_doc["speed"]


def test_every_solver_gives_a_covariance_or_nan(take):
    """Per frame (LM, L-BFGS: the frame's own graph) and the batch window (gtsam.Marginals
    of its graph) on a short stretch: covariances where GTSAM has them, never an error.
    (L-BFGS is slow, ~0.4 s a frame: a few frames.)"""
    walk, _, _, calibration = take
    runs = {"lm": (load_method("full"), 20),
            "lbfgs": (replace(load_method("full"), solver="lbfgs"), 3),
            "batch": (replace(load_method("fixed-lag"), solver="batch"), 20)}
    for solver, (method, n) in runs.items():
        est = Estimator(_short(walk, n), method, walk.skeleton, calibration,
                        uncertainty=True).run()
        ok = np.isfinite(est.root_cov).all(axis=(1, 2))
        assert ok.mean() > 0.9, solver
        assert (np.linalg.eigvalsh(est.root_cov[ok])[:, 0] > 0).all(), solver
        # per frame, only the frame and its weak warm-start prior (1 m) bound it
        assert (root_sigma_cm(est.root_cov)[ok] <= 100.0 + 1e-6).all(), solver


def test_a_restart_flushes_the_old_windows_covariances(take, monkeypatch):
    """The divergence guard restarts at frame 60: the old window's frames get their
    marginals from the old smoother before it goes, the new window its seed's."""
    import fgposer.estimator.run as run_module

    walk, _, _, calibration = take
    original = run_module.FixedLag.step

    def wild_once(self, f, factors, T_init, q_init):
        solution = original(self, f, factors, T_init, q_init)
        if f == 60 and factors:  # not the restart's own step
            T = solution.T.copy()
            T[:3, 3] += [3.0, 0.0, 0.0]
            return FrameSolution(T, solution.q, solution.values)
        return solution

    monkeypatch.setattr(run_module.FixedLag, "step", wild_once)
    est = Estimator(_short(walk, 75), load_method("fixed-lag"), walk.skeleton, calibration,
                    uncertainty=True).run()
    assert np.flatnonzero(est.flags & RESTARTED).tolist() == [60]
    assert np.isfinite(est.root_cov).all()
    assert np.all(np.linalg.eigvalsh(est.root_cov)[:, 0] > 0)


def test_a_failed_marginal_is_nan_not_an_error(take, monkeypatch):
    """GTSAM refusing the marginal (an indeterminate system) leaves NaN for that frame."""
    walk, _, _, calibration = take
    short = _short(walk, 20)

    class Refusing:
        def __init__(self, graph, values):
            pass

        def marginalCovariance(self, key):
            raise RuntimeError("Indeterminant linear system detected")

    monkeypatch.setattr(gtsam, "Marginals", Refusing)
    est = Estimator(short, load_method("full"), walk.skeleton, calibration,
                    uncertainty=True).run()
    assert np.isnan(est.root_cov).all() and np.isfinite(est.T_online).all()
    assert np.isnan(root_sigma_cm(est.root_cov)).all()
