"""Keypoint simulator: exact projection when clean, noise statistics and event rates as
configured, self-occlusion, swaps, determinism."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from fgposer.body import LAYOUTS, Skeleton
from fgposer.camera import Camera
from fgposer.recording import KeypointTrack
from fgposer.sim.cameras import ring_cameras
from fgposer.sim.keypoints import (
    CONF_MIN,
    body_capsules,
    occlusion_model,
    segment_distance,
    simulate_keypoints,
    swap_permutation,
)
from fgposer.sim.motion import Motion
from fgposer.sim.noise import KeypointNoise, load_noise_profile

RATE_HZ = 60.0


@pytest.fixture(scope="module")
def skel() -> Skeleton:
    return Skeleton.from_height(1.75)


def circle_walk(skel: Skeleton, duration_s: float, radius_m: float = 1.5,
                speed_m_s: float = 1.2) -> Motion:
    """A smooth walk anticlockwise round a circle about the origin, at 60 Hz: root facing
    along the path with a small bob, hips and knees cycling, arms down and swinging."""
    t = np.arange(round(duration_s * RATE_HZ) + 1) / RATE_HZ
    angle = speed_m_s * t / radius_m
    yaw = angle + np.pi / 2
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = (np.cos(yaw), -np.sin(yaw), np.sin(yaw),
                                                      np.cos(yaw))
    T[:, 0, 3], T[:, 1, 3] = radius_m * np.cos(angle), radius_m * np.sin(angle)
    phase = 2 * np.pi * 0.9 * t  # 0.9 strides per second
    T[:, 2, 3] = skel.standing_root_height() - 0.03 + 0.015 * np.cos(2 * phase)
    q = np.zeros((len(t), skel.n_dof))
    for side, sign in (("l", 1.0), ("r", -1.0)):
        swing = sign * np.sin(phase)
        q[:, skel.dof_index(f"{side}_hip_flexion")] = 0.1 + 0.35 * swing
        q[:, skel.dof_index(f"{side}_knee_flexion")] = 0.35 + 0.3 * sign * np.sin(sign * phase
                                                                                  + 1.0)
        q[:, skel.dof_index(f"{side}_shoulder_abduction")] = -1.35
        q[:, skel.dof_index(f"{side}_shoulder_flexion")] = -0.3 * swing
        q[:, skel.dof_index(f"{side}_elbow_flexion")] = 0.3 + 0.1 * swing
    return Motion(skel, t, T, q, name="circle_walk")


def still(skel: Skeleton, q: np.ndarray, frames: int = 3) -> Motion:
    """The pose ``q`` held at the origin, soles on the floor."""
    T = np.eye(4)
    T[2, 3] = skel.standing_root_height()
    return Motion(skel, np.arange(frames) / RATE_HZ, np.repeat(T[None], frames, 0),
                  np.repeat(q[None], frames, 0))


@pytest.fixture(scope="module")
def walk(skel) -> Motion:
    return circle_walk(skel, 30.0)


@pytest.fixture(scope="module")
def camera() -> Camera:
    return ring_cameras(1)[0]


def noise_profile(name: str) -> KeypointNoise:
    return load_noise_profile(name).keypoints


def person_size(uv_px: np.ndarray, in_view: np.ndarray) -> np.ndarray:
    """sqrt of the in-view keypoints' box area per frame, written out loop by loop."""
    out = np.zeros(len(uv_px))
    for f in range(len(uv_px)):
        uv = uv_px[f, in_view[f]]
        if len(uv) >= 2:
            out[f] = np.sqrt(np.prod(uv.max(axis=0) - uv.min(axis=0)))
    return out


def binomial_ok(hits: np.ndarray, p: float) -> bool:
    """``hits`` (bool array) has a rate within 4 binomial sigmas of p."""
    n = hits.size
    return abs(hits.sum() - n * p) <= 4.0 * np.sqrt(n * p * (1 - p)) + 1.0


