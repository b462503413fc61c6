"""OpenPose JSON reader/writer (hand-written files, round trip), the video beside a JSON folder
and the Pose2Sim demo data."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA

from fgposer.body.keypoints import BODY25B, COCO17, COCO23, HALPE26
from fgposer.io.calibration_toml import read_calibration_toml
from fgposer.io.openpose import (
    OpenPoseError,
    follow_subject,
    read_openpose,
    video_beside,
    video_fps,
    write_openpose_json,
)
from fgposer.io.trc import read_trc
from fgposer.recording import KeypointTrack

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


def _track(rng, layout, names, F=5, centre=(500.0, 500.0)):
    """A subject's track: points around centre (2,) px moving 4 px a frame, some missing."""
    K = len(names)
    conf = rng.uniform(0.1, 1.0, (F, K))
    conf[1, 2] = conf[3, K - 1] = 0.0
    uv = np.asarray(centre) + rng.uniform(-200.0, 200.0, (K, 2)) + 4.0 * np.arange(F)[:, None,
                                                                                      None]
    uv = np.where((conf > 0)[..., None], uv, np.nan)
    return KeypointTrack(layout=layout, names=names, t_s=np.arange(F) / 30.0, uv_px=uv,
                         conf=conf)


def _add_bystander(rng, paths, n_points, first=True):
    """Put a smaller person 600 px to the right in every file (first in the list if
    ``first``), with the extra keys Pose2Sim writes; returns the bystander (n_points, 3)."""
    bystander = np.empty((n_points, 3))
    bystander[:, :2] = (1100.0, 450.0) + rng.uniform(-60.0, 60.0, (n_points, 2))
    bystander[:, 2] = rng.uniform(0.3, 1.0, n_points)
    for path in paths:
        doc = json.loads(path.read_text())
        person = {"person_id": [-1], "pose_keypoints_2d": bystander.ravel().tolist(),
                  "face_keypoints_2d": [], "hand_left_keypoints_2d": [],
                  "hand_right_keypoints_2d": [], "pose_keypoints_3d": []}
        doc["people"].insert(0 if first else len(doc["people"]), person)
        path.write_text(json.dumps(doc))
    return bystander


def test_halpe26_round_trip_with_a_bystander(tmp_path):
    rng = np.random.default_rng(10)
    track = _track(rng, "halpe26", HALPE26.names)
    paths = write_openpose_json(track, tmp_path, "cam01", fps=30.0)
    assert len(json.loads(paths[0].read_text())["people"][0]["pose_keypoints_2d"]) == 26 * 3
    _add_bystander(rng, paths, 26)
    back = read_openpose(tmp_path, fps=30.0)  # 26 points: halpe26
    assert back.layout == "halpe26" and back.names == HALPE26.names
    np.testing.assert_allclose(back.t_s, track.t_s)
    np.testing.assert_allclose(back.conf, track.conf)
    np.testing.assert_allclose(back.uv_px, track.uv_px)


def test_coco133_round_trip_with_a_bystander(tmp_path):
    """coco23 is written as 133 points (face, hands 0) and read back from the count."""
    rng = np.random.default_rng(11)
    track = _track(rng, "coco23", COCO23.names)
    paths = write_openpose_json(track, tmp_path, "clip", fps=30.0)
    points = np.array(json.loads(paths[0].read_text())["people"][0]["pose_keypoints_2d"])
    assert points.size == 133 * 3 and not points.reshape(133, 3)[23:].any()
    _add_bystander(rng, paths, 133)
    back = read_openpose(tmp_path, fps=30.0)
    assert back.layout == "coco23" and back.names == COCO23.names
    np.testing.assert_allclose(back.conf, track.conf)
    np.testing.assert_allclose(back.uv_px, track.uv_px)
    assert read_openpose(tmp_path, layout="coco133", fps=30.0).layout == "coco23"
    with pytest.raises(OpenPoseError, match="133 keypoints; expected 26"):
        read_openpose(tmp_path, layout="halpe26")


def test_coco133_drops_face_and_hands(tmp_path):
    """A whole-body detection: points 23-132 (face, hands) are not read, nor followed on."""
    rng = np.random.default_rng(12)
    subject = _person(rng, (500, 500), n=133, scale=150.0)
    bystander = _person(rng, (1200, 500), n=133, scale=50.0)
    # the bystander's face and hands sit on the subject's: following on them would swap
    bystander[23:] = subject[23:] + 1.0
    step = np.array([3.0, 1.0, 0.0])
    _write(tmp_path, "w_0.json", [bystander, subject])
    _write(tmp_path, "w_1.json", [subject + step, bystander])
    track = read_openpose(tmp_path)
    assert track.layout == "coco23" and track.uv_px.shape == (2, 23, 2)
    np.testing.assert_allclose(track.uv_px[0], subject[:23, :2])
    np.testing.assert_allclose(track.uv_px[1], (subject + step)[:23, :2])


