"""The Recording: everything the estimator consumes, and its on-disk form.

A :class:`Recording` holds the subject, the IMU streams (sensor name -> :class:`ImuStream`), the
cameras, one 2D keypoint track per camera (:class:`KeypointTrack`), optional ground truth and
free-form metadata. All times are seconds on one recording clock shared by every stream.

On disk a recording is a directory with a ``recording.toml`` manifest and ``.npz`` arrays
(``docs/recording-format.md``). :func:`load_recording` validates everything and raises
:class:`RecordingError` naming the file, the field and what was expected.

The dataclasses are frozen and validate on construction (raising ValueError); their arrays are
float64 copies marked read-only. They compare by identity (``eq=False``): numpy arrays have no
single truth value.
"""

from __future__ import annotations

import math
import numbers
import os
import re
import tomllib
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, NoReturn

import numpy as np
import tomli_w

from fgposer.body.keypoints import LAYOUTS
from fgposer.body.segments import canonical_segment
from fgposer.camera import Camera
from fgposer.config import printable
from fgposer.errors import FgposerError
from fgposer.geometry import check_finite, check_quat_wxyz, check_rotation_matrix, check_shape
from fgposer.io.atomic import staged_directory
from fgposer.io.npz import save_npz

FORMAT_VERSION = 1
MANIFEST_NAME = "recording.toml"
HEIGHT_RANGE_M = (0.5, 2.5)
ACC_FRAMES = ("sensor", "none")  # the frame of acc_m_s2; "none": the IMU has no accelerometer
# Sensor and camera names become TOML keys and file names: keep them to bare-key characters.
_NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")

MetaValue = str | int | float | bool


class RecordingError(FgposerError):
    """A recording on disk is missing, malformed or inconsistent.

    The message starts with the file (relative to the recording directory), then names the
    field and what was expected.
    """


# --------------------------------------------------------------------------- validators
# They raise FgposerError("field 'x': ..."); the loader prefixes the file name.


