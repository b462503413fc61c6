"""fgposer.detect: model lookup, MoveNet and BlazePose on synthetic and real video frames."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from fgposer.body.keypoints import BLAZEPOSE33, COCO17
from fgposer.detect import models
from fgposer.detect.blazepose import roi_from_points, roi_image_A_crop, ssd_anchors
from fgposer.detect.video import detect_video

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
SESSION = SHARED / "data" / "pose2sim" / "S00_Demo_Session" / "S00_P00_SingleParticipant"
STATIC = SESSION / "S00_P00_T00_StaticTrial"
BALANCING = SESSION / "S00_P00_T01_BalancingTrial"
SPORTS2D = SHARED / "data" / "sports2d" / "demo.mp4"


CLIP = Path(__file__).resolve().parent / "data" / "walk_sports2d_12frames.mp4"


def _models_dir(name: str = "movenet_thunder") -> Path:
    """Skip unless ``name`` is found (the bundled default alone does not count for others)."""
    try:
        return models.model_path(name).parent
    except FileNotFoundError as exc:
        pytest.skip(f"ONNX model {name} not found (build it as in tools/build_models.md): "
                    f"{exc}")


def _frames(path: Path, n: int) -> list[np.ndarray]:
    if not path.is_file():
        pytest.skip(f"real video not found at {path} (../shared/data beside the repository)")
    cap = cv2.VideoCapture(str(path))
    frames = []
    while len(frames) < n:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    assert frames, f"cannot read {path}"
    return frames


@pytest.fixture(scope="module")
def movenet():
    from fgposer.detect import MoveNet

    return MoveNet("lightning")  # found on every machine: the package ships it


@pytest.fixture(scope="module")
def blazepose():
    from fgposer.detect import BlazePose

    _models_dir("pose_landmark_full")
    _models_dir("pose_detection")
    return BlazePose("full")


# --- no models needed ---------------------------------------------------------------------

def test_missing_models_dir_lists_places_and_build_doc(tmp_path, monkeypatch):
    monkeypatch.setenv(models.ENV_VAR, str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="build_models.md") as info:
        models.model_path("movenet_thunder")
    assert str(tmp_path / "nowhere") in str(info.value)
    assert str(models.BUNDLED_DIR) in str(info.value)


def test_the_default_model_ships_with_the_package(tmp_path, monkeypatch):
    """With nothing on the search path, the default model is the package's own copy, with
    its licence notice and the checksum of the recipe's output beside it."""
    import hashlib

    monkeypatch.setenv(models.ENV_VAR, str(tmp_path / "nowhere"))
    path = models.model_path("movenet_lightning")
    assert path == models.BUNDLED_DIR / "movenet_lightning.onnx"
    notice = (models.BUNDLED_DIR / "NOTICE.txt").read_text()
    assert "Apache License, Version 2.0" in notice
    assert hashlib.sha256(path.read_bytes()).hexdigest() in notice
    assert "Apache License" in (models.BUNDLED_DIR / "LICENSE-Apache-2.0.txt").read_text()


def test_bundled_model_detects_the_shipped_clip(tmp_path, monkeypatch):
    """The shipped default model on a shipped clip (12 frames of the Sports2D demo walk,
    BSD-3-Clause, tests/data/LICENSE-sports2d.txt): needs nothing outside the repository."""
    from fgposer.detect import MoveNet

    monkeypatch.setenv(models.ENV_VAR, str(tmp_path / "nowhere"))
    track = detect_video(CLIP, MoveNet("lightning"))
    assert track.uv_px.shape == (12, 17, 2)
    assert (track.conf > 0.3).mean() > 0.8
    y = np.nanmedian(track.uv_px[..., 1], axis=0)  # image rows, down
    i = COCO17.index
    assert (y[i("nose")] < y[i("left_shoulder")] < y[i("left_hip")] < y[i("left_knee")]
            < y[i("left_ankle")])
    with pytest.raises(ValueError, match="unknown model"):
        models.model_path("no_such_model")