# ------------------------------------------------------------------ clean


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_clean_keypoints_are_the_exact_projection(skel, walk, layout):
    camera = Camera.look_at("cam", 1280, 720, 1300.0, (3.5, 0.5, 1.3), (0.0, 0.0, 0.9),
                            dist=(-0.2, 0.05, 1e-3, -1e-3, 0.0))
    track, truth = simulate_keypoints(walk, camera, layout, noise_profile("clean"),
                                      np.random.default_rng(0))
    p_world = walk.points_world(LAYOUTS[layout].landmarks)
    uv, _ = camera.project(p_world.reshape(-1, 3))
    uv = uv.reshape(p_world.shape[:2] + (2,))
    in_view = camera.visible(p_world.reshape(-1, 3)).reshape(p_world.shape[:2])
    np.testing.assert_array_equal(truth.in_view, in_view)
    assert 0.5 < in_view.mean() < 1.0  # the walk leaves this narrower camera's view at times
    np.testing.assert_allclose(track.uv_px[in_view], uv[in_view], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(track.conf, in_view.astype(float))
    assert np.all(np.isnan(track.uv_px[~in_view]))
    assert track.names == LAYOUTS[layout].names
    np.testing.assert_array_equal(track.t_s, walk.t_s)
    assert not (truth.outlier.any() or truth.missed.any() or truth.swapped.any()
                or truth.no_detection.any())


def test_keypoints_behind_the_camera_are_not_detected(skel, walk):
    # a camera in the middle of the circle: the walker passes behind it
    camera = Camera.look_at("centre", 1920, 1080, 1400.0, (0.0, 0.0, 1.4), (1.0, 0.0, 1.0))
    track, truth = simulate_keypoints(walk, camera, "coco17", noise_profile("realistic"),
                                      np.random.default_rng(1))
    p_cam = walk.points_world(LAYOUTS["coco17"].landmarks) @ camera.R_cam_world.T
    behind = p_cam[..., 2] + camera.t_cam_world[2] <= 0
    assert behind.mean() > 0.3
    assert not truth.in_view[behind].any()
    hidden = ~truth.by_column(truth.in_view)  # columns whose body point is out of view
    assert np.all(track.conf[hidden] == 0)
    assert np.all(np.isnan(track.uv_px[hidden]))


# ------------------------------------------------------------------ noise statistics


@pytest.mark.parametrize("profile", ["realistic", "harsh"])
def test_pixel_noise_and_confidence_follow_the_profile(walk, camera, profile):
    noise = noise_profile(profile)
    track, truth = simulate_keypoints(walk, camera, "coco17", noise, np.random.default_rng(2))
    size = person_size(truth.uv_true_px, truth.in_view)
    np.testing.assert_allclose(truth.person_size_px, size, rtol=1e-12)
    kappa = 2.0 * np.array(LAYOUTS["coco17"].oks_sigma)
    sigma = noise.noise_scale * kappa[None, :] * size[:, None]
    clean = truth.detected & ~truth.outlier & ~truth.swapped[:, None]
    residual = track.uv_px - truth.uv_true_px
    for occluded, factor, mean, std in (
        (False, 1.0, noise.conf_visible_mean, noise.conf_visible_std),
        (True, noise.occluded_noise_factor, noise.conf_occluded_mean, noise.conf_occluded_std),
    ):
        sel = clean & (truth.occluded == occluded)
        assert sel.sum() > 1000
        z = residual[sel] / (factor * sigma[sel])[:, None]
        np.testing.assert_allclose(z.std(axis=0), 1.0, atol=0.05)  # per axis, ~1% expected
        np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=0.05)
        np.testing.assert_allclose(truth.sigma_px[sel], factor * sigma[sel], rtol=1e-12)
        conf = track.conf[sel]
        assert conf.min() >= CONF_MIN and conf.max() <= 1.0
        assert conf.mean() == pytest.approx(mean, abs=0.02)  # clipping shifts it a little
        assert conf.std() == pytest.approx(std, abs=0.02)
    # outliers: confident (visible-like) and no farther than the jump scale beyond the noise
    out = truth.outlier & ~truth.swapped[:, None]
    assert track.conf[out].mean() == pytest.approx(noise.conf_visible_mean, abs=0.05)
    jump = np.linalg.norm(residual[out], axis=-1)
    bound = noise.outlier_jump_scale * size[:, None] + 6 * noise.occluded_noise_factor * sigma
    assert np.all(jump <= np.broadcast_to(bound, out.shape)[out])