def _float_array(value: Any, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """A float64 copy of ``value`` with the given shape (None = any length)."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FgposerError(f"field {name!r}: expected an array of numbers ({exc})") from None
    return check_shape(array, shape, f"field {name!r}")


def _finite_array(value: Any, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    return check_finite(_float_array(value, name, shape), f"field {name!r}")


def _timestamps(value: Any, name: str = "t_s") -> np.ndarray:
    """Times (N,) in s: at least one, finite, strictly increasing."""
    t_s = _finite_array(value, name, (None,))
    if t_s.size == 0:
        raise FgposerError(f"field {name!r}: expected at least one sample, got none")
    bad = np.flatnonzero(np.diff(t_s) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise FgposerError(
            f"field {name!r}: timestamps must be strictly increasing, "
            f"{name}[{i}] = {float(t_s[i])!r} <= {name}[{i - 1}] = {float(t_s[i - 1])!r}"
        )
    return t_s


def _names(value: Any, name: str) -> tuple[str, ...]:
    """A tuple of unique, non-empty strings."""
    if isinstance(value, str) or not isinstance(value, (list, tuple)):
        raise FgposerError(f"field {name!r}: expected a list of strings, got {value!r}")
    names = tuple(value)
    for i, item in enumerate(names):
        if not isinstance(item, str) or not item:
            raise FgposerError(
                f"field {name!r}: entry {i} must be a non-empty string, got {item!r}")
    seen: set[str] = set()
    for item in names:
        if item in seen:
            raise FgposerError(f"field {name!r}: name {item!r} appears more than once")
        seen.add(item)
    return names


def _text(value: Any, name: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise FgposerError(f"field {name!r}: expected a non-empty string, got {value!r}")
    return value


def _real(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise FgposerError(f"field {name!r}: expected a number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:  # a TOML integer beyond floats
        number = math.inf
    if not math.isfinite(number):
        raise FgposerError(f"field {name!r}: expected a finite number, got {value!r}")
    return number


def _check_meta(meta: Any) -> dict[str, MetaValue]:
    """Flat metadata: non-empty str keys, str / int (64-bit) / finite float / bool values."""
    if not isinstance(meta, dict):
        raise FgposerError(f"expected a dict of str -> str/number, got {type(meta).__name__}")
    out: dict[str, MetaValue] = {}
    for key, value in meta.items():
        if not isinstance(key, str) or not key:
            raise FgposerError(f"keys must be non-empty strings, got {key!r}")
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            raise FgposerError(f"field {key!r}: expected a finite number, got {value!r}")
        if (
            isinstance(value, int)
            and not isinstance(value, bool)
            and not (-(2**63) <= value < 2**63)
        ):
            raise FgposerError(f"field {key!r}: integer {value} does not fit in 64 bits")
        if not isinstance(value, (str, int, float)):
            raise FgposerError(
                f"field {key!r}: expected a str, int, float or bool, got {type(value).__name__}"
            )
        out[key] = value
    return out


def _freeze(obj: object, **values: Any) -> None:
    """Set fields of a frozen dataclass, making arrays read-only."""
    for key, value in values.items():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
        object.__setattr__(obj, key, value)


# --------------------------------------------------------------------------- data model


@dataclass(frozen=True, eq=False)
class ImuStream:
    """One IMU's samples.

    Attributes:
        segment: the body segment the sensor sits on, as a joint name (``JOINT_NAMES``); an
            alias such as ``"l_foot"`` is accepted and replaced by its joint (``"l_ankle"``).
        t_s: (N,) sample times, s, strictly increasing.
        quat_wxyz: (N, 4) unit quaternions (w, x, y, z) of ``R_imuworld_sensor``: the sensor's
            orientation, mapping sensor-frame vectors into the IMU vendor's world frame.
        acc_m_s2: (N, 3) specific force, m/s², in the sensor frame, gravity included: a sensor
            at rest reads about +9.81 along its own up axis; None for an orientation-only
            stream (an OpenSense ``.sto`` table), whose ``acc_frame`` is then ``"none"``.
        acc_frame: the frame of ``acc_m_s2``: ``"sensor"``, or ``"none"`` without one (the
            default follows ``acc_m_s2``).
    """

    segment: str
    t_s: np.ndarray
    quat_wxyz: np.ndarray
    acc_m_s2: np.ndarray | None
    acc_frame: str | None = None

    def __post_init__(self) -> None:
        try:
            segment = canonical_segment(_text(self.segment, "segment"))
        except ValueError as exc:
            raise FgposerError(f"field 'segment': {exc}") from None
        acc_frame = self.acc_frame or ("none" if self.acc_m_s2 is None else "sensor")
        if acc_frame not in ACC_FRAMES:
            raise FgposerError(
                f"field 'acc_frame': expected one of {list(ACC_FRAMES)}, got {acc_frame!r}"
            )
        if (acc_frame == "none") != (self.acc_m_s2 is None):
            raise FgposerError(
                "field 'acc_m_s2': expected accelerations exactly when acc_frame is not "
                f"'none', got acc_frame {acc_frame!r} and "
                f"{'no' if self.acc_m_s2 is None else 'an'} acc_m_s2 array"
            )
        t_s = _timestamps(self.t_s)
        n = t_s.size
        quat_wxyz = check_quat_wxyz(
            _float_array(self.quat_wxyz, "quat_wxyz", (n, 4)), "field 'quat_wxyz'"
        )
        acc_m_s2 = (None if self.acc_m_s2 is None
                    else _finite_array(self.acc_m_s2, "acc_m_s2", (n, 3)))
        _freeze(self, segment=segment, t_s=t_s, quat_wxyz=quat_wxyz, acc_m_s2=acc_m_s2,
                acc_frame=acc_frame)


@dataclass(frozen=True, eq=False)
class KeypointTrack:
    """One camera's 2D detections of the subject.

    A missing keypoint has ``conf == 0`` (its ``uv_px`` may then be NaN); a frame with no
    person has all ``conf == 0``. A NaN ``uv_px`` with ``conf > 0`` is an error.

    Attributes:
        layout: the keypoint layout, e.g. ``"coco17"``, ``"body25"``, ``"body25b"``,
            ``"blazepose33"``.
        names: (K,) keypoint names in column order.
        t_s: (F,) frame times, s, strictly increasing.
        uv_px: (F, K, 2) pixel coordinates (u right, v down) in the camera's distorted image.
        conf: (F, K) detection confidence in [0, 1].
        video: the video the detections come from (a path), or None; the timeline shows
            its frames under the detections. Only referred to, never copied.
        video_offset_s: a video frame at presentation time p (s from the video's start)
            was taken at t_s = p + video_offset_s.
    """

    layout: str
    names: tuple[str, ...]
    t_s: np.ndarray
    uv_px: np.ndarray
    conf: np.ndarray
    video: str | None = None
    video_offset_s: float = 0.0

    def __post_init__(self) -> None:
        layout = _text(self.layout, "layout")
        if layout not in LAYOUTS:
            raise FgposerError(
                f"field 'layout': unknown keypoint layout {layout!r}; expected one of "
                f"{', '.join(sorted(LAYOUTS))}"
            )
        names = _names(self.names, "names")
        if names != LAYOUTS[layout].names:
            raise FgposerError(
                f"field 'names': expected the {layout} keypoint names in order "
                f"{list(LAYOUTS[layout].names)}, got {list(names)}"
            )
        t_s = _timestamps(self.t_s)
        uv_px = _float_array(self.uv_px, "uv_px", (t_s.size, None, 2))
        if uv_px.shape[1] != len(names):
            raise FgposerError(
                f"field 'names': expected one name per keypoint column, got {len(names)} names "
                f"for {uv_px.shape[1]} columns of uv_px"
            )
        conf = _finite_array(self.conf, "conf", uv_px.shape[:2])
        out = np.argwhere((conf < 0) | (conf > 1))
        if out.size:
            f, k = (int(i) for i in out[0])
            raise FgposerError(
                f"field 'conf': expected values in [0, 1], conf[{f}, {k}] = "
                f"{float(conf[f, k])!r} (keypoint {names[k]!r})"
            )
        inf = np.argwhere(np.isinf(uv_px).any(axis=-1))
        if inf.size:
            f, k = (int(i) for i in inf[0])
            raise FgposerError(
                f"field 'uv_px': infinite coordinate at frame {f}, keypoint {k} "
                f"({names[k]!r}); a missing detection is NaN with conf 0"
            )
        nan = np.argwhere(np.isnan(uv_px).any(axis=-1) & (conf > 0))
        if nan.size:
            f, k = (int(i) for i in nan[0])
            raise FgposerError(
                f"field 'uv_px': NaN at frame {f}, keypoint {k} ({names[k]!r}) where "
                f"conf = {float(conf[f, k])!r} > 0; a missing detection must have conf 0"
            )
        video = None if self.video is None else _text(os.fspath(self.video), "video")
        _freeze(self, layout=layout, names=names, t_s=t_s, uv_px=uv_px, conf=conf,
                video=video, video_offset_s=_real(self.video_offset_s, "video_offset_s"))


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Reference motion, for evaluation only.

    Attributes:
        t_s: (F,) frame times, s, strictly increasing.
        T_world_pelvis: (F, 4, 4) root pose, pelvis frame to world, translation in m.
        joint_angles: (F, D) rad, in the Skeleton's DoF order.
        joint_positions_world: (F, J, 3) joint positions in the world frame, m.
        joint_names: (J,) names of the columns of ``joint_positions_world``.
    """

    t_s: np.ndarray
    T_world_pelvis: np.ndarray
    joint_angles: np.ndarray
    joint_positions_world: np.ndarray
    joint_names: tuple[str, ...]

    def __post_init__(self) -> None:
        t_s = _timestamps(self.t_s)
        n = t_s.size
        T_world_pelvis = _finite_array(self.T_world_pelvis, "T_world_pelvis", (n, 4, 4))
        bottom = np.argwhere((T_world_pelvis[:, 3, :] != [0.0, 0.0, 0.0, 1.0]).any(axis=-1))
        if bottom.size:
            raise FgposerError(
                f"field 'T_world_pelvis': expected last row [0, 0, 0, 1], frame "
                f"{int(bottom[0, 0])} has {T_world_pelvis[bottom[0, 0], 3].tolist()}"
            )
        check_rotation_matrix(T_world_pelvis[:, :3, :3], "field 'T_world_pelvis' rotation")
        joint_angles = _finite_array(self.joint_angles, "joint_angles", (n, None))
        joint_names = _names(self.joint_names, "joint_names")
        positions = _finite_array(self.joint_positions_world, "joint_positions_world", (n, None, 3))
        if positions.shape[1] != len(joint_names):
            raise FgposerError(
                f"field 'joint_names': expected one name per joint, got {len(joint_names)} names "
                f"for {positions.shape[1]} joints in joint_positions_world"
            )
        _freeze(
            self,
            t_s=t_s,
            T_world_pelvis=T_world_pelvis,
            joint_angles=joint_angles,
            joint_positions_world=positions,
            joint_names=joint_names,
        )


@dataclass(frozen=True)
class Subject:
    """The person recorded: height in m (within ``HEIGHT_RANGE_M``), weight in kg if known."""

    height_m: float
    weight_kg: float | None = None

    def __post_init__(self) -> None:
        height_m = _real(self.height_m, "height_m")
        lo, hi = HEIGHT_RANGE_M
        if not lo <= height_m <= hi:
            raise FgposerError(
                f"field 'height_m': expected a height in metres within "
                f"[{lo}, {hi}], got {height_m!r}"
            )
        weight_kg = None if self.weight_kg is None else _real(self.weight_kg, "weight_kg")
        if weight_kg is not None and not 0 < weight_kg <= 500:
            raise FgposerError(
                f"field 'weight_kg': expected a weight in kg within (0, 500], got {weight_kg!r}"
            )
        _freeze(self, height_m=height_m, weight_kg=weight_kg)


def _named_dict(value: Any, kind: type, label: str) -> dict[str, Any]:
    """Copy of a dict name -> ``kind``, names usable as TOML keys and file names."""
    if not isinstance(value, dict):
        raise FgposerError(
            f"{label}: expected a dict of name -> {kind.__name__}, got {type(value).__name__}"
        )
    lowered: set[str] = set()
    for key, item in value.items():
        if not isinstance(key, str) or not _NAME_RE.match(key):
            raise FgposerError(f"{label}: name {key!r} must be letters, digits, '_' or '-'")
        if key.lower() in lowered:  # the files would collide on case-insensitive disks
            raise FgposerError(f"{label}: name {key!r} differs from another only by case")
        lowered.add(key.lower())
        if not isinstance(item, kind):
            raise FgposerError(
                f"{label}[{key!r}]: expected a {kind.__name__}, got {type(item).__name__}"
            )
    return dict(value)


@dataclass(frozen=True, eq=False)
class Recording:
    """Everything the estimator consumes for one take.

    Attributes:
        name: the recording's name.
        subject: height and weight of the person.
        imus: sensor name -> stream.
        cameras: camera name -> calibrated camera (the key is the camera's ``name``).
        keypoints: camera name -> that camera's 2D detections; the camera must be in ``cameras``.
        truth: reference motion, or None.
        meta: free-form flat metadata (source, seed, noise profile, notes): str keys,
            str / int / float / bool values.
    """

    name: str
    subject: Subject
    imus: dict[str, ImuStream] = field(default_factory=dict)
    cameras: dict[str, Camera] = field(default_factory=dict)
    keypoints: dict[str, KeypointTrack] = field(default_factory=dict)
    truth: GroundTruth | None = None
    meta: dict[str, MetaValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        name = _text(self.name, "name")
        if not isinstance(self.subject, Subject):
            raise FgposerError(f"field 'subject': expected a Subject, got {self.subject!r}")
        imus = _named_dict(self.imus, ImuStream, "imus")
        cameras = _named_dict(self.cameras, Camera, "cameras")
        for key, camera in cameras.items():
            if camera.name != key:
                raise FgposerError(
                    f"cameras[{key!r}]: the camera is named {camera.name!r}; "
                    f"the key must be the camera's name"
                )
        keypoints = _named_dict(self.keypoints, KeypointTrack, "keypoints")
        for key in keypoints:
            if key not in cameras:
                raise FgposerError(
                    f"keypoints[{key!r}]: no camera {key!r} in cameras "
                    f"(cameras: {', '.join(cameras) or 'none'})"
                )
        if self.truth is not None and not isinstance(self.truth, GroundTruth):
            raise FgposerError(
                f"field 'truth': expected a GroundTruth or None, got {type(self.truth).__name__}"
            )
        if not imus and not keypoints:
            raise FgposerError("a recording needs at least one IMU stream or keypoint track")
        try:
            meta = _check_meta(self.meta)
        except ValueError as exc:
            raise FgposerError(f"meta: {exc}") from None
        _freeze(self, name=name, imus=imus, cameras=cameras, keypoints=keypoints, meta=meta)

    @property
    def duration_s(self) -> float:
        """Seconds from the earliest to the latest IMU sample or keypoint frame."""
        streams = [*self.imus.values(), *self.keypoints.values()]
        return float(max(s.t_s[-1] for s in streams) - min(s.t_s[0] for s in streams))

    def sensor_segments(self) -> dict[str, str]:
        """Sensor name -> the joint name of the segment it sits on."""
        return {sensor: imu.segment for sensor, imu in self.imus.items()}


# --------------------------------------------------------------------------- writing


def save_recording(
    rec: Recording, directory: str | os.PathLike, *, overwrite: bool = False,
    extras: Callable[[Path], None] | None = None,
) -> Path:
    """Write ``rec`` to ``directory`` and return the directory's path.

    Written whole or not at all: everything goes to a temporary folder beside ``directory``
    (``extras``, if given, is called with it to add files of its own), which then replaces
    ``directory``, so a failure leaves the earlier contents as they were and a new recording
    never mixes with an old one's files.

    Raises FileExistsError if the directory already holds a recording, unless ``overwrite``,
    or if it holds anything other than a recording (that is never replaced).
    """
    root = Path(directory)
    with staged_directory(root, MANIFEST_NAME, "a recording", overwrite) as staging:
        _write_recording(rec, staging)
        if extras is not None:
            extras(staging)
    return root


def _write_recording(rec: Recording, root: Path) -> None:
    subject: dict[str, Any] = {"height_m": rec.subject.height_m}
    if rec.subject.weight_kg is not None:
        subject["weight_kg"] = rec.subject.weight_kg
    doc: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "name": rec.name,
        "subject": subject,
        "meta": dict(rec.meta),
    }

    def write(rel: str, **arrays: np.ndarray) -> str:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        save_npz(root / rel, arrays)
        return rel

    for sensor, imu in rec.imus.items():
        arrays = {"t_s": imu.t_s, "quat_wxyz": imu.quat_wxyz}
        if imu.acc_m_s2 is not None:
            arrays["acc_m_s2"] = imu.acc_m_s2
        rel = write(f"imu/{sensor}.npz", **arrays)
        doc.setdefault("imu", {})[sensor] = {
            "segment": imu.segment,
            "acc_frame": imu.acc_frame,
            "file": rel,
        }
    for name, camera in rec.cameras.items():
        doc.setdefault("camera", {})[name] = camera.to_dict()
    for name, track in rec.keypoints.items():
        rel = write(f"keypoints/{name}.npz", t_s=track.t_s, uv_px=track.uv_px, conf=track.conf)
        doc.setdefault("keypoints", {})[name] = {
            "layout": track.layout,
            "names": list(track.names),
            "file": rel,
        }
        if track.video is not None:  # referred to by its absolute path, never copied
            doc["keypoints"][name]["video"] = str(Path(track.video).absolute())
            doc["keypoints"][name]["video_offset_s"] = track.video_offset_s
    if rec.truth is not None:
        truth = rec.truth
        rel = write(
            "truth.npz",
            t_s=truth.t_s,
            T_world_pelvis=truth.T_world_pelvis,
            joint_angles=truth.joint_angles,
            joint_positions_world=truth.joint_positions_world,
        )
        doc["truth"] = {"file": rel, "joint_names": list(truth.joint_names)}
    header = f"# fgposer recording, format version {FORMAT_VERSION}: docs/recording-format.md\n"
    (root / MANIFEST_NAME).write_text(header + tomli_w.dumps(doc), encoding="utf-8")


# --------------------------------------------------------------------------- reading

_MISSING = object()


class _Table:
    """A manifest table being read: typed lookups, errors naming the table and key."""

    def __init__(self, data: Any, label: str) -> None:
        self.label = label  # "" for the top level, else e.g. "[imu.l_foot] "
        if not isinstance(data, dict):
            self.fail(None, f"expected a table, got {data!r}")
        self.data, self.used = data, set()

    def fail(self, key: str | None, message: str) -> NoReturn:
        where = "" if key is None else f"field {key!r}: "
        raise RecordingError(f"{MANIFEST_NAME}: {printable(self.label)}{where}{message}")

    def get(
        self, key: str, kinds: type | tuple[type, ...], expected: str, default: Any = _MISSING
    ) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is _MISSING:
                self.fail(key, f"missing; expected {expected}")
            return default
        value = self.data[key]
        kinds = kinds if isinstance(kinds, tuple) else (kinds,)
        if not isinstance(value, kinds) or isinstance(value, bool) and bool not in kinds:
            self.fail(key, f"expected {expected}, got {value!r}")
        return value

    def subtables(self, key: str, what: str) -> dict[str, dict]:
        tables = self.get(key, dict, f"[{key}.<{what}>] tables", default={})
        for name, value in tables.items():
            if not isinstance(value, dict):
                name = printable(name)
                self.fail(key, f"expected a [{key}.{name}] table, got {name} = {value!r}")
        return tables

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            self.fail(unknown[0], f"unknown key; expected one of: {', '.join(sorted(self.used))}")


def _read_npz(root: Path, table: _Table, fields: tuple[str, ...]) -> tuple[str, dict]:
    """Read the arrays ``fields`` from the npz file named by ``table``'s ``file`` key."""
    rel = table.get("file", str, "a relative path to a .npz file")
    parts = PurePosixPath(rel).parts
    if PurePosixPath(rel).is_absolute() or ".." in parts or not rel.endswith(".npz"):
        table.fail(
            "file", f"expected a relative path to a .npz file inside the recording, got {rel!r}"
        )
    path = root.joinpath(*parts)
    rel = printable(rel)  # from here on for messages, which stay one line
    if not path.is_file():
        raise RecordingError(
            f"{rel}: file not found in {root} (named by {MANIFEST_NAME} "
            f"{printable(table.label)}field 'file')"
        )
    try:
        npz = np.load(path, allow_pickle=False)
        if not isinstance(npz, np.lib.npyio.NpzFile):
            raise RecordingError(
                f"{rel}: expected a .npz archive of named arrays, got a single array"
            )
        with npz:
            for name in fields:
                if name not in npz.files:
                    raise RecordingError(
                        f"{rel}: field {name!r}: missing; expected arrays {', '.join(fields)}, "
                        f"the file holds {', '.join(map(printable, npz.files)) or 'none'}"
                    )
            arrays = {}
            for name in fields:
                try:
                    arrays[name] = npz[name]
                except ValueError as exc:  # e.g. an object array, which needs pickle
                    raise RecordingError(f"{rel}: field {name!r}: cannot read ({exc})") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        if isinstance(exc, RecordingError):
            raise
        raise RecordingError(f"{rel}: cannot read as a .npz archive ({exc})") from None
    for name, array in arrays.items():
        if array.dtype.kind not in "fiu":
            raise RecordingError(
                f"{rel}: field {name!r}: expected a numeric array, got dtype {array.dtype}"
            )
    return rel, arrays


def _build(prefix: str, cls: type, **kwargs: Any) -> Any:
    """``cls(**kwargs)``, its ValueError re-raised as a RecordingError starting with ``prefix``."""
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise RecordingError(f"{prefix}{exc}") from None


def _read_manifest(directory: str | os.PathLike) -> tuple[Path, Any]:
    """The recording's directory (``directory``, or the one holding the named
    ``recording.toml``) and its parsed manifest."""
    root = Path(directory)
    if root.name == MANIFEST_NAME and root.is_file():
        root = root.parent
    manifest = root / MANIFEST_NAME
    if not manifest.is_file():
        raise RecordingError(
            f"{MANIFEST_NAME}: not found in {root}; expected a recording "
            f"directory holding {MANIFEST_NAME}"
        )
    try:
        doc = tomllib.loads(manifest.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise RecordingError(f"{MANIFEST_NAME}: expected UTF-8 text ({exc})") from None
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
        raise RecordingError(f"{MANIFEST_NAME}: invalid TOML: {exc}") from None
    return root, doc


def _check_format_version(top: _Table) -> None:
    version = top.get("format_version", int, f"an integer (format_version = {FORMAT_VERSION})")
    if version != FORMAT_VERSION:
        top.fail(
            "format_version",
            f"unsupported format version {version}; "
            f"this fgposer reads format_version = {FORMAT_VERSION}",
        )


def _read_subject(top: _Table) -> Subject:
    subject_table = _Table(top.get("subject", dict, "a [subject] table"), "[subject] ")
    subject = _build(
        f"{MANIFEST_NAME}: [subject] ",
        Subject,
        height_m=subject_table.get("height_m", (int, float), "the height in m"),
        weight_kg=subject_table.get("weight_kg", (int, float), "the weight in kg", None),
    )
    subject_table.finish()
    return subject


def _read_meta(top: _Table) -> dict[str, MetaValue]:
    meta = top.get("meta", dict, "a [meta] table", default={})
    try:
        return _check_meta(meta)
    except ValueError as exc:
        raise RecordingError(f"{MANIFEST_NAME}: [meta] {exc}") from None


def _read_cameras(top: _Table) -> dict[str, Camera]:
    cameras: dict[str, Camera] = {}
    for cam_name, data in top.subtables("camera", "name").items():
        where = f"{MANIFEST_NAME}: [camera.{printable(cam_name)}]"
        try:
            camera = Camera.from_dict(data, where)
        except (ValueError, KeyError, TypeError) as exc:
            message = str(exc)
            raise RecordingError(
                message if message.startswith(where) else f"{where}: {message}"
            ) from None
        if camera.name != cam_name:
            raise RecordingError(
                f"{where} field 'name': expected {cam_name!r} (the table's "
                f"name), got {camera.name!r}"
            )
        cameras[cam_name] = camera
    return cameras


def _read_imu(root: Path, sensor: str, data: Any) -> ImuStream:
    """The ``[imu.<sensor>]`` table and its npz file."""
    table = _Table(data, f"[imu.{sensor}] ")
    segment = table.get("segment", str, "a body segment name")
    try:
        canonical_segment(segment)
    except ValueError as exc:
        table.fail("segment", str(exc))
    acc_frame = table.get("acc_frame", str, f"one of {list(ACC_FRAMES)}", "sensor")
    if acc_frame not in ACC_FRAMES:
        table.fail("acc_frame", f"expected one of {list(ACC_FRAMES)}, got {acc_frame!r}")
    fields = ("t_s", "quat_wxyz") + (() if acc_frame == "none" else ("acc_m_s2",))
    rel, arrays = _read_npz(root, table, fields)
    arrays.setdefault("acc_m_s2", None)
    table.finish()
    return _build(f"{rel}: ", ImuStream, segment=segment, acc_frame=acc_frame, **arrays)


def _read_keypoints(root: Path, cam_name: str, data: Any,
                    cameras: dict[str, Camera]) -> KeypointTrack:
    """The ``[keypoints.<camera>]`` table and its npz file; the camera must be in ``cameras``."""
    table = _Table(data, f"[keypoints.{cam_name}] ")
    if cam_name not in cameras:
        table.fail(
            None,
            f"no camera {cam_name!r}; expected a [camera.{printable(cam_name)}] table "
            f"(cameras: {', '.join(map(printable, cameras)) or 'none'})",
        )
    layout = table.get("layout", str, "a keypoint layout name such as 'coco17'")
    if layout not in LAYOUTS:
        table.fail("layout", f"unknown keypoint layout {layout!r}; expected one of "
                             f"{', '.join(sorted(LAYOUTS))}")
    try:
        names = _names(table.get("names", list, "a list of keypoint names"), "names")
    except ValueError as exc:
        raise RecordingError(f"{MANIFEST_NAME}: {table.label}{exc}") from None
    rel, arrays = _read_npz(root, table, ("t_s", "uv_px", "conf"))
    video = table.get("video", str, "the path of the video the detections come from",
                      default=None)
    if video is not None:
        if not video.strip():
            table.fail("video", "expected the path of a video, got an empty string")
        video = str(root / video)  # relative to the recording's directory, if not absolute
    offset = table.get("video_offset_s", (int, float), "a number of seconds", default=0.0)
    if not math.isfinite(offset):
        table.fail("video_offset_s", f"expected a finite number of seconds, got {offset!r}")
    table.finish()
    uv = arrays["uv_px"]
    if uv.ndim == 3 and uv.shape[1] != len(names):
        table.fail(
            "names",
            f"{len(names)} names, but {rel} has {uv.shape[1]} keypoint columns in uv_px",
        )
    if names != LAYOUTS[layout].names:  # checked here, so that the message names the manifest
        table.fail("names", f"expected the {layout} keypoint names in order "
                            f"{list(LAYOUTS[layout].names)}, got {list(names)}")
    return _build(f"{rel}: ", KeypointTrack, layout=layout, names=names, **arrays,
                  video=video, video_offset_s=float(offset))


def _read_truth(root: Path, top: _Table) -> GroundTruth | None:
    """The optional ``[truth]`` table and its npz file."""
    if "truth" not in top.data:
        return None
    table = _Table(top.get("truth", dict, "a [truth] table"), "[truth] ")
    try:
        joint_names = _names(
            table.get("joint_names", list, "a list of joint names"), "joint_names"
        )
    except ValueError as exc:
        raise RecordingError(f"{MANIFEST_NAME}: {table.label}{exc}") from None
    rel, arrays = _read_npz(
        root, table, ("t_s", "T_world_pelvis", "joint_angles", "joint_positions_world")
    )
    table.finish()
    positions = arrays["joint_positions_world"]
    if positions.ndim == 3 and positions.shape[1] != len(joint_names):
        table.fail(
            "joint_names",
            f"{len(joint_names)} names, but {rel} has "
            f"{positions.shape[1]} joints in joint_positions_world",
        )
    return _build(f"{rel}: ", GroundTruth, joint_names=joint_names, **arrays)


def load_recording(directory: str | os.PathLike) -> Recording:
    """Read and validate the recording in ``directory`` (or named by its ``recording.toml``).

    Raises RecordingError naming the file, the field and what was expected.
    """
    root, doc = _read_manifest(directory)
    top = _Table(doc, "")
    _check_format_version(top)
    name = top.get("name", str, "the recording's name (a string)")
    subject = _read_subject(top)
    meta = _read_meta(top)
    cameras = _read_cameras(top)
    imus = {sensor: _read_imu(root, sensor, data)
            for sensor, data in top.subtables("imu", "sensor").items()}
    keypoints = {cam_name: _read_keypoints(root, cam_name, data, cameras)
                 for cam_name, data in top.subtables("keypoints", "camera").items()}
    truth = _read_truth(root, top)
    top.finish()
    return _build(
        f"{MANIFEST_NAME}: ",
        Recording,
        name=name,
        subject=subject,
        imus=imus,
        cameras=cameras,
        keypoints=keypoints,
        truth=truth,
        meta=meta,
    )