@pytest.mark.parametrize(
    ("layout", "names"),
    [("halpe26", HALPE26.names), ("coco23", COCO23.names), ("body25b", BODY25B.names)],
)
def test_subject_followed_when_the_bystander_is_bigger_later(tmp_path, layout, names):
    """Every layout: the subject (largest at first) keeps being followed by proximity."""
    rng = np.random.default_rng(13)
    track = _track(rng, layout, names, F=4)
    paths = write_openpose_json(track, tmp_path, "v", fps=30.0)
    n_file = {"coco23": 133}.get(layout, len(names))
    for path in paths[1:]:  # from frame 1, a bystander bigger than the subject, listed first
        doc = json.loads(path.read_text())
        big = np.zeros((n_file, 3))
        big[: len(names), :2] = (1600.0, 900.0) + rng.uniform(-400.0, 400.0, (len(names), 2))
        big[: len(names), 2] = 0.9
        doc["people"].insert(0, {"pose_keypoints_2d": big.ravel().tolist()})
        path.write_text(json.dumps(doc))
    back = read_openpose(tmp_path, layout="body25b" if layout == "body25b" else None,
                         fps=30.0)
    np.testing.assert_allclose(back.uv_px, track.uv_px)


def test_confidence_above_one_is_clipped_nan_is_undetected(tmp_path):
    """RTMPose scores reach ~1.1 (clipped); Pose2Sim writes NaN for unseen points and for
    tracker slots with nobody (dropped, never the subject even when listed first)."""
    rng = np.random.default_rng(14)
    subject = _person(rng, (500, 500), n=26)
    subject[4, 2] = 1.08
    subject[5, 2] = 2.0
    subject[6, :] = np.nan
    subject[7, 2] = np.nan
    empty_slot = {"pose_keypoints_2d": np.full(26 * 3, np.nan).tolist()}
    (tmp_path / "p_000000.json").write_text(json.dumps({"people": [empty_slot]}))
    (tmp_path / "p_000001.json").write_text(
        json.dumps({"people": [empty_slot, {"pose_keypoints_2d": subject.ravel().tolist()}]}))
    assert "NaN" in (tmp_path / "p_000001.json").read_text()
    track = read_openpose(tmp_path)
    assert track.layout == "halpe26"
    assert (track.conf[0] == 0).all()  # nobody seen in frame 0
    assert track.conf[1, 4] == 1.0 and track.conf[1, 5] == 1.0
    np.testing.assert_allclose(track.uv_px[1, 4], subject[4, :2])
    assert (track.conf[1, [6, 7]] == 0).all() and np.isnan(track.uv_px[1, [6, 7]]).all()
    others = np.delete(np.arange(26), [4, 5, 6, 7])
    np.testing.assert_allclose(track.conf[1, others], subject[others, 2])
    # follow_subject itself never starts on a person with nothing seen
    assert follow_subject([[np.zeros((26, 3))], [np.zeros((26, 3)), subject]]) == [None, 1]
    (tmp_path / "p_000001.json").unlink()
    for bad in (2.5, -0.1, np.inf):
        subject[4, 2] = bad
        _write(tmp_path, "p_000000.json", [subject])
        with pytest.raises(OpenPoseError, match=r"p_000000\.json: people\[0\]: expected finite"):
            read_openpose(tmp_path)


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


# --------------------------------------------------------------------------- video


def _touch(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"")
    return path