def test_explicit_dir_wins_over_env(tmp_path, monkeypatch):
    (tmp_path / "movenet_lightning.onnx").write_bytes(b"")
    monkeypatch.setenv(models.ENV_VAR, str(tmp_path / "other"))
    assert models.model_path("movenet_lightning", tmp_path) == tmp_path / "movenet_lightning.onnx"


def test_ssd_anchors_match_the_detector_output():
    anchors = ssd_anchors()
    assert anchors.shape == (2254, 2)
    np.testing.assert_allclose(anchors[0], [0.5 / 28, 0.5 / 28])
    np.testing.assert_allclose(anchors[1], anchors[0])  # 2 anchors per cell
    np.testing.assert_allclose(anchors[-1], [6.5 / 7, 6.5 / 7])


def test_roi_upright_and_affine_round_trip():
    centre, side, rotation = roi_from_points(np.array([100.0, 200.0]), np.array([100.0, 100.0]))
    assert rotation == pytest.approx(0.0) and side == pytest.approx(250.0)
    _, _, tilted = roi_from_points(np.array([0.0, 0.0]), np.array([1.0, -1.0]))
    assert tilted == pytest.approx(np.pi / 4)  # alignment point up-right -> up tilts to +u
    image_A_crop = roi_image_A_crop(np.array([50.0, 60.0]), 512.0, 0.3)
    centre_px = image_A_crop[:, :2] @ [128.0, 128.0] + image_A_crop[:, 2]
    np.testing.assert_allclose(centre_px, [50.0, 60.0])


def test_detect_video_errors(tmp_path, movenet):
    with pytest.raises(FileNotFoundError, match="not found"):
        detect_video(tmp_path / "missing.mp4", movenet)
    bad = tmp_path / "bad.mp4"
    bad.write_text("not a video")
    with pytest.raises(ValueError, match="bad.mp4"):
        detect_video(bad, movenet)


# --- MoveNet ------------------------------------------------------------------------------

def _plausible_coco(uv: np.ndarray, conf: np.ndarray, min_confident: float) -> None:
    i = COCO17.index
    body = [i(n) for n in COCO17.names[5:]]
    assert np.mean(conf[body] > 0.3) >= min_confident, conf
    for side in ("left", "right"):
        assert uv[i(f"{side}_shoulder"), 1] < uv[i(f"{side}_hip"), 1]
        assert uv[i(f"{side}_hip"), 1] < uv[i(f"{side}_knee"), 1] < uv[i(f"{side}_ankle"), 1]


def test_movenet_synthetic_image(movenet):
    movenet.reset()
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    uv, conf = movenet.detect(frame)
    assert uv.shape == (17, 2) and conf.shape == (17,)
    assert np.isfinite(uv).all() and ((conf >= 0) & (conf <= 1)).all()
    with pytest.raises(ValueError, match="frame_bgr"):
        movenet.detect(frame[..., 0])


# sports2d: a small, backlit person (against the sun) -> lower scores for Lightning
@pytest.mark.parametrize(("video", "min_confident"),
                         [(STATIC / "videos" / "cam01.mp4", 0.75), (SPORTS2D, 0.5)],
                         ids=["pose2sim_static", "sports2d"])
def test_movenet_real_frames_plausible(movenet, video, min_confident):
    movenet.reset()
    for frame in _frames(video, 6):
        uv, conf = movenet.detect(frame)
        _plausible_coco(uv, conf, min_confident)


def _openpose_subject(path: Path) -> np.ndarray:
    """The BODY_25B keypoints (25, 3) of the person with the largest box in one JSON file."""
    best, best_area = None, -1.0
    for person in json.loads(path.read_text())["people"]:
        k = np.array(person["pose_keypoints_2d"], float).reshape(-1, 3)
        seen = k[k[:, 2] > 0, :2]
        area = float(np.prod(np.ptp(seen, axis=0))) if len(seen) else 0.0
        if area > best_area:
            best, best_area = k, area
    return best