@pytest.mark.parametrize("profile", ["realistic", "harsh"])
def test_event_rates_follow_the_profile(walk, camera, profile):
    noise = noise_profile(profile)
    track, truth = simulate_keypoints(walk, camera, "coco17", noise, np.random.default_rng(3))
    assert truth.in_view.all()  # the default camera sees the whole walk
    frame_ok = ~truth.no_detection
    assert binomial_ok(truth.no_detection, noise.no_detection_rate)
    assert binomial_ok(truth.missed[frame_ok], noise.miss_rate)
    assert binomial_ok(truth.outlier[truth.detected], noise.outlier_rate)
    assert binomial_ok(truth.swapped[frame_ok], noise.swap_rate)
    assert not (truth.swapped & truth.no_detection).any()
    # what the track shows for each event
    assert np.all(track.conf[truth.no_detection] == 0)
    assert np.all(np.isnan(track.uv_px[truth.no_detection]))
    missed = truth.by_column(truth.missed)
    assert np.all(track.conf[missed] == 0) and np.all(np.isnan(track.uv_px[missed]))
    assert np.all(track.conf[truth.by_column(truth.detected)] >= CONF_MIN)


def test_a_swap_exchanges_every_left_right_pair(walk, camera):
    noise = replace(noise_profile("clean"), swap_rate=1.0)
    track, truth = simulate_keypoints(walk, camera, "body25", noise, np.random.default_rng(4))
    assert truth.swapped.all()
    names = LAYOUTS["body25"].names
    perm = swap_permutation("body25")
    np.testing.assert_array_equal(perm[perm], np.arange(len(perm)))
    for k, j in enumerate(perm):
        a, b = names[k], names[j]
        if a in ("Nose", "Neck", "MidHip"):
            assert j == k
        else:
            assert a[0] != b[0] and a[1:] == b[1:]  # RKnee <-> LKnee
    np.testing.assert_allclose(track.uv_px, truth.uv_true_px[:, perm], atol=1e-9)


# ------------------------------------------------------------------ occlusion


def arm_across_chest(skel: Skeleton) -> np.ndarray:
    """Left arm forward at shoulder height, forearm bent across in front of the chest."""
    q = skel.zero_pose()
    q[skel.dof_index("l_shoulder_flexion")] = np.pi / 2
    q[skel.dof_index("l_elbow_flexion")] = np.pi / 2
    return q


def occluded_names(motion: Motion, position_world, layout: str = "coco17") -> set[str]:
    camera = Camera.look_at("cam", 1920, 1080, 1400.0, position_world, (0.0, 0.0, 0.9))
    _, truth = simulate_keypoints(motion, camera, layout, noise_profile("clean"),
                                  np.random.default_rng(0))
    assert truth.in_view.all()
    assert (truth.occluded == truth.occluded[0]).all()  # a still pose
    return {n for n, o in zip(LAYOUTS[layout].names, truth.occluded[0], strict=True) if o}


def test_wrist_behind_the_torso_is_occluded_and_visible_from_the_other_side(skel):
    motion = still(skel, arm_across_chest(skel))
    wrist = motion.points_world(["l_wrist"])[0, 0]
    assert wrist[0] > 0.25 and wrist[1] < 0.0  # in front of the chest, right of the midline
    assert "left_wrist" in occluded_names(motion, (-4.5, 0.0, 1.4))  # seen from behind
    assert "left_wrist" not in occluded_names(motion, (4.5, 0.0, 1.4))  # from the front


def test_t_pose_occlusion_from_the_front_side_and_back(skel):
    motion = still(skel, skel.zero_pose())
    assert occluded_names(motion, (4.5, 0.0, 1.4)) == set()
    assert occluded_names(motion, (3.2, 3.2, 1.4)) == {"right_ear"}
    from_behind = occluded_names(motion, (-4.5, 0.0, 1.4))
    assert from_behind == {"nose", "left_eye", "right_eye"}
    from_left = occluded_names(motion, (0.0, 4.5, 1.2))
    right_side = {f"right_{p}" for p in ("ear", "shoulder", "elbow", "wrist", "hip", "knee",
                                         "ankle")}
    assert right_side <= from_left
    assert not {"nose", "left_eye", "left_ear", "left_hip", "left_knee"} & from_left
    assert "RHeel" in occluded_names(motion, (0.0, 4.5, 0.5), "body25b")  # low camera
    assert "LHeel" in occluded_names(motion, (4.5, 0.0, 1.4), "body25b")  # behind the foot
    assert "LHeel" not in occluded_names(motion, (-4.5, 0.0, 1.4), "body25b")


