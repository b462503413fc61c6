"""Pose2Sim-style TOML calibrations: the real files, errors on hand-written ones, files written
by tests/write_pose2sim.py, fgposer rig files and camera lookup by name."""

from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA
from write_pose2sim import rotation_vector, write_pose2sim_calibration

from fgposer.camera import Camera
from fgposer.geometry import exp_so3
from fgposer.io.calibration_toml import (
    CalibrationError,
    find_camera,
    read_calibration_toml,
    read_cameras,
)
from fgposer.io.camera_rig import save_camera_rig
from fgposer.sim.cameras import ring_cameras

POSE2SIM_CALIB = SHARED_DATA / "pose2sim/S00_Demo_Session/S00_Calibration/Calib_qualisys.toml"
SPORTS2D_CALIB = SHARED_DATA / "sports2d/Calib_demo.toml"

CAMERA = """
[cam_a]
name = "cam_a"
size = [ 640.0, 480.0]
matrix = [ [ 500.0, 0.0, 320.0], [ 0.0, 500.0, 240.0], [ 0.0, 0.0, 1.0]]
distortions = [ 0.1, -0.01, 0.001, 0.002]
rotation = [ 0.1, 0.2, 0.3]
translation = [ 0.5, -0.2, 3.0]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"""


def test_hand_written(tmp_path):
    path = tmp_path / "calib.toml"
    path.write_text(CAMERA)
    cams = read_calibration_toml(path)
    assert list(cams) == ["cam_a"]
    cam = cams["cam_a"]
    assert (cam.width_px, cam.height_px) == (640, 480)
    np.testing.assert_allclose(cam.dist, [0.1, -0.01, 0.001, 0.002, 0.0])
    np.testing.assert_allclose(cam.R_cam_world, exp_so3(np.array([0.1, 0.2, 0.3])))
    np.testing.assert_allclose(cam.t_cam_world, [0.5, -0.2, 3.0])


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("distortions = [ 0.1, -0.01, 0.001, 0.002]", "distortions = [0.1]",
         r"\[cam_a\]: key 'distortions': expected"),
        ("translation = [ 0.5, -0.2, 3.0]", "", r"\[cam_a\]: missing key 'translation'"),
        ("fisheye = false", "fisheye = true", r"\[cam_a\]: key 'fisheye'"),
        ("size = [ 640.0, 480.0]", "size = [640.5, 480]", r"\[cam_a\]: key 'size'"),
        ("[ 0.0, 500.0, 240.0]", "[ 1.0, 500.0, 240.0]", r"\[cam_a\]: K: expected"),
    ],
)
def test_errors_name_file_camera_and_key(tmp_path, old, new, match):
    path = tmp_path / "calib.toml"
    path.write_text(CAMERA.replace(old, new))
    with pytest.raises(CalibrationError, match=match) as info:
        read_calibration_toml(path)
    assert str(path) in str(info.value)


def test_bad_toml(tmp_path):
    path = tmp_path / "calib.toml"
    path.write_text("[cam\n")
    with pytest.raises(CalibrationError, match="invalid TOML"):
        read_calibration_toml(path)


def _require(path: Path) -> Path:
    if not path.is_file():
        pytest.skip(f"real calibration not found at {path} (../shared/data beside the "
                    f"repository); this test needs it")
    return path


def test_pose2sim_demo():
    cams = read_calibration_toml(_require(POSE2SIM_CALIB))
    assert list(cams) == ["cam_01", "cam_02", "cam_03", "cam_04"]
    for cam in cams.values():
        # portrait 1088 x 1920: size is [width, height], and cx lies near width / 2
        assert (cam.width_px, cam.height_px) == (1088, 1920)
        assert abs(cam.cx - 544) < 40 and abs(cam.cy - 960) < 40
        assert cam.dist[4] == 0.0
        # the cameras stand about 1-2 m above the Z-up world's floor, 3-5 m from the origin
        assert 0.5 < cam.position_world[2] < 2.5
        assert 2.0 < np.linalg.norm(cam.position_world) < 6.0


def test_sports2d_demo():
    cams = read_calibration_toml(_require(SPORTS2D_CALIB))
    cam = cams["demo"]
    assert (cam.width_px, cam.height_px) == (1768, 994)
    assert cam.fx == pytest.approx(2520.0897058227038)
    np.testing.assert_array_equal(cam.dist, np.zeros(5))


def test_pose2sim_demo_lookup_by_video_name():
    """The demo's videos are cam01..cam04, its calibration tables cam_01..cam_04."""
    cams = read_cameras(_require(POSE2SIM_CALIB))
    assert list(cams) == ["cam_01", "cam_02", "cam_03", "cam_04"]
    for i in range(1, 5):
        assert find_camera(cams, f"cam0{i}", str(POSE2SIM_CALIB)) is cams[f"cam_0{i}"]


# --------------------------------------------------------------------------- written files


def _cameras(rng: np.random.Generator, names: list[str]) -> list[Camera]:
    """Distorted cameras (no k3) at seeded random poses around the origin."""
    cameras = []
    for name in names:
        position = rng.uniform(-4.0, 4.0, 3) + np.array([0.0, 0.0, 6.0])
        camera = Camera.look_at(name, 1280, 720, rng.uniform(800.0, 1600.0), position,
                                rng.uniform(-0.5, 0.5, 3),
                                dist=(*rng.uniform(-0.1, 0.1, 4), 0.0))
        cameras.append(camera)
    return cameras


def _assert_same(a: Camera, b: Camera) -> None:
    assert (a.width_px, a.height_px) == (b.width_px, b.height_px)
    for field in ("K", "dist", "R_cam_world", "t_cam_world"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=0, atol=1e-9,
                                   err_msg=field)


