"""Simulated camera rigs: ring geometry, framing a person and a motion, rig files."""

from __future__ import annotations

import numpy as np
import pytest

from fgposer.body import Skeleton, forward_kinematics
from fgposer.config import config_path
from fgposer.geometry import rotation_z
from fgposer.io.camera_rig import load_camera_rig, save_camera_rig
from fgposer.sim.cameras import (
    RING_FIRST_AZIMUTH_DEG,
    RING_HEIGHT_M,
    RING_LOOK_AT_HEIGHT_M,
    RING_RADIUS_M,
    cameras_for_motion,
    motion_heading_deg,
    ring_cameras,
)
from fgposer.sim.motion import Motion


@pytest.fixture(scope="module")
def skel() -> Skeleton:
    return Skeleton.from_height(1.75)


def azimuth_deg(camera) -> float:
    p = camera.position_world
    return float(np.rad2deg(np.arctan2(p[1], p[0])))


def sliding_motion(skel: Skeleton, start_xy, stop_xy, duration_s: float = 4.0,
                   yaw: float = 0.0) -> Motion:
    """A T-pose (the widest pose) gliding in a straight line at standing height, 60 Hz."""
    t = np.arange(round(duration_s * 60) + 1) / 60.0
    w = (t / t[-1])[:, None]
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, :3] = rotation_z(yaw)
    T[:, :2, 3] = (1 - w) * np.asarray(start_xy) + w * np.asarray(stop_xy)
    T[:, 2, 3] = skel.standing_root_height()
    return Motion(skel, t, T, np.zeros((len(t), skel.n_dof)), name="slide")


# ------------------------------------------------------------------ ring geometry


def test_ring_cameras_sit_on_the_ring_and_look_at_the_centre():
    center = np.array([1.0, -2.0, 0.0])
    cameras = ring_cameras(4, center)
    assert [c.name for c in cameras] == ["cam0", "cam1", "cam2", "cam3"]
    target = center + [0.0, 0.0, RING_LOOK_AT_HEIGHT_M]
    for i, camera in enumerate(cameras):
        offset = camera.position_world - center
        assert np.hypot(*offset[:2]) == pytest.approx(RING_RADIUS_M)
        assert offset[2] == pytest.approx(RING_HEIGHT_M)
        azimuth = np.rad2deg(np.arctan2(offset[1], offset[0]))
        expected = RING_FIRST_AZIMUTH_DEG + 90.0 * i
        assert np.cos(np.deg2rad(azimuth - expected)) == pytest.approx(1.0)
        uv, depth = camera.project(target[None])
        np.testing.assert_allclose(uv[0], [camera.cx, camera.cy], atol=1e-9)
        assert depth[0] > 0
        # no roll: the world's up direction points up the image (-v)
        uv_up, _ = camera.project((target + [0.0, 0.0, 0.5])[None])
        assert uv_up[0, 0] == pytest.approx(camera.cx, abs=1e-6)
        assert uv_up[0, 1] < camera.cy


def test_single_camera_sees_a_walk_along_x_from_the_front_left():
    (camera,) = ring_cameras(1)
    assert azimuth_deg(camera) == pytest.approx(45.0)


@pytest.mark.parametrize("n", [0, -1, 1.5, True])
def test_ring_cameras_rejects_a_bad_count(n):
    with pytest.raises(ValueError, match="n: expected a positive number of cameras"):
        ring_cameras(n)


def test_a_person_within_2_m_of_the_centre_is_in_view_of_every_ring_camera(skel):
    """Standing (T-pose), arms raised and mid-stride, anywhere on a grid over the 2 m disc,
    facing 8 ways: every landmark stays 20 px inside every image."""
    names = sorted(skel.landmarks)
    segments, offsets = skel.points(names)
    stride = skel.zero_pose()
    for dof, angle in (("l_shoulder_abduction", -1.3), ("r_shoulder_abduction", -1.3),
                       ("l_hip_flexion", 0.45), ("r_hip_flexion", -0.3),
                       ("r_knee_flexion", 0.6), ("l_shoulder_flexion", -0.4)):
        stride[skel.dof_index(dof)] = angle
    raised = skel.zero_pose()
    raised[[skel.dof_index("l_shoulder_abduction"), skel.dof_index("r_shoulder_abduction")]] = 1.4
    points = []
    for radius in np.linspace(0.0, 2.0, 5):
        for azimuth in np.linspace(0.0, 2 * np.pi, 16, endpoint=False):
            for yaw in np.linspace(0.0, 2 * np.pi, 8, endpoint=False):
                T = np.eye(4)
                T[:3, :3] = rotation_z(yaw)
                T[:3, 3] = [radius * np.cos(azimuth), radius * np.sin(azimuth),
                            skel.standing_root_height()]
                for q in (skel.zero_pose(), stride, raised):
                    points.append(forward_kinematics(skel, T, q).points_world(segments, offsets))
    points = np.concatenate(points)
    for n in (1, 4):
        for camera in ring_cameras(n):
            assert np.all(camera.visible(points, margin_px=20.0)), camera.name


# ------------------------------------------------------------------ cameras_for_motion


