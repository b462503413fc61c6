"""The GTSAM factors: zero at the truth, robust kernels equal GTSAM's own, guarded shapes,
degenerate inputs dropped, and the paper's Eq. 2 reproduced."""

import gtsam
import numpy as np
import pytest
from factor_helpers import clean_frame, values_for

from fgposer.body import forward_kinematics
from fgposer.factors import Q, X
from fgposer.factors.contact import (
    ContactWeights,
    contact_confidence,
    contact_factor,
    lower_foot,
)
from fgposer.factors.floor import floor_factor
from fgposer.factors.frame import FrameCache, custom_factor
from fgposer.factors.imu_acceleration import imu_acceleration_factor, pelvis_acceleration_factor
from fgposer.factors.imu_orientation import orientation_factor
from fgposer.factors.joint_limits import RomWeights, rom_factor
from fgposer.factors.keypoints import KeypointWeights, adaptive_biweight, keypoint_factor
from fgposer.factors.robust import cauchy_k, cauchy_sigma
from fgposer.factors.smoothness import smoothness_factor
from fgposer.factors.stationary_contact import stationary_contact_factor
from fgposer.factors.weights import load_factor_weights
from fgposer.geometry import exp_so3

W = load_factor_weights()


@pytest.fixture(scope="module")
def frame():
    return clean_frame()


@pytest.fixture()
def cache(frame):
    return FrameCache(frame.motion.skeleton)


def truth_values(frame, frames=(-1, 0, 1)):
    return values_for({frame.t + d: frame.state(frame.t + d) for d in frames})


# --------------------------------------------------------------------------- the truth


def test_every_factor_is_zero_at_the_truth(frame, cache):
    t, skel = frame.t, frame.motion.skeleton
    values = truth_values(frame)
    origin, dirs = frame.ankle_rays()
    pelvis = int(np.flatnonzero(np.asarray(frame.imu_segments) == 0)[0])
    factors = {
        "orientation": orientation_factor(cache, t, frame.imu_segments, frame.R_world_bone_meas,
                                          W.orientation),
        "keypoints": keypoint_factor(cache, t, frame.camera, "coco17", frame.uv_px, frame.conf,
                                     np.ones(17), W.keypoints),
        "contact": contact_factor(cache, t, origin, {"l": (dirs[0], 1.0), "r": (dirs[1], 1.0)},
                                  W.contact),
        "imu_acceleration": imu_acceleration_factor(cache, t, frame.imu_segments,
                                                    frame.imu_offsets, frame.acc_world, 1 / 60,
                                                    W.imu_acceleration),
        "pelvis_acceleration": pelvis_acceleration_factor(
            t, frame.imu_offsets[pelvis], frame.acc_world[pelvis], 1 / 60, W.imu_acceleration),
    }
    for name, factor in factors.items():
        assert factor is not None, name
        assert factor.error(values) < 1e-16, name
        _, b = factor.linearize(values).jacobian()
        assert np.abs(b).max() < 1e-7, name
    # ROM: zero wherever the truth is inside the range
    q = frame.motion.q[t]
    inside = (q >= skel.rom_rad[:, 0]) & (q <= skel.rom_rad[:, 1])
    rom = rom_factor(t, skel.rom_rad, W.rom)
    _, b = rom.linearize(values).jacobian()
    assert np.abs(b[inside]).max() == 0.0


def test_floor_and_stationary_contact_vanish_on_a_planted_foot(frame, cache):
    motion = frame.motion
    sole = motion.sole_points_world("l")
    lowest = sole[..., 2].min(axis=1)
    still = np.r_[np.inf, np.linalg.norm(np.diff(sole[:, :, :2], axis=0), axis=2).max(axis=1)]
    t = int(np.flatnonzero((lowest < 1e-3) & (still < 1e-4) & (motion.t_s > 6.0))[0])
    k = int(np.argmin(sole[t, :, 2]))
    segments, offsets = motion.skeleton.sole_points("l")
    values = truth_values(frame.__class__(**{**frame.__dict__, "t": t}), frames=(-1, 0))
    floor = floor_factor(cache, t, segments[[k]], offsets[[k]], np.ones(1), W.floor)
    still_f = stationary_contact_factor(cache, t, segments[[k]], offsets[[k]], np.ones(1),
                                        W.stationary_contact)
    assert floor.error(values) < 0.5 * (1e-3 / W.floor.sigma_m) ** 2
    assert still_f.error(values) < 0.5 * (1e-4 / W.stationary_contact.sigma_m) ** 2