def test_movenet_matches_openpose_on_pose2sim(movenet):
    # The static trial's JSON does not show the pose of its videos (T-pose in the video, arms
    # down in the JSON: >350 px apart for every camera pairing), so the comparison uses the
    # balancing trial, whose JSON matches its videos.
    frames = _frames(BALANCING / "videos" / "cam01.mp4", 10)
    jsons = sorted((BALANCING / "pose" / "cam01_json").glob("*.json"))[: len(frames)]
    movenet.reset()
    dist = []
    for frame, path in zip(frames, jsons, strict=True):
        uv, conf = movenet.detect(frame)
        ref = _openpose_subject(path)[:17]  # BODY_25B starts in COCO-17 order
        d = np.linalg.norm(uv - ref[:, :2], axis=1)
        d[ref[:, 2] <= 0] = np.nan
        dist.append(d)
    median_px = np.nanmedian(np.array(dist), axis=0)
    # the subject has their back to cam01: MoveNet's face points are guesses, so body only
    assert np.nanmedian(median_px[5:]) < 20.0, median_px
    assert np.nanmax(median_px[5:]) < 40.0, median_px


def test_detect_video_movenet_track(movenet):
    path = STATIC / "videos" / "cam01.mp4"
    if not path.is_file():
        pytest.skip(f"real video not found at {path}")
    calls = []
    track = detect_video(path, movenet, progress=lambda i, n: calls.append((i, n)),
                         max_frames=5)
    assert track.layout == "coco17" and track.uv_px.shape == (5, 17, 2)
    np.testing.assert_allclose(np.diff(track.t_s), 1 / 60)
    assert calls[-1][0] == 5
    assert (np.isnan(track.uv_px[..., 0]) == (track.conf == 0)).all()


# --- BlazePose ----------------------------------------------------------------------------

def test_blazepose_synthetic_image(blazepose):
    blazepose.reset()
    uv, conf = blazepose.detect(np.zeros((240, 320, 3), np.uint8))
    assert uv.shape == (33, 2) and conf.shape == (33,)
    assert (conf == 0).all() and np.isnan(uv).all()  # no person in a black image


def test_blazepose_feet_on_static_trial(blazepose):
    i = BLAZEPOSE33.index
    blazepose.reset()
    blazepose.detector_runs = 0
    for frame in _frames(STATIC / "videos" / "cam01.mp4", 6):
        uv, conf = blazepose.detect(frame)
        assert np.isfinite(uv).all()
        assert np.mean(conf[11:] > 0.5) > 0.8, conf
        for side in ("left", "right"):
            for foot in ("heel", "foot_index"):
                k = i(f"{side}_{foot}")
                assert conf[k] > 0.5
                assert uv[k, 1] > uv[i(f"{side}_knee"), 1] > uv[i(f"{side}_hip"), 1]
                assert np.linalg.norm(uv[k] - uv[i(f"{side}_ankle")]) < 120.0
            assert uv[i(f"{side}_shoulder"), 1] < uv[i(f"{side}_hip"), 1]
    assert blazepose.detector_runs == 1  # tracked from the landmarks after the first frame


def test_blazepose_small_person_in_wide_frame(blazepose):
    i = BLAZEPOSE33.index
    blazepose.reset()
    track = detect_video(SPORTS2D, blazepose, max_frames=5) if SPORTS2D.is_file() else \
        pytest.skip(f"real video not found at {SPORTS2D}")
    assert track.layout == "blazepose33" and track.uv_px.shape == (5, 33, 2)
    for uv in track.uv_px:
        for side in ("left", "right"):
            assert uv[i(f"{side}_shoulder"), 1] < uv[i(f"{side}_hip"), 1] < \
                uv[i(f"{side}_ankle"), 1]