def test_occlusion_model_skips_the_flesh_a_keypoint_sits_in(skel):
    capsules = body_capsules(skel)
    segments, offsets = skel.keypoints("coco17")
    radii, depth = occlusion_model(skel, capsules, segments, offsets)
    names = LAYOUTS["coco17"].names
    bone_of = [skel.joint_names[b] for b in capsules.bones]

    def radius(keypoint: str, bone: str) -> np.ndarray:
        return radii[names.index(keypoint), [i for i, b in enumerate(bone_of) if b == bone]]

    assert np.all(radius("left_knee", "l_hip") == 0)  # parent bone
    assert np.all(radius("left_knee", "l_knee") == 0)  # own bone, on its axis
    assert np.all(radius("left_knee", "r_knee") > 0)  # the other leg
    assert np.all(radius("left_shoulder", "spine2") == 0)  # touches the chest at rest
    assert np.all(radius("left_wrist", "spine2") > 0)
    assert 0 < radius("nose", "head")[0] <= capsules.radius_m[bone_of.index("head")]
    assert depth[names.index("nose")] == 0.0
    assert depth[names.index("left_hip")] == pytest.approx(0.09)


def test_segment_distance_matches_dense_sampling():
    rng = np.random.default_rng(5)
    p0, p1, q0, q1 = rng.normal(size=(4, 200, 3))
    q1[:20] = q0[:20]  # point vs segment
    p1[20:40] = p0[20:40]  # segment vs point
    p1[40:50], q1[40:50] = p0[40:50], q0[40:50]  # point vs point
    q1[50:70] = q0[50:70] + 2.0 * (p1[50:70] - p0[50:70])  # parallel segments
    got = segment_distance(p0, p1, q0, q1)
    s = np.linspace(0.0, 1.0, 401)[:, None]
    for i in range(len(got)):
        a = p0[i] + s * (p1[i] - p0[i])  # (S, 3)
        b = q0[i] + s * (q1[i] - q0[i])
        dense = np.linalg.norm(a[:, None] - b[None, :], axis=-1).min()
        assert dense - 1e-2 <= got[i] <= dense + 1e-12


# ------------------------------------------------------------------ timing, rate, determinism


def test_same_seed_same_detections_and_the_track_validates(walk, camera):
    noise = noise_profile("harsh")
    a, truth_a = simulate_keypoints(walk, camera, "blazepose33", noise, np.random.default_rng(7))
    b, truth_b = simulate_keypoints(walk, camera, "blazepose33", noise, np.random.default_rng(7))
    c, _ = simulate_keypoints(walk, camera, "blazepose33", noise, np.random.default_rng(8))
    np.testing.assert_array_equal(a.uv_px, b.uv_px)
    np.testing.assert_array_equal(a.conf, b.conf)
    for field in fields(truth_a):
        np.testing.assert_array_equal(getattr(truth_a, field.name), getattr(truth_b, field.name))
    assert not np.array_equal(a.conf, c.conf)
    again = KeypointTrack(layout=a.layout, names=a.names, t_s=a.t_s, uv_px=a.uv_px, conf=a.conf)
    assert again.uv_px.shape == (walk.n_frames, 33, 2)


def test_camera_rate_takes_every_kth_motion_frame_or_is_refused(walk, camera):
    noise = replace(noise_profile("realistic"), rate_hz=30.0)
    track, truth = simulate_keypoints(walk, camera, "coco17", noise, np.random.default_rng(0))
    np.testing.assert_array_equal(truth.motion_frame, np.arange(0, walk.n_frames, 2))
    np.testing.assert_array_equal(track.t_s, walk.t_s[::2])
    for rate_hz in (45.0, 120.0):
        with pytest.raises(ValueError, match="whole fraction of the motion's rate"):
            simulate_keypoints(walk, camera, "coco17", replace(noise, rate_hz=rate_hz),
                               np.random.default_rng(0))


def test_unknown_layout_is_refused(walk, camera):
    with pytest.raises(ValueError, match="unknown keypoint layout 'coco18'"):
        simulate_keypoints(walk, camera, "coco18", noise_profile("clean"),
                           np.random.default_rng(0))