# --------------------------------------------------------------------------- robust = GTSAM


def test_stacked_cauchy_equals_gtsam_robust_per_keypoint(frame, cache):
    """Our one-factor-per-camera Cauchy must be GTSAM's noiseModel.Robust, measurement by
    measurement: the same error and the same linear system."""
    t, skel = frame.t, frame.motion.skeleton
    rng = np.random.default_rng(1)
    uv = frame.uv_px + rng.normal(scale=25.0, size=frame.uv_px.shape)  # some far, some near
    conf = rng.uniform(0.3, 1.0, 17)
    w = rng.uniform(0.2, 1.0, 17)
    weights = KeypointWeights(lam=5e-4, scale_px=2.0)
    T, q = frame.state()
    T = T.copy()
    T[:3, 3] += [0.03, -0.02, 0.01]
    values = values_for({t: (T, q + 0.02)})
    stacked = gtsam.NonlinearFactorGraph()
    stacked.add(keypoint_factor(cache, t, frame.camera, "coco17", uv, conf, w, weights))

    segments, offsets = skel.keypoints("coco17")
    k = cauchy_k(weights.lam)
    reference = gtsam.NonlinearFactorGraph()
    for i in range(17):
        sigma = float(cauchy_sigma(weights.lam, w[i] * conf[i] / weights.scale_px**2))
        noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(k),
                                               gtsam.noiseModel.Isotropic.Sigma(2, sigma))

        def single(this, values, H, i=i):
            pose = cache.pose(values, t)
            p, p_D_root, p_D_q = pose.point_jacobians(segments[[i]], offsets[[i]])
            uv_i, _, uv_D_p = frame.camera.project_with_jacobian(p)
            if H is not None:
                H[0] = uv_D_p[0] @ p_D_root[0]
                H[1] = uv_D_p[0] @ p_D_q[0]
            return uv_i[0] - uv[i]

        reference.add(gtsam.CustomFactor(noise, [X(t), Q(t)], single))
    assert stacked.error(values) == pytest.approx(reference.error(values), rel=1e-12)
    H_ours = stacked.linearize(values).augmentedHessian()
    H_ref = reference.linearize(values).augmentedHessian()
    np.testing.assert_allclose(H_ours, H_ref, rtol=1e-9, atol=1e-12 * np.abs(H_ref).max())


def test_stacked_cauchy_equals_gtsam_robust_for_joint_limits():
    rom = np.deg2rad(np.array([[-10.0, 10.0]] * 5))
    weights = RomWeights(lam=0.01, scale_deg=2.0)
    q = np.deg2rad(np.array([-30.0, 0.0, 14.0, 10.0, 40.0]))
    values = gtsam.Values()
    values.insert(Q(0), q)
    ours = gtsam.NonlinearFactorGraph()
    ours.add(rom_factor(0, rom, weights))
    ref = gtsam.NonlinearFactorGraph()
    k = cauchy_k(weights.lam)
    sigma = float(cauchy_sigma(weights.lam, 1.0 / np.deg2rad(2.0) ** 2))
    for d in range(5):
        noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(k),
                                               gtsam.noiseModel.Isotropic.Sigma(1, sigma))

        def violation(this, values, H, d=d):
            x = values.atVector(Q(0))[d]
            v = min(0.0, x - rom[d, 0]) + max(0.0, x - rom[d, 1])
            if H is not None:
                row = np.zeros((1, 5))
                row[0, d] = float(v != 0.0)
                H[0] = row
            return np.array([v])

        ref.add(gtsam.CustomFactor(noise, [Q(0)], violation))
    assert ours.error(values) == pytest.approx(ref.error(values), rel=1e-12)
    np.testing.assert_allclose(ours.linearize(values).augmentedHessian(),
                               ref.linearize(values).augmentedHessian(), rtol=1e-9, atol=1e-15)


# --------------------------------------------------------------------------- guards