def test_rotation_vector_inverts_exp_so3():
    rng = np.random.default_rng(5)
    axes = rng.normal(size=(20, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    for axis, angle in zip(axes, np.r_[rng.uniform(0, np.pi, 17), 1e-8, np.pi - 1e-9, np.pi],
                           strict=True):
        R = exp_so3(angle * axis)
        np.testing.assert_allclose(exp_so3(rotation_vector(R)), R, atol=1e-9)


@pytest.mark.parametrize("key_style", ["cam_01", "name"])
def test_written_pose2sim_file_reads_back(tmp_path, key_style):
    cameras = _cameras(np.random.default_rng(3), ["cam01", "side", "top"])
    path = write_pose2sim_calibration(tmp_path / "calib.toml", cameras, key_style=key_style)
    text = path.read_text()
    assert "[metadata]" in text and "fisheye = false" in text
    assert ("[cam_02]" in text) == (key_style == "cam_01")
    back = read_calibration_toml(path)
    assert list(back) == ["cam01", "side", "top"]
    for camera in cameras:
        _assert_same(back[camera.name], camera)
    tables = read_cameras(path)
    keys = ["cam_01", "cam_02", "cam_03"] if key_style == "cam_01" else ["cam01", "side", "top"]
    assert list(tables) == keys
    assert [c.name for c in tables.values()] == ["cam01", "side", "top"]


def test_read_cameras_reads_an_fgposer_rig(tmp_path):
    cameras = ring_cameras(3)
    save_camera_rig(cameras, tmp_path / "rig.toml")
    back = read_cameras(tmp_path / "rig.toml")
    assert list(back) == ["cam0", "cam1", "cam2"]
    for camera in cameras:
        _assert_same(back[camera.name], camera)
    assert find_camera(back, "CAM-2", "rig.toml") is back["cam2"]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[foo]\nbar = 1\n", r"x\.toml: expected a camera calibration.*found top-level keys "
                               r"\['foo'\]"),
        ("title = 'none'\n", "expected a camera calibration"),
        ("[camera.left]\nname = 'left'\nwidth_px = 640\n",
         r"x\.toml: \[camera\.left\]: missing camera key 'height_px'"),
        (CAMERA.replace("distortions = [ 0.1, -0.01, 0.001, 0.002]", ""),
         r"x\.toml \[cam_a\]: missing key 'distortions'"),
    ],
)
def test_read_cameras_errors(tmp_path, text, match):
    path = tmp_path / "x.toml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=match):
        read_cameras(path)


def test_a_pose2sim_camera_named_camera_is_not_a_rig(tmp_path):
    path = tmp_path / "calib.toml"
    path.write_text(CAMERA.replace("[cam_a]", "[camera]"))
    cams = read_cameras(path)
    assert list(cams) == ["camera"] and cams["camera"].name == "cam_a"


# --------------------------------------------------------------------------- find_camera


def test_find_camera_by_table_or_name(tmp_path):
    """Older Pose2Sim: [cam_01] name = "left"; either finds the camera, normalised or not."""
    path = write_pose2sim_calibration(
        tmp_path / "c.toml", _cameras(np.random.default_rng(1), ["left", "right_side"]))
    cams = read_cameras(path)
    left, right = cams["cam_01"], cams["cam_02"]
    for typed in ("cam_01", "cam01", "Cam-1", "CAM 001", "left", "LEFT"):
        assert find_camera(cams, typed, str(path)) is left, typed
    for typed in ("cam_02", "cam2", "right_side", "Right-Side", "rightside"):
        assert find_camera(cams, typed, str(path)) is right, typed


@pytest.mark.parametrize("typed", ["cam01", "cam_01", "Cam-1", "cam1"])
def test_find_camera_normalised_names(typed):
    cams = {c.name: c for c in _cameras(np.random.default_rng(2), ["cam_01", "cam_10"])}
    assert find_camera(cams, typed, "calib.toml") is cams["cam_01"]
    assert find_camera(cams, typed.replace("1", "10"), "calib.toml") is cams["cam_10"]


def test_find_camera_unknown_lists_the_cameras(tmp_path):
    path = write_pose2sim_calibration(
        tmp_path / "c.toml", _cameras(np.random.default_rng(4), ["left", "right"]))
    cams = read_cameras(path)
    with pytest.raises(CalibrationError, match=r"c\.toml: no camera 'cam3'; the cameras are "
                       r"cam_01 \(name 'left'\), cam_02 \(name 'right'\)"):
        find_camera(cams, "cam3", str(path))
    with pytest.raises(CalibrationError, match="no camera 'lef'"):
        find_camera(cams, "lef", str(path))


def test_find_camera_ambiguous():
    cams = {c.name: c for c in _cameras(np.random.default_rng(6), ["cam1", "cam_01", "Cam-2"])}
    # exact names win over the normalised match that would be ambiguous
    assert find_camera(cams, "cam1", "src") is cams["cam1"]
    assert find_camera(cams, "cam_01", "src") is cams["cam_01"]
    with pytest.raises(CalibrationError, match=r"src: camera 'cam01' is ambiguous: it matches "
                       r"cam1, cam_01$"):
        find_camera(cams, "cam01", "src")
    # a table named like another camera's name: an exact match both ways is ambiguous
    a, b = _cameras(np.random.default_rng(7), ["cam_02", "cam_01"])
    swapped = {"cam_01": a, "cam_02": b}
    with pytest.raises(CalibrationError, match="'cam_01' is ambiguous"):
        find_camera(swapped, "cam_01", "src")