def test_cameras_for_motion_frame_a_long_walk_from_farther_away(skel):
    motion = sliding_motion(skel, (3.0, -6.0), (3.0, 8.0), duration_s=10.0, yaw=np.pi / 2)
    points = motion.points_world(sorted(skel.landmarks)).reshape(-1, 3)
    cameras = cameras_for_motion(motion, 3)
    center = np.array([3.0, 1.0])
    radii = [np.hypot(*(c.position_world[:2] - center)) for c in cameras]
    np.testing.assert_allclose(radii, radii[0])
    assert radii[0] > RING_RADIUS_M + 3.0
    for camera in cameras:
        assert np.all(camera.visible(points, margin_px=20.0)), camera.name
    # azimuths from the walking direction (+y): cam0 45 deg to its left front
    assert motion_heading_deg(motion) == pytest.approx(90.0)
    direction = cameras[0].position_world[:2] - center
    assert np.rad2deg(np.arctan2(direction[1], direction[0])) == pytest.approx(135.0)
    # deterministic
    again = cameras_for_motion(motion, 3)
    for a, b in zip(cameras, again, strict=True):
        np.testing.assert_array_equal(a.T_cam_world, b.T_cam_world)


def test_cameras_for_motion_in_place_uses_the_default_ring_and_the_facing_direction(skel):
    motion = sliding_motion(skel, (0.5, 0.5), (0.6, 0.5), yaw=np.pi)  # faces -x, barely moves
    assert motion_heading_deg(motion) == pytest.approx(180.0)
    (camera,) = cameras_for_motion(motion, 1)
    offset = camera.position_world - [0.55, 0.5, 0.0]
    assert np.hypot(*offset[:2]) == pytest.approx(RING_RADIUS_M)
    assert np.rad2deg(np.arctan2(offset[1], offset[0])) == pytest.approx(-135.0)


def test_cameras_for_motion_gives_up_past_max_radius(skel):
    motion = sliding_motion(skel, (0.0, 0.0), (1.0, 0.0))
    with pytest.raises(ValueError, match="does not fit"):
        cameras_for_motion(motion, 2, fx_px=5000.0, max_radius_m=8.0)  # a narrow lens


# ------------------------------------------------------------------ rig files


def assert_same_cameras(a, b, atol=0.0):
    assert [c.name for c in a] == [c.name for c in b]
    for x, y in zip(a, b, strict=True):
        assert (x.width_px, x.height_px) == (y.width_px, y.height_px)
        for field in ("K", "dist", "R_cam_world", "t_cam_world"):
            np.testing.assert_allclose(getattr(x, field), getattr(y, field), rtol=0, atol=atol)


def test_rig_file_round_trip(tmp_path):
    cameras = ring_cameras(3, (0.3, 0.1, 0.0), radius_m=7.25, first_azimuth_deg=-10.0)
    path = tmp_path / "rig.toml"
    save_camera_rig(cameras, path, description="test rig")
    assert_same_cameras(load_camera_rig(path), cameras)


def test_shipped_lab4_rig_is_ring_cameras_4():
    # The shipped file was written on one machine; another machine's libm may differ from it in
    # the last bit of a cosine, so this compares to 1e-12, the round trip above exactly.
    assert_same_cameras(load_camera_rig(config_path("cameras/lab4.toml")), ring_cameras(4),
                        atol=1e-12)


def test_save_rejects_duplicate_names(tmp_path):
    camera = ring_cameras(1)[0]
    with pytest.raises(ValueError, match="duplicate camera name"):
        save_camera_rig([camera, camera], tmp_path / "rig.toml")


GOOD = """
[camera.left]
width_px = 640
height_px = 480
K = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]
dist = [0.0, 0.0, 0.0, 0.0, 0.0]
rvec_cam_world = [0.0, 0.0, 0.0]
t_cam_world = [0.0, 0.0, 3.0]
"""


def test_load_rig_takes_the_name_from_the_table_and_accepts_rvec(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(GOOD)
    (camera,) = load_camera_rig(path)
    assert camera.name == "left"
    np.testing.assert_array_equal(camera.R_cam_world, np.eye(3))


@pytest.mark.parametrize(
    "text, match",
    [
        (GOOD.replace("width_px = 640\n", ""), r"rig.toml: \[camera.left\]: missing camera key "
                                               r"'width_px'"),
        (GOOD.replace("dist = [0.0, 0.0, 0.0, 0.0, 0.0]", "dist = [0.0]"),
         r"rig.toml: \[camera.left\] dist: expected a list of 5 numbers, got \[0.0\]"),
        (GOOD.replace("width_px = 640", "width_px = 640.0"),
         r"rig.toml: \[camera.left\] width_px: expected an integer, got 640.0"),
        (GOOD.replace("[camera.left]\n", "[camera.left]\nname = 'right'\n"),
         r"rig.toml: \[camera.left\] name: expected the table's name 'left', got 'right'"),
        ("name = 'empty'\n", r"rig.toml: expected at least one \[camera.<name>\] table"),
        (GOOD + "\n[cameras.extra]\n", r"rig.toml: unknown key 'cameras' \(did you mean "
                                        r"'camera'\?\); expected 'name', 'description', 'camera'"),
        (GOOD + "focal = 500.0\n", r"rig.toml: \[camera.left\]: unknown key 'focal'"),
        ("[camera.left\n", r"rig.toml: invalid TOML"),
    ],
)
def test_load_rig_errors_name_the_file_and_the_camera(tmp_path, text, match):
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_camera_rig(path)