def test_a_wrong_or_missing_jacobian_never_reaches_gtsam():
    values = gtsam.Values()
    values.insert(Q(0), np.zeros(3))
    cases = {
        "wrong shape": lambda v, lin: (np.zeros(2), [np.zeros((2, 4))] if lin else None),
        "missing": lambda v, lin: (np.zeros(2), None),
        "wrong residual": lambda v, lin: (np.zeros(3), [np.zeros((3, 3))] if lin else None),
    }
    for what, evaluate in cases.items():
        graph = gtsam.NonlinearFactorGraph()
        graph.add(custom_factor([Q(0)], [3], 2, evaluate, what))
        with pytest.raises(ValueError, match=f"{what} factor"):
            graph.linearize(values)


def test_degenerate_keypoints_are_dropped_never_nan(frame, cache):
    t = frame.t
    uv = frame.uv_px.copy()
    conf = np.ones(17)
    w = np.ones(17)
    uv[0] = np.nan  # a NaN measurement
    w[1] = 0.0  # biweight 0
    conf[2] = 0.0  # not detected
    uv[3] = [-50.0, 10.0]  # outside the image
    factor = keypoint_factor(cache, t, frame.camera, "coco17", uv, conf, w, W.keypoints)
    assert factor.dim() == 2 * 13
    lin = factor.linearize(truth_values(frame))
    A, b = lin.jacobian()
    assert np.isfinite(A).all() and np.isfinite(b).all()
    none = keypoint_factor(cache, t, frame.camera, "coco17", uv, np.zeros(17), w, W.keypoints)
    assert none is None


def test_points_behind_the_camera_give_zero_rows(frame, cache):
    t = frame.t
    T, q = frame.state()
    # turn the body round the camera: put it behind the camera's image plane
    cam_pos = frame.camera.position_world
    behind = T.copy()
    behind[:3, 3] = cam_pos - 2.0 * frame.camera.R_cam_world[2]
    values = values_for({t: (behind, q)})
    factor = keypoint_factor(cache, t, frame.camera, "coco17", frame.uv_px, np.ones(17),
                             np.ones(17), W.keypoints)
    A, b = factor.linearize(values).jacobian()
    assert np.isfinite(A).all() and np.isfinite(b).all()
    assert np.abs(b).max() == 0.0 and factor.error(values) == 0.0


def test_contact_with_a_ray_parallel_to_the_floor_is_dropped(frame, cache):
    t = frame.t
    origin, dirs = frame.ankle_rays()
    flat = dirs.copy()
    flat[0, 2] = 1e-4  # nearly horizontal
    factor = contact_factor(cache, t, origin, {"l": (flat[0], 1.0), "r": (dirs[1], 1.0)},
                            ContactWeights())
    A, b = factor.linearize(truth_values(frame)).jacobian()
    assert np.isfinite(A).all() and np.isfinite(b).all()
    assert np.abs(A[:2]).max() == 0.0  # the left foot's rows
    assert contact_factor(cache, t, origin, {"l": (dirs[0], 0.0)}, ContactWeights()) is None
    assert contact_factor(cache, t, origin, {"l": (np.full(3, np.nan), 1.0)},
                          ContactWeights()) is None


def test_contact_confidence_and_lower_foot(frame):
    c = contact_confidence(np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 4.0], [0.0, 0.0, 20.0]]),
                           5.0, 1e-6)
    np.testing.assert_allclose(c, [1.0, 1.0, 0.25], rtol=1e-6)
    delta = lower_foot(forward_kinematics(frame.motion.skeleton, *frame.state()).lowest_sole_z)
    assert sorted(delta.values()) == [0.0, 1.0]


def test_biweight_follows_equation_7():
    uv_prev = np.zeros((3, 2))
    uv_meas = np.array([[0.0, 0.0], [10.0, 0.0], [100.0, 0.0]])
    kappa = np.full(3, 0.1)  # s kappa = 14 px, beta s kappa = 28 px
    w = adaptive_biweight(uv_meas, uv_prev, kappa, s_px=140.0, beta=2.0)
    np.testing.assert_allclose(w, [1.0, np.exp(-100.0 / (2 * 14.0**2)), 0.0])
    assert adaptive_biweight(np.full((1, 2), np.nan), np.zeros((1, 2)), kappa[:1], 140, 2)[0] == 0


# --------------------------------------------------------------------------- Eq. 2


