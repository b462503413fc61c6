"""Tests for fgposer.recording: the data model's validation and the on-disk round trip."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from fgposer.body.segments import JOINT_NAMES
from fgposer.camera import Camera
from fgposer.errors import FgposerError
from fgposer.geometry import exp_so3
from fgposer.recording import (
    GroundTruth,
    ImuStream,
    KeypointTrack,
    Recording,
    RecordingError,
    Subject,
    load_recording,
    save_recording,
)

COCO17_NAMES = (
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
)
N_IMU, N_FRAMES, N_DOF = 50, 20, 47


def _random_quat_wxyz(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _imu(rng: np.random.Generator, segment: str, t0_s: float) -> ImuStream:
    return ImuStream(
        segment=segment,
        t_s=t0_s + np.arange(N_IMU) / 60.0,
        quat_wxyz=_random_quat_wxyz(rng, N_IMU),
        acc_m_s2=rng.normal(scale=2.0, size=(N_IMU, 3)) + [0.0, 0.0, 9.81],
    )


def _camera() -> Camera:
    # Camera 4 m behind the origin (world -y) at 1.2 m, looking along world +y.
    R_cam_world = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    p_world_cam = np.array([0.0, -4.0, 1.2])
    return Camera(
        name="cam0",
        width_px=640,
        height_px=480,
        K=np.array([[500.0, 0.0, 320.0], [0.0, 505.0, 240.0], [0.0, 0.0, 1.0]]),
        dist=np.array([0.01, -0.002, 0.0, 0.0, 0.0]),
        R_cam_world=R_cam_world,
        t_cam_world=-R_cam_world @ p_world_cam,
    )


def _keypoints(rng: np.random.Generator) -> KeypointTrack:
    k = len(COCO17_NAMES)
    uv_px = rng.uniform([0.0, 0.0], [640.0, 480.0], size=(N_FRAMES, k, 2))
    conf = rng.uniform(0.2, 1.0, size=(N_FRAMES, k))
    missing = rng.random((N_FRAMES, k)) < 0.1
    conf[missing] = 0.0
    uv_px[missing] = np.nan
    conf[7] = 0.0  # a frame with no person
    uv_px[7] = np.nan
    conf[3, 2] = 0.0  # missing but with a (stale) position kept
    conf[5, 3] = 0.8
    uv_px[5, 3] = [100.0, 200.0]
    return KeypointTrack(
        layout="coco17", names=COCO17_NAMES, t_s=np.arange(N_FRAMES) / 30.0, uv_px=uv_px, conf=conf
    )


def _truth(rng: np.random.Generator) -> GroundTruth:
    T_world_pelvis = np.tile(np.eye(4), (N_FRAMES, 1, 1))
    T_world_pelvis[:, :3, :3] = exp_so3(rng.normal(scale=0.5, size=(N_FRAMES, 3)))
    T_world_pelvis[:, :3, 3] = rng.normal(size=(N_FRAMES, 3)) + [0.0, 0.0, 1.0]
    return GroundTruth(
        t_s=np.arange(N_FRAMES) / 30.0,
        T_world_pelvis=T_world_pelvis,
        joint_angles=rng.normal(scale=0.3, size=(N_FRAMES, N_DOF)),
        joint_positions_world=rng.normal(size=(N_FRAMES, len(JOINT_NAMES), 3)),
        joint_names=JOINT_NAMES,
    )


@pytest.fixture
def recording() -> Recording:
    rng = np.random.default_rng(20240611)
    camera = _camera()
    return Recording(
        name="synthetic walk",
        subject=Subject(height_m=1.78, weight_kg=72.5),
        imus={
            "pelvis": _imu(rng, "pelvis", 0.0),
            "l_foot": _imu(rng, "l_foot", 0.01),
            "r_thigh": _imu(rng, "r_thigh", 0.02),
        },
        cameras={camera.name: camera},
        keypoints={camera.name: _keypoints(rng)},
        truth=_truth(rng),
        meta={"source": "test", "seed": 20240611, "noise_sigma_px": 1.5, "notes": 'a "quoted"\n'},
    )


@pytest.fixture
def saved(recording: Recording, tmp_path: Path) -> Path:
    return save_recording(recording, tmp_path / "rec")


def _assert_same(a: object, b: object, where: str) -> None:
    """Equal to the bit, recursing through dataclasses, dicts and tuples."""
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), where
        assert (a.dtype, a.shape) == (b.dtype, b.shape), where
        assert a.tobytes() == b.tobytes(), where
    elif dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            _assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}[{key!r}]")
    else:
        assert type(a) is type(b) and a == b, where


def _rewrite_npz(path: Path, drop: str | None = None, **changes: np.ndarray) -> None:
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files if k != drop}
    arrays.update(changes)
    np.savez(path, **arrays)


def _edit_manifest(directory: Path, old: str, new: str) -> None:
    path = directory / "recording.toml"
    text = path.read_text()
    assert text.count(old) == 1, f"{old!r} not found once in the manifest"
    path.write_text(text.replace(old, new))


def _npz_array(path: Path, name: str) -> np.ndarray:
    with np.load(path) as npz:
        return npz[name].copy()


# --------------------------------------------------------------------------- data model


def test_segments_are_canonical(recording: Recording) -> None:
    assert recording.sensor_segments() == {
        "pelvis": "pelvis",
        "l_foot": "l_ankle",
        "r_thigh": "r_hip",
    }


def test_duration_spans_all_streams(recording: Recording) -> None:
    assert recording.duration_s == pytest.approx(0.02 + (N_IMU - 1) / 60.0)


def test_arrays_are_read_only_copies(recording: Recording) -> None:
    with pytest.raises(ValueError, match="read-only"):
        recording.imus["pelvis"].t_s[0] = 5.0


def test_constructor_rejects_keypoints_for_unknown_camera(recording: Recording) -> None:
    with pytest.raises(ValueError, match=r"keypoints\['cam1'\]: no camera 'cam1'"):
        dataclasses.replace(recording, keypoints={"cam1": recording.keypoints["cam0"]})


@pytest.mark.parametrize("height_m", [0.3, 2.6, float("nan")])
def test_subject_height_range(height_m: float) -> None:
    with pytest.raises(ValueError, match="field 'height_m'"):
        Subject(height_m=height_m)


def test_constructor_rejects_names_other_than_the_layout(recording: Recording) -> None:
    track = recording.keypoints["cam0"]
    with pytest.raises(ValueError, match="field 'names': expected the coco17 keypoint names"):
        dataclasses.replace(track, names=track.names[:-1])


def test_constructor_rejects_unknown_layout(recording: Recording) -> None:
    track = recording.keypoints["cam0"]
    with pytest.raises(ValueError, match="field 'layout': unknown keypoint layout 'coco18'"):
        dataclasses.replace(track, layout="coco18")


def test_constructor_rejects_truth_frame_count_mismatch(recording: Recording) -> None:
    truth = recording.truth
    with pytest.raises(ValueError, match=r"field 'joint_angles': expected shape \(20, N\)"):
        dataclasses.replace(truth, joint_angles=truth.joint_angles[:-1])


# --------------------------------------------------------------------------- round trip


def test_round_trip_is_bit_exact(recording: Recording, saved: Path) -> None:
    loaded = load_recording(saved)
    _assert_same(recording, loaded, "rec")
    assert sorted(p.relative_to(saved).as_posix() for p in saved.rglob("*.npz")) == [
        "imu/l_foot.npz",
        "imu/pelvis.npz",
        "imu/r_thigh.npz",
        "keypoints/cam0.npz",
        "truth.npz",
    ]


def test_round_trip_without_truth_or_weight(recording: Recording, tmp_path: Path) -> None:
    bare = dataclasses.replace(recording, truth=None, subject=Subject(height_m=1.6), meta={})
    loaded = load_recording(save_recording(bare, tmp_path / "bare") / "recording.toml")
    assert loaded.truth is None and loaded.subject == Subject(1.6) and loaded.meta == {}


def test_save_refuses_to_overwrite(recording: Recording, saved: Path) -> None:
    with pytest.raises(FileExistsError):
        save_recording(recording, saved)
    save_recording(recording, saved, overwrite=True)


def test_overwrite_leaves_no_file_of_the_earlier_recording(recording: Recording,
                                                           saved: Path) -> None:
    fewer = dataclasses.replace(recording, imus={"pelvis": recording.imus["pelvis"]})
    save_recording(fewer, saved, overwrite=True)
    assert sorted(p.name for p in (saved / "imu").iterdir()) == ["pelvis.npz"]
    assert list(load_recording(saved).imus) == ["pelvis"]
    assert [p.name for p in saved.parent.iterdir()] == [saved.name]  # no staging left


def test_a_failed_save_keeps_the_earlier_recording(recording: Recording, saved: Path) -> None:
    def fail(root: Path) -> None:
        raise OSError("disk full")

    fewer = dataclasses.replace(recording, imus={"pelvis": recording.imus["pelvis"]})
    with pytest.raises(FgposerError, match=r"cannot write the output \(disk full\); nothing "
                                           r"was written \(the earlier output there is as it "
                                           r"was\)"):
        save_recording(fewer, saved, overwrite=True, extras=fail)
    assert sorted(load_recording(saved).imus) == sorted(recording.imus)
    assert [p.name for p in saved.parent.iterdir()] == [saved.name]


def test_save_never_writes_over_a_folder_that_is_not_a_recording(recording: Recording,
                                                                 tmp_path: Path) -> None:
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="is not a recording"):
        save_recording(recording, tmp_path / "mine", overwrite=True)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"


# --------------------------------------------------------------------------- load failures


def test_missing_manifest(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="recording.toml: not found"):
        load_recording(tmp_path)


def test_missing_npz(saved: Path) -> None:
    (saved / "imu" / "l_foot.npz").unlink()
    with pytest.raises(
        RecordingError, match=r"imu/l_foot.npz: file not found .*\[imu.l_foot\] field 'file'"
    ):
        load_recording(saved)


def test_missing_field_in_npz(saved: Path) -> None:
    _rewrite_npz(saved / "imu" / "l_foot.npz", drop="acc_m_s2")
    with pytest.raises(RecordingError, match="imu/l_foot.npz: field 'acc_m_s2': missing"):
        load_recording(saved)


def test_wrong_shape(saved: Path) -> None:
    path = saved / "imu" / "pelvis.npz"
    _rewrite_npz(path, quat_wxyz=_npz_array(path, "quat_wxyz")[:, :3])
    with pytest.raises(
        RecordingError,
        match=r"imu/pelvis.npz: field 'quat_wxyz': expected shape "
        r"\(50, 4\), got \(50, 3\)",
    ):
        load_recording(saved)


def test_nan_in_acc(saved: Path) -> None:
    path = saved / "imu" / "l_foot.npz"
    acc = _npz_array(path, "acc_m_s2")
    acc[12, 1] = np.nan
    _rewrite_npz(path, acc_m_s2=acc)
    with pytest.raises(
        RecordingError,
        match=r"imu/l_foot.npz: field 'acc_m_s2': expected finite "
        r"numbers, found nan at index \(12, 1\)",
    ):
        load_recording(saved)


def test_non_unit_quaternion(saved: Path) -> None:
    path = saved / "imu" / "r_thigh.npz"
    quat = _npz_array(path, "quat_wxyz")
    quat[7] *= 1.1
    _rewrite_npz(path, quat_wxyz=quat)
    with pytest.raises(
        RecordingError,
        match=r"imu/r_thigh.npz: field 'quat_wxyz': expected unit "
        r"quaternions, norm is 1.100000 at index \(7,\)",
    ):
        load_recording(saved)


def test_timestamps_not_increasing(saved: Path) -> None:
    path = saved / "imu" / "l_foot.npz"
    t_s = _npz_array(path, "t_s")
    t_s[41] = t_s[40]
    _rewrite_npz(path, t_s=t_s)
    with pytest.raises(
        RecordingError,
        match=r"imu/l_foot.npz: field 't_s': timestamps must be "
        r"strictly increasing, t_s\[41\] = .* <= t_s\[40\]",
    ):
        load_recording(saved)


def test_unknown_segment(saved: Path) -> None:
    _edit_manifest(saved, 'segment = "l_ankle"', 'segment = "l_fot"')
    with pytest.raises(
        RecordingError,
        match=r"recording.toml: \[imu.l_foot\] field 'segment': "
        r"unknown body segment 'l_fot'",
    ):
        load_recording(saved)


def test_keypoints_for_unknown_camera(saved: Path) -> None:
    _edit_manifest(saved, "[keypoints.cam0]", "[keypoints.cam1]")
    with pytest.raises(
        RecordingError,
        match=r"recording.toml: \[keypoints.cam1\] no camera "
        r"'cam1'; expected a \[camera.cam1\] table",
    ):
        load_recording(saved)


def test_nan_uv_with_positive_conf(saved: Path) -> None:
    path = saved / "keypoints" / "cam0.npz"
    uv_px = _npz_array(path, "uv_px")
    uv_px[5, 3, 0] = np.nan
    _rewrite_npz(path, uv_px=uv_px)
    with pytest.raises(
        RecordingError,
        match=r"keypoints/cam0.npz: field 'uv_px': NaN at frame 5, "
        r"keypoint 3 \('left_ear'\) where conf = 0.8 > 0",
    ):
        load_recording(saved)


def test_names_count_disagrees_with_npz(saved: Path) -> None:
    _edit_manifest(saved, '    "left_ear",\n', "")
    with pytest.raises(
        RecordingError,
        match=r"recording.toml: \[keypoints.cam0\] field 'names': "
        r"16 names, but keypoints/cam0.npz has 17",
    ):
        load_recording(saved)


def test_bad_toml(saved: Path) -> None:
    _edit_manifest(saved, "[subject]", "[subject")
    with pytest.raises(RecordingError, match=r"recording.toml: invalid TOML: .*line"):
        load_recording(saved)


def test_unknown_format_version(saved: Path) -> None:
    _edit_manifest(saved, "format_version = 1", "format_version = 2")
    with pytest.raises(
        RecordingError,
        match=r"recording.toml: field 'format_version': "
        r"unsupported format version 2",
    ):
        load_recording(saved)


def test_unknown_manifest_key(saved: Path) -> None:
    _edit_manifest(saved, 'segment = "l_ankle"', 'segment = "l_ankle"\nsegmnet = "x"')
    with pytest.raises(
        RecordingError,
        match=r"recording.toml: \[imu.l_foot\] field 'segmnet': "
        r"unknown key",
    ):
        load_recording(saved)


def test_bad_subject_height(saved: Path) -> None:
    _edit_manifest(saved, "height_m = 1.78", "height_m = 178")
    with pytest.raises(
        RecordingError,
        match=r"recording.toml: \[subject\] field 'height_m': "
        r"expected a height in metres",
    ):
        load_recording(saved)


def test_npz_that_is_not_an_archive(saved: Path) -> None:
    (saved / "truth.npz").write_bytes(b"not a zip file")
    with pytest.raises(RecordingError, match=r"truth.npz: cannot read as a .npz archive"):
        load_recording(saved)
