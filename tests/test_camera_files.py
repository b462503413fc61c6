"""Camera files in both dialects (fgposer's rig TOML, Pose2Sim's calibration TOML), read by
one reader everywhere, and the commands chained: calibrate floor -> detect --calibration,
calibrate import -> simulate --cameras."""

import dataclasses

import cv2
import numpy as np
import pytest
from conftest import SHARED_DATA, fgposer_in_process
from test_camera_calibration import (
    FLOOR_SQUARE_M,
    HEIGHT_PX,
    K_TRUE,
    WIDTH_PX,
    floor_truth,
    render_floor,
)

from fgposer.camera_calibration import save_intrinsics
from fgposer.errors import FgposerError
from fgposer.io.calibration_toml import read_cameras, write_calibration_toml
from fgposer.io.camera_rig import save_camera_rig
from fgposer.sim.cameras import ring_cameras

POSE2SIM_CALIB = SHARED_DATA / "pose2sim" / "S00_Demo_Session" / "S00_Calibration" / \
    "Calib_qualisys.toml"


def _same(a, b, atol=1e-12):
    assert (a.name, a.width_px, a.height_px) == (b.name, b.width_px, b.height_px)
    for key in ("K", "dist", "R_cam_world", "t_cam_world"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), atol=atol, err_msg=key)


def test_pose2sim_dialect_round_trip(tmp_path):
    cameras = ring_cameras(3)
    cameras[1] = dataclasses.replace(cameras[1], dist=np.array([-0.1, 0.02, 1e-3, -2e-3, 4e-3]))
    write_calibration_toml(cameras, tmp_path / "Calib.toml")
    back = list(read_cameras(tmp_path / "Calib.toml").values())
    assert len(back) == 3
    for a, b in zip(cameras, back, strict=True):
        _same(a, b, atol=1e-9)
    text = (tmp_path / "Calib.toml").read_text()
    assert "[cam_01]" in text and "[metadata]" in text and "fisheye = false" in text


def test_both_dialects_read_the_same(tmp_path):
    cameras = ring_cameras(2)
    save_camera_rig(cameras, tmp_path / "rig.toml")
    write_calibration_toml(cameras, tmp_path / "Calib.toml")
    for a, b in zip(read_cameras(tmp_path / "rig.toml").values(),
                    read_cameras(tmp_path / "Calib.toml").values(), strict=True):
        _same(a, b, atol=1e-9)


def test_writer_refuses_duplicate_names(tmp_path):
    camera = ring_cameras(1)[0]
    with pytest.raises(FgposerError, match="unique"):
        write_calibration_toml([camera, camera], tmp_path / "x.toml")
    assert not (tmp_path / "x.toml").exists()


@pytest.mark.skipif(not POSE2SIM_CALIB.is_file(), reason=f"{POSE2SIM_CALIB} not found")
def test_a_real_pose2sim_calibration_survives_our_writer(tmp_path):
    cameras = list(read_cameras(POSE2SIM_CALIB).values())
    write_calibration_toml(cameras, tmp_path / "Calib.toml")
    for a, b in zip(cameras, read_cameras(tmp_path / "Calib.toml").values(), strict=True):
        _same(a, b, atol=1e-9)


def _fgposer(*args, cwd):
    return fgposer_in_process(*args, cwd=cwd)


@pytest.mark.parametrize("dialect", ["fgposer", "pose2sim"])
def test_calibrate_floor_then_simulate_and_detect_with_it(tmp_path, dialect):
    """calibrate floor writes a camera file every command reads: simulate --cameras places
    the camera there; detect --calibration takes it for the video's camera."""
    save_intrinsics({"K": K_TRUE.tolist(), "dist": [0.0] * 5, "width_px": WIDTH_PX,
                     "height_px": HEIGHT_PX, "rms_px": 0.1}, tmp_path / "intrinsics.toml")
    truth, _ = floor_truth()
    image = render_floor(truth)
    cv2.imwrite(str(tmp_path / "floor.png"), image)
    done = _fgposer("calibrate", "floor", "floor.png", "--intrinsics", "intrinsics.toml",
                    "--square", str(FLOOR_SQUARE_M), "--dialect", dialect, "-o", "cam.toml",
                    cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    (camera,) = read_cameras(tmp_path / "cam.toml").values()
    assert np.linalg.norm(camera.position_world - truth.position_world) < 0.02

    done = _fgposer("simulate", "--duration", "7", "--cameras", "cam.toml", "-o", "sim",
                    cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "1 camera(s)" in done.stdout

    video = cv2.VideoWriter(str(tmp_path / "floor.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0,
                            (WIDTH_PX, HEIGHT_PX))
    frame = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image
    for _ in range(5):
        video.write(frame)
    video.release()
    # the default model: ../shared/models when there, else the one the package ships
    done = _fgposer("detect", "floor.mp4", "--calibration", "cam.toml", "-o", "det",
                    cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "uncalibrated" not in done.stderr


def test_calibrate_import_converts_between_dialects(tmp_path):
    save_camera_rig(ring_cameras(2), tmp_path / "rig.toml")
    done = _fgposer("calibrate", "import", "rig.toml", "--dialect", "pose2sim", "-o",
                    "Calib.toml", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    done = _fgposer("calibrate", "import", "Calib.toml", "-o", "rig2.toml", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    for a, b in zip(read_cameras(tmp_path / "rig.toml").values(),
                    read_cameras(tmp_path / "rig2.toml").values(), strict=True):
        _same(a, b, atol=1e-9)
    done = _fgposer("simulate", "--duration", "7", "--cameras", "Calib.toml", "-o", "sim",
                    cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "2 camera(s)" in done.stdout