def test_video_beside_pose2sim_and_sports2d_layouts(tmp_path):
    pose2sim_json = tmp_path / "trial" / "pose" / "cam02_json"
    pose2sim_json.mkdir(parents=True)
    assert video_beside(pose2sim_json) is None  # no videos folder
    _touch(tmp_path / "trial" / "videos" / "cam01.mp4")
    assert video_beside(pose2sim_json) is None  # another camera's video only
    avi = _touch(tmp_path / "trial" / "videos" / "cam02.AVI")
    assert video_beside(pose2sim_json) == avi
    mp4 = _touch(tmp_path / "trial" / "videos" / "cam02.mp4")
    assert video_beside(pose2sim_json) == mp4  # .mp4 preferred
    sports2d_json = tmp_path / "demo_Sports2D" / "demo_Sports2D_json"
    sports2d_json.mkdir(parents=True)
    assert video_beside(sports2d_json) is None
    _touch(tmp_path / "demo_Sports2D" / "demo_Sports2D_pose.mp4")  # the annotated output
    assert video_beside(sports2d_json) is None
    demo = _touch(tmp_path / "demo.mov")
    assert video_beside(sports2d_json) == demo
    old_sports2d_json = tmp_path / "jump_BODY_25B_json"  # Sports2D 0.3
    old_sports2d_json.mkdir()
    assert video_beside(old_sports2d_json) is None
    jump = _touch(tmp_path / "jump.mp4")
    assert video_beside(old_sports2d_json) == jump
    other = tmp_path / "elsewhere_json"
    other.mkdir()
    _touch(tmp_path / "elsewhere.mp4")
    assert video_beside(other) is None  # not a known layout
    with pytest.raises(OpenPoseError, match="missing_json: expected a folder"):
        video_beside(tmp_path / "missing_json")


def test_video_beside_fgposer_detect(tmp_path, monkeypatch):
    out = tmp_path / "runs" / "walk"
    json_dir = out / "openpose_json"
    json_dir.mkdir(parents=True)
    manifest = out / "recording" / "recording.toml"
    manifest.parent.mkdir()
    video = _touch(tmp_path / "clips" / "walk.mp4")
    manifest.write_text(f'[meta]\nsource = "fgposer detect movenet"\nvideo = "{video}"\n')
    assert video_beside(json_dir) == video
    monkeypatch.chdir(tmp_path)  # a relative path, as typed where detect ran
    manifest.write_text('[meta]\nvideo = "clips/walk.mp4"\n')
    assert video_beside(json_dir).resolve() == video.resolve()
    monkeypatch.chdir(out)
    assert video_beside(json_dir) is None
    manifest.write_text('[meta]\nsource = "sim"\n')
    assert video_beside(json_dir) is None
    manifest.write_text("[meta\n")
    with pytest.raises(OpenPoseError, match=r"recording\.toml: cannot read as TOML"):
        video_beside(json_dir)


def test_video_fps_errors(tmp_path):
    with pytest.raises(OpenPoseError, match=r"none\.mp4: expected a video file"):
        video_fps(tmp_path / "none.mp4")
    (tmp_path / "text.mp4").write_text("not a video")
    with pytest.raises(OpenPoseError, match=r"text\.mp4: (cannot open|no frame rate)"):
        video_fps(tmp_path / "text.mp4")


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


@pytest.mark.parametrize("trial", ["S00_P00_T00_StaticTrial", "S00_P00_T01_BalancingTrial"])
def test_pose2sim_video_beside_and_fps(trial):
    """README: the demo's four cameras film at 60 fps."""
    folder = _trial(trial)
    for c in range(1, 5):
        video = video_beside(folder / f"pose/cam0{c}_json")
        assert video == folder / f"videos/cam0{c}.mp4"
        assert video_fps(video) == pytest.approx(60.0, abs=1e-6)


@pytest.mark.parametrize("layout", ["body25", "body25b"])
def test_25_points_are_told_apart_without_a_layout(tmp_path, layout):
    """BODY_25 and BODY_25B both have 25 points; a walk's JSON is read as the right one."""
    from fgposer.imu import load_sensor_layout
    from fgposer.sim.cameras import cameras_for_motion
    from fgposer.sim.noise import load_noise_profile
    from fgposer.sim.simulate import simulate
    from fgposer.sim.walk import WalkParams, make_walk

    motion = make_walk(WalkParams(duration_s=6.0))
    sim = simulate(motion, load_sensor_layout("sparse6"), cameras_for_motion(motion, 1),
                   load_noise_profile("harsh"), 4, keypoint_layout=layout)
    track = next(iter(sim.recording.keypoints.values()))
    write_openpose_json(track, tmp_path, "cam01", fps=60.0)
    assert read_openpose(tmp_path, fps=60.0).layout == layout


def test_pose2sim_demo_json_is_told_to_be_body25b():
    """The demo's Config.toml says pose_model = 'BODY_25B'; its JSON has no layout in it."""
    folder = _trial("S00_P00_T01_BalancingTrial")
    for c in (2, 4):  # cam04 sees the subject from behind: no face
        assert read_openpose(folder / f"pose/cam0{c}_json").layout == "body25b"
