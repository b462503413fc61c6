"""OpenPose JSON reader/writer (hand-written files, round trip) and the Pose2Sim demo data."""

import json
from pathlib import Path

import numpy as np
import pytest

from fgposer.body.keypoints import BODY25B, COCO17
from fgposer.io.calibration_toml import read_calibration_toml
from fgposer.io.openpose import (
    OpenPoseError,
    read_openpose,
    read_trc,
    write_openpose_json,
)
from fgposer.recording import KeypointTrack

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
POSE2SIM = SHARED_DATA / "pose2sim/S00_Demo_Session"


def _person(rng, centre, n=25, scale=100.0, missing=()):
    """A (n, 3) person: points around centre (2,) px, c in (0.5, 1], `missing` points c = 0."""
    p = np.empty((n, 3))
    p[:, :2] = np.asarray(centre) + rng.uniform(-scale, scale, (n, 2))
    p[:, 2] = rng.uniform(0.5, 1.0, n)
    p[list(missing)] = 0.0
    return p


def _write(folder: Path, name: str, people) -> None:
    doc = {"people": [{"pose_keypoints_2d": p.ravel().tolist()} for p in people]}
    (folder / name).write_text(json.dumps(doc))


def test_follows_the_subject(tmp_path):
    """Bystander dropped, swapped order followed, a frame with nobody, sorted by number."""
    rng = np.random.default_rng(0)
    subject = _person(rng, (500, 500), scale=150.0, missing=(3,))
    bystander = _person(rng, (900, 400), scale=60.0)
    step = np.array([5.0, 2.0, 0.0])
    frames = [
        [subject, bystander],
        [bystander + step, subject + step],  # swapped order
        [],  # nobody
        [bystander, subject + 2 * step],
    ]
    for i, people in zip([0, 1, 2, 10], frames, strict=True):
        _write(tmp_path, f"clip.{i:05d}.json", people)
    track = read_openpose(tmp_path, layout="body25b", fps=30.0)
    assert track.layout == "body25b" and track.names == BODY25B.names
    np.testing.assert_allclose(track.t_s, np.array([0, 1, 2, 10]) / 30.0)
    for f, shift in ((0, 0), (1, 1), (3, 2)):
        seen = subject[:, 2] > 0
        np.testing.assert_allclose(track.uv_px[f, seen], (subject + shift * step)[seen, :2])
        np.testing.assert_allclose(track.conf[f], subject[:, 2])
    assert np.isnan(track.uv_px[:, 3]).all() and (track.conf[:, 3] == 0).all()
    assert (track.conf[2] == 0).all() and np.isnan(track.uv_px[2]).all()


def test_initial_pixel_picks_the_other_person(tmp_path):
    rng = np.random.default_rng(1)
    big, small = _person(rng, (500, 500), scale=150.0), _person(rng, (900, 400), scale=60.0)
    _write(tmp_path, "a_0.json", [big, small])
    _write(tmp_path, "a_1.json", [small, big])
    track = read_openpose(tmp_path, initial_uv_px=(900, 400))
    assert track.layout == "body25"  # 25 points without a layout
    np.testing.assert_allclose(track.uv_px[:, :, :], np.stack([small, small])[:, :, :2])


def test_coco18_maps_to_coco17(tmp_path):
    # OpenPose COCO order; point i has u = i so the mapping can be read off
    coco18 = ["nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder",
              "left_elbow", "left_wrist", "right_hip", "right_knee", "right_ankle", "left_hip",
              "left_knee", "left_ankle", "right_eye", "left_eye", "right_ear", "left_ear"]
    p = np.array([[i, 100.0 + i, 1.0] for i in range(18)])
    _write(tmp_path, "c_0.json", [p])
    track = read_openpose(tmp_path)
    assert track.layout == "coco17"
    for k, name in enumerate(COCO17.names):
        assert track.uv_px[0, k, 0] == coco18.index(name)
    assert coco18.index("neck") not in track.uv_px[0, :, 0]


def test_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    for layout, names in (("body25b", BODY25B.names), ("coco17", COCO17.names)):
        F, K = 4, len(names)
        conf = rng.uniform(0.1, 1.0, (F, K))
        conf[1, 2] = 0.0
        conf[2] = 0.0  # nobody
        uv = np.where((conf > 0)[..., None], rng.uniform(0, 1000, (F, K, 2)), np.nan)
        track = KeypointTrack(layout=layout, names=names, t_s=np.arange(F) / 60.0,
                              uv_px=uv, conf=conf)
        paths = write_openpose_json(track, tmp_path / layout, "cam01")
        assert paths[3].name == "cam01.00003.json"
        if layout == "coco17":
            assert len(json.loads(paths[0].read_text())["people"][0]["pose_keypoints_2d"]) == 54
        back = read_openpose(tmp_path / layout, layout="coco18" if layout == "coco17" else layout)
        assert back.layout == layout
        np.testing.assert_allclose(back.t_s, track.t_s)
        np.testing.assert_allclose(back.conf, track.conf)
        np.testing.assert_allclose(back.uv_px, track.uv_px)  # NaN where missing


