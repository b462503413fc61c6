"""Pose2Sim-style TOML calibrations: the real files and errors on hand-written ones."""

from pathlib import Path

import numpy as np
import pytest

from fgposer.geometry import exp_so3
from fgposer.io.calibration_toml import CalibrationError, read_calibration_toml

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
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