def test_factor_errors_sum_to_the_papers_equation_2(frame, cache):
    """E = E_O + lambda_ROM E_ROM + lambda_P E_P + lambda_G E_G from its definition."""
    t, skel = frame.t, frame.motion.skeleton
    rng = np.random.default_rng(3)
    T, q = frame.state()
    T = T.copy()
    T[:3, :3] = T[:3, :3] @ exp_so3(rng.normal(scale=0.05, size=3))
    T[:3, 3] += rng.normal(scale=0.05, size=3)
    q = q + rng.normal(scale=0.3, size=q.shape)  # some DoF out of range
    values = values_for({t: (T, q)})
    R_meas = frame.R_world_bone_meas @ exp_so3(rng.normal(scale=0.1, size=(13, 3)))
    uv = frame.uv_px + rng.normal(scale=8.0, size=(17, 2))
    conf = rng.uniform(0.4, 1.0, 17)
    w = rng.uniform(0.3, 1.0, 17)
    origin, dirs = frame.ankle_rays()
    c_g = np.array([0.7, 0.2])
    feet = {"l": (dirs[0], c_g[0]), "r": (dirs[1], c_g[1])}
    graph = gtsam.NonlinearFactorGraph()
    for f in (orientation_factor(cache, t, frame.imu_segments, R_meas, W.orientation),
              rom_factor(t, skel.rom_rad, W.rom),
              keypoint_factor(cache, t, frame.camera, "coco17", uv, conf, w, W.keypoints),
              contact_factor(cache, t, origin, feet, W.contact)):
        graph.add(f)

    pose = forward_kinematics(skel, T, q)
    E_O = np.sum((R_meas - pose.R_world_joint[frame.imu_segments]) ** 2)
    lo, hi = skel.rom_rad[:, 0], skel.rom_rad[:, 1]
    v = np.minimum(q - lo, 0.0) + np.maximum(q - hi, 0.0)
    E_ROM = np.sum(np.log1p((v / np.deg2rad(W.rom.scale_deg)) ** 2))
    segments, offsets = skel.keypoints("coco17")
    uv_model, _ = frame.camera.project(pose.points_world(segments, offsets))
    E_P = np.sum(np.log1p(w * conf * np.sum((uv - uv_model) ** 2, axis=1)
                          / W.keypoints.scale_px**2))
    E_G = 0.0
    for g, side in enumerate(("l", "r")):
        p = pose.p_world_joint[skel.joint_index(f"{side}_ankle")]
        lam = (p[2] - origin[2]) / dirs[g, 2]
        P_hat = origin + lam * dirs[g]
        E_G += np.log1p(c_g[g] * np.sum((p[:2] - P_hat[:2]) ** 2) / W.contact.scale_m**2)
    E = E_O + W.rom.lam * E_ROM + W.keypoints.lam * E_P + W.contact.lam * E_G
    assert E_ROM > 0 and E_P > 0 and E_G > 0
    assert graph.error(values) == pytest.approx(E, rel=1e-12)


def test_smoothness_factor_on_a_constant_velocity_is_zero():
    values = gtsam.Values()
    for t in range(3):
        values.insert(Q(t), np.full(4, 0.1 * t))
    factor = smoothness_factor(1, 4, 1 / 60, W.smoothness)
    assert factor.error(values) == pytest.approx(0.0, abs=1e-20)


def test_anchor_holds_a_sole_point_at_its_target(frame, cache):
    from fgposer.factors.anchor import AnchorWeights, anchor_factor

    t, skel = frame.t, frame.motion.skeleton
    segments, offsets = skel.sole_points("l")
    pose = forward_kinematics(skel, *frame.state())
    target = pose.points_world(segments, offsets)
    weights = AnchorWeights(enabled=True)
    values = truth_values(frame, frames=(0,))
    factor = anchor_factor(cache, t, segments, offsets, target, np.ones(3), weights)
    assert factor.error(values) < 1e-20
    moved = anchor_factor(cache, t, segments, offsets, target + [0.01, 0.0, 0.0], np.ones(3),
                          weights)
    e = 0.01 / weights.sigma_m
    rho = 0.5 * weights.cauchy_k**2 * np.log1p(e * e / weights.cauchy_k**2)
    assert moved.error(values) == pytest.approx(3 * rho, rel=1e-9)
    nan_target = target.copy()
    nan_target[1] = np.nan
    assert anchor_factor(cache, t, segments, offsets, nan_target, np.ones(3),
                         weights).dim() == 6
    assert anchor_factor(cache, t, segments, offsets, target, np.zeros(3), weights) is None