def test_errors_name_the_file(tmp_path):
    (tmp_path / "x_0.json").write_text("{not json")
    with pytest.raises(OpenPoseError, match=r"x_0\.json: cannot read as JSON"):
        read_openpose(tmp_path)
    _write(tmp_path, "x_0.json", [np.ones((18, 3))])
    with pytest.raises(OpenPoseError, match=r"x_0\.json: people\[0\]: 18 keypoints; expected 25"):
        read_openpose(tmp_path, layout="body25")
    _write(tmp_path, "x_0.json", [np.ones((20, 3))])
    with pytest.raises(OpenPoseError, match="20 keypoints; expected one of"):
        read_openpose(tmp_path)
    (tmp_path / "x_0.json").write_text(json.dumps({"people": [{"pose_keypoints_2d": [1, 2]}]}))
    with pytest.raises(OpenPoseError, match="x, y, c triplets"):
        read_openpose(tmp_path)
    (tmp_path / "nodigits.json").write_text("{}")
    with pytest.raises(OpenPoseError, match=r"nodigits\.json: expected a frame number"):
        read_openpose(tmp_path)


# --------------------------------------------------------------------------- real data


def _trial(name: str) -> Path:
    path = POSE2SIM / "S00_P00_SingleParticipant" / name
    if not path.is_dir():
        pytest.skip(f"Pose2Sim demo data not found at {path} (../shared/data beside the "
                    f"repository); this test needs it")
    return path


def _median_reprojection_px(trial: Path, trc_suffix: str) -> list[float]:
    """Median |projected TRC - subject's JSON keypoint| (px) per camera, over the TRC's 21
    BODY_25B keypoints seen (c > 0) in all frames."""
    cams = read_calibration_toml(POSE2SIM / "S00_Calibration/Calib_qualisys.toml")
    (trc_path,) = (trial / "pose-3d").glob(f"*{trc_suffix}")
    trc = read_trc(trc_path)
    assert len(trc.marker_names) == 21
    columns = [BODY25B.index(n) for n in trc.marker_names]
    p_world = trc.p_world_m
    out = []
    for c, cam in enumerate(cams.values(), start=1):
        track = read_openpose(trial / f"pose/cam0{c}_json", layout="body25b")
        # TRC Frame# 1 is the first JSON frame
        assert len(track.t_s) == len(trc.t_s) and trc.frame_numbers[0] == 1
        uv, depth = cam.project(p_world.reshape(-1, 3))
        assert (depth > 0).all()
        err = np.linalg.norm(uv.reshape(p_world.shape[:2] + (2,)) - track.uv_px[:, columns],
                             axis=-1)
        out.append(float(np.median(err[track.conf[:, columns] > 0])))
    return out


def test_trc_is_z_up_on_the_floor():
    """README: the floor is at z = 0, the lowest big toe at 0.027 m (balancing trial)."""
    trc = read_trc(next((_trial("S00_P00_T01_BalancingTrial") / "pose-3d").glob("*0-100.trc")))
    toes = [trc.marker_names.index(n) for n in ("RBigToe", "LBigToe")]
    assert trc.p_world_m[:, toes, 2].min() == pytest.approx(0.027, abs=0.001)
    head = trc.marker_names.index("Head")
    assert 1.4 < np.median(trc.p_world_m[:, head, 2]) < 2.0


def test_reprojection_balancing_trial_matches_readme():
    """README figures (11.3, 8.2, 16.8, 9.4 px); cams 1-2 also hold a bystander."""
    errors = _median_reprojection_px(_trial("S00_P00_T01_BalancingTrial"), "0-100.trc")
    # measured 11.49, 7.97, 17.96, 9.35 px with the raw TRC; cam 3 is 1.2 px above the README
    np.testing.assert_allclose(errors, [11.3, 8.2, 16.8, 9.4], atol=1.3)
    np.testing.assert_allclose(errors, [11.49, 7.97, 17.96, 9.35], atol=0.05)


def test_reprojection_static_trial():
    """The static trial (one person per view) gives other figures than the README's."""
    errors = _median_reprojection_px(_trial("S00_P00_T00_StaticTrial"), "0-12.trc")
    np.testing.assert_allclose(errors, [14.57, 7.26, 12.48, 7.17], atol=0.05)
