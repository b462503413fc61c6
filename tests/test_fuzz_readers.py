"""Property-based fuzzing of every reader: a mutated copy of a small valid file either reads,
and then gives finite, well-formed values, or raises FgposerError in one line naming the file.

Each reader starts from a valid example (a literal below, a shipped config, or a file written
by the writers the other tests use; ``test_valid_examples_read`` checks that they all read).
Hypothesis mutates it: text truncated, lines deleted, duplicated, swapped or inserted, numbers
replaced by NaN, inf, huge, tiny, negative or non-numbers, tokens replaced, TOML and JSON keys
deleted, renamed, added or retyped, npz arrays dropped, reshaped, recast or filled with NaN,
files emptied, replaced by random bytes or written in another encoding. Any other exception
than FgposerError (IndexError, KeyError, a ValueError from numpy, UnicodeDecodeError,
OverflowError, ...) fails the test. The budget is fixed and the examples derandomised
(``FUZZ``), so a run is repeatable and short.

The inputs found mishandled (by the fuzz, or by a probe beside what it found) are kept as
plain regression tests at the end.
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
import shutil
import tempfile
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from totalcapture_files import (
    write_calibration_cal,
    write_quaternion_table,
    write_sensors,
    write_vicon,
)
from write_dot import write_csv_columns, write_dot_csv, write_imu_csv
from write_xsens import write_imu_mappings_xml, write_orientations_sto, write_xsens_txt

from fgposer.body.segments import JOINT_NAMES, canonical_segment
from fgposer.camera import Camera
from fgposer.camera_calibration import load_intrinsics
from fgposer.config import config_path
from fgposer.errors import FgposerError
from fgposer.estimator.methods import BACKENDS, MethodConfig, load_method
from fgposer.geometry import QUAT_NORM_TOLERANCE
from fgposer.imu import SensorLayout, load_sensor_layout
from fgposer.io.bvh import BvhMotion, read_bvh
from fgposer.io.calibration_toml import read_calibration_toml, read_cameras
from fgposer.io.camera_rig import load_camera_rig, save_camera_rig
from fgposer.io.dot import read_dot_csv
from fgposer.io.importer import SegmentMapping, read_segment_mapping
from fgposer.io.imu_csv import CsvColumns, load_csv_columns, read_imu_csv
from fgposer.io.imu_files import SensorSamples
from fgposer.io.mot import MotTable, read_mot
from fgposer.io.openpose import read_openpose
from fgposer.io.opensense import ImuMappings, read_imu_mappings, read_orientations_sto
from fgposer.io.totalcapture import (
    ImuCalibration,
    ViconTruth,
    read_calibration_cal,
    read_imu_calibration,
    read_sensors,
    read_vicon,
)
from fgposer.io.trc import TrcMarkers, read_trc, write_trc
from fgposer.io.xsens import read_xsens_txt
from fgposer.recording import KeypointTrack, Recording, load_recording, save_recording
from fgposer.sim.noise import NoiseProfile, load_noise_profile

# The budget: examples per reader, fixed and derandomised so that CI runs the same inputs
# every time (about 30 s for the module on a 2-core machine). FGPOSER_FUZZ_EXAMPLES=2500 runs
# a deeper search by hand (15 min; what it finds goes to the regression tests below).
FUZZ = settings(max_examples=int(os.environ.get("FGPOSER_FUZZ_EXAMPLES", "120")),
                deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])
INT64_MAX = 2**63 - 1


# --------------------------------------------------------------------------- mutations

# What a number in a file is replaced by: not numbers, non-finite, huge, tiny, negative,
# whole where a fraction is expected and the other way round.
ODD_NUMBERS = ("nan", "inf", "-inf", "1e309", "1e308", "-1e308", "5e-324", "0", "-1", "0.5",
               "4294967296", "1" + "0" * 25, "1" + "0" * 400, "9" * 5000, "abc", "", "1e")
ODD_CHARS = ("\x00", "\t", "\r", "\n", " ", ",", ";", ":", "=", '"', "'", "[", "]", "{", "}",
             "#", "/", "\\", "é", "\ufeff", "\u2028", "€", "\x85")
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_TOKEN = re.compile(r"[^\s,;=:\[\]{}\"]+")


# Text edits, numbers most often (where a reader's checks are most needed).
EDITS = ("number", "number", "number", "number", "token", "token", "delete_line",
         "duplicate_line", "swap_lines", "insert_line", "truncate", "char", "empty")


def _odd_text() -> st.SearchStrategy[str]:
    return st.one_of(st.sampled_from(ODD_NUMBERS), st.sampled_from(ODD_CHARS),
                     st.text(max_size=12))


def _spots(text: str, pattern: re.Pattern) -> list[list[tuple[int, int]]]:
    """Where ``pattern`` matches in ``text`` (start, end), grouped by the shape of their line
    (its numbers blanked), so that a header line is picked as often as all the data rows
    alike."""
    groups: dict[str, list[tuple[int, int]]] = {}
    offset = 0
    for line in text.split("\n"):
        shape = _NUMBER.sub("#", line).strip()
        for m in pattern.finditer(line):
            groups.setdefault(shape, []).append((offset + m.start(), offset + m.end()))
        offset += len(line) + 1
    return list(groups.values())


@st.composite
def edited_text(draw, text: str) -> str:
    """``text`` after 1-3 edits of its lines, numbers, tokens or characters."""
    for _ in range(draw(st.integers(1, 3))):
        lines = text.split("\n")
        op = draw(st.sampled_from(EDITS))
        line = draw(st.integers(0, len(lines) - 1))
        if op in ("number", "token"):
            groups = _spots(text, _NUMBER if op == "number" else _TOKEN)
            if groups:
                start, end = draw(st.sampled_from(draw(st.sampled_from(groups))))
                odd = st.one_of(st.sampled_from(ODD_NUMBERS), _odd_text())
                text = text[:start] + draw(odd) + text[end:]
        elif op == "delete_line":
            del lines[line]
            text = "\n".join(lines)
        elif op == "duplicate_line":
            lines.insert(line, lines[line])
            text = "\n".join(lines)
        elif op == "swap_lines":
            other = draw(st.integers(0, len(lines) - 1))
            lines[line], lines[other] = lines[other], lines[line]
            text = "\n".join(lines)
        elif op == "insert_line":
            lines.insert(line, draw(st.one_of(_odd_text(), st.sampled_from(lines))))
            text = "\n".join(lines)
        elif op == "truncate":
            text = text[:draw(st.integers(0, len(text)))]
        elif op == "char":
            at = draw(st.integers(0, len(text)))
            text = text[:at] + draw(st.one_of(st.sampled_from(ODD_CHARS), st.characters())) \
                + text[at:]
        else:
            text = ""
    return text


@st.composite
def encoded(draw, text: str) -> bytes:
    """``text`` as bytes: mostly UTF-8, sometimes another encoding or with stray bytes."""
    how = draw(st.sampled_from(("utf-8", "utf-8", "utf-8", "utf-8-sig", "utf-16", "latin-1",
                                "stray bytes")))
    if how == "latin-1":
        return text.encode("latin-1", errors="replace") + b"\xe9\xff"
    if how == "stray bytes":
        data = text.encode("utf-8", errors="surrogatepass")
        at = draw(st.integers(0, len(data)))
        return data[:at] + draw(st.binary(min_size=1, max_size=6)) + data[at:]
    return text.encode(how, errors="surrogatepass")


def mutated_bytes(text: str) -> st.SearchStrategy[bytes]:
    """The file's bytes after text edits (or, now and then, random bytes)."""
    return st.one_of(edited_text(text).flatmap(encoded), st.binary(max_size=300))


# Values a TOML or JSON key is given: the kinds a reader must tell apart.
WORDS = ("sensor", "none", "pelvis", "l_foot", "coco17", "body25", "per-frame", "fixed-lag",
         "lm", "isam2", "s", "ms", "wxyz", "xyzw", "m/s^2", "world", "removed", "truth.npz",
         "imu/pelvis.npz", "../truth.npz", "/tmp/x.npz", "", " ", "a\nb", "cam_01")
ODD_VALUES = (0, -1, 10**400, 2**63, math.nan, math.inf, -math.inf, 1e308, 5e-324, 0.5, True,
              "")
_LEAVES = st.one_of(st.sampled_from(ODD_VALUES), st.sampled_from(ODD_VALUES), st.integers(),
                    st.floats(), st.booleans(), st.text(max_size=8), st.sampled_from(WORDS),
                    st.builds(list), st.builds(dict))
TOML_VALUES = st.recursive(
    _LEAVES, lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.text(min_size=1, max_size=6), inner, max_size=3)),
    max_leaves=8)
JSON_VALUES = st.recursive(
    st.one_of(st.none(), _LEAVES), lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8)


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (keys and indices) to a node under ``node``."""
    items = node.items() if isinstance(node, dict) else (
        enumerate(node) if isinstance(node, list) else ())
    out = []
    for key, value in items:
        out.append(prefix + (key,))
        out += _paths(value, prefix + (key,))
    return out


def _at(node: Any, path: tuple) -> Any:
    for key in path:
        node = node[key]
    return node


@st.composite
def edited_tree(draw, doc: dict, values: st.SearchStrategy) -> dict:
    """A deep copy of ``doc`` after 1-3 edits: a node replaced, deleted, renamed or resized,
    or a key added."""
    doc = copy.deepcopy(doc)
    names = sorted({str(p[-1]) for p in _paths(doc)})
    key_names = st.one_of(st.sampled_from(names or ["x"]), st.text(min_size=1, max_size=6))
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        op = draw(st.sampled_from(("replace", "delete", "add", "rename", "resize")))
        if not paths or op == "add":
            tables = [()] + [p for p in paths if isinstance(_at(doc, p), dict)]
            _at(doc, draw(st.sampled_from(tables)))[draw(key_names)] = copy.deepcopy(draw(values))
            continue
        path = draw(st.sampled_from(paths))
        parent, key = _at(doc, path[:-1]), path[-1]
        if op == "replace":
            parent[key] = copy.deepcopy(draw(values))
        elif op == "delete":
            del parent[key]
        elif op == "rename" and isinstance(parent, dict):
            parent[draw(key_names)] = parent.pop(key)
        elif isinstance(parent[key], list) and parent[key]:
            items = parent[key]
            k = draw(st.integers(0, len(items) - 1))
            if draw(st.booleans()):
                del items[k]
            else:
                items.insert(k, copy.deepcopy(items[k]))
        else:
            parent[key] = [parent[key]]
    return doc


def mutated_toml(text: str) -> st.SearchStrategy[bytes]:
    """A TOML file's bytes after text edits or edits of its parsed tables."""
    doc = tomllib.loads(text)
    return st.one_of(mutated_bytes(text),
                     edited_tree(doc, TOML_VALUES).map(lambda d: tomli_w.dumps(d).encode()))


def mutated_json(doc: Any) -> st.SearchStrategy[bytes]:
    text = json.dumps(doc, indent=1)
    return st.one_of(mutated_bytes(text),
                     edited_tree(doc, JSON_VALUES).map(lambda d: json.dumps(d).encode()))


# --------------------------------------------------------------------------- the property


def outcome(read: Callable[[], Any], *names: str) -> Any:
    """``read()``'s result, or None when it raised an FgposerError whose message is one line
    naming one of ``names`` (a file's name or path). Any other exception propagates."""
    try:
        return read()
    except FgposerError as exc:
        message = str(exc)
        assert len(message.splitlines()) <= 1, f"a message of several lines: {message!r}"
        assert any(name in message for name in names), \
            f"the message names none of {names}: {message!r}"
        return None


def fresh_dir(tmp_path: Path) -> Path:
    """A new empty folder for one example (tmp_path is shared by all of a test's examples)."""
    return Path(tempfile.mkdtemp(dir=tmp_path))


def finite(*arrays: Any) -> None:
    for array in arrays:
        if array is not None:
            array = np.asarray(array, dtype=float)
            assert np.isfinite(array).all(), f"non-finite values in {array!r:.200}"


def check_camera(camera: Camera) -> None:
    assert isinstance(camera, Camera)
    assert isinstance(camera.width_px, int) and 0 < camera.width_px <= INT64_MAX
    assert isinstance(camera.height_px, int) and 0 < camera.height_px <= INT64_MAX
    finite(camera.K, camera.dist, camera.R_cam_world, camera.t_cam_world)
    np.testing.assert_allclose(camera.R_cam_world @ camera.R_cam_world.T, np.eye(3), atol=1e-5)


def check_increasing(t_s: np.ndarray) -> None:
    finite(t_s)
    assert t_s.ndim == 1 and len(t_s) > 0 and np.all(np.diff(t_s) > 0)


def check_unit_quaternions(quat_wxyz: np.ndarray, atol: float = 1e-6) -> None:
    """Unit quaternions: to rounding where a reader renormalises (the vendor readers), else
    within ``atol`` (a recording stores them as given, within QUAT_NORM_TOLERANCE)."""
    finite(quat_wxyz)
    np.testing.assert_allclose(np.linalg.norm(quat_wxyz, axis=-1), 1.0, atol=atol)


def check_samples(samples: SensorSamples) -> None:
    assert isinstance(samples, SensorSamples)
    check_increasing(samples.t_s)
    check_unit_quaternions(samples.quat_wxyz)
    finite(samples.acc_m_s2)
    assert math.isfinite(samples.rate_hz) and samples.rate_hz > 0
    assert 0 <= samples.dropped_samples <= INT64_MAX
    assert samples.clock_wrap_s is None or (math.isfinite(samples.clock_wrap_s)
                                            and samples.clock_wrap_s > 0)


def check_track(track: KeypointTrack) -> None:
    assert isinstance(track, KeypointTrack)
    check_increasing(track.t_s)
    finite(track.conf)
    assert np.all((track.conf >= 0) & (track.conf <= 1))
    finite(track.uv_px[track.conf > 0])


def check_recording(rec: Recording) -> None:
    assert isinstance(rec, Recording)
    for imu in rec.imus.values():
        check_increasing(imu.t_s)
        check_unit_quaternions(imu.quat_wxyz, QUAT_NORM_TOLERANCE)
        finite(imu.acc_m_s2)
    for camera in rec.cameras.values():
        check_camera(camera)
    for track in rec.keypoints.values():
        check_track(track)
    if rec.truth is not None:
        check_increasing(rec.truth.t_s)
        finite(rec.truth.T_world_pelvis, rec.truth.joint_angles,
               rec.truth.joint_positions_world)
    assert math.isfinite(rec.subject.height_m)


def check_bvh(motion: BvhMotion) -> None:
    assert isinstance(motion, BvhMotion)
    finite(motion.offsets_m, motion.root_position_m, motion.R_parent_joint,
           motion.t_parent_joint_m)
    assert math.isfinite(motion.rate_hz) and motion.rate_hz > 0
    assert math.isfinite(motion.unit_m) and motion.unit_m > 0
    R_world, p_world = motion.forward()
    finite(R_world, p_world)


def check_numbers(obj: Any) -> None:
    """Every number in a (nested) dataclass of config values is finite and an int fits in
    64 bits."""
    values = obj.__dict__.values() if hasattr(obj, "__dict__") else ()
    for value in values:
        if isinstance(value, bool) or isinstance(value, str) or value is None:
            continue
        if isinstance(value, int):
            assert -INT64_MAX - 1 <= value <= INT64_MAX, f"integer {value} beyond 64 bits"
        elif isinstance(value, float):
            assert math.isfinite(value), f"non-finite config value {value!r}"
        elif isinstance(value, dict):
            for item in value.values():
                check_numbers(item)
        else:
            check_numbers(value)


# --------------------------------------------------------------------------- valid examples

BVH = """\
HIERARCHY
ROOT Hips
{
  OFFSET 0.0 90.0 0.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0.0 10.0 0.0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Head
    {
      OFFSET 0.0 60.0 0.0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0.0 10.0 0.0
      }
    }
  }
  JOINT LeftUpLeg
  {
    OFFSET 10.0 -5.0 0.0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftLeg
    {
      OFFSET 0.0 -45.0 0.0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0.0 -50.0 0.0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0.0 90.0 0.0 0.0 0.0 0.0 1.0 2.0 3.0 0.0 0.0 0.0 10.0 0.0 0.0 5.0 0.0 0.0
1.0 90.5 0.0 1.0 0.0 0.0 1.5 2.0 3.0 0.0 1.0 0.0 12.0 0.0 0.0 6.0 0.0 0.0
2.0 91.0 0.0 2.0 0.0 0.0 2.0 2.0 3.0 0.0 2.0 0.0 14.0 0.0 0.0 7.0 0.0 0.0
"""

POSE2SIM_CALIBRATION = """\
[cam_01]
name = "cam01"
size = [ 640.0, 480.0]
matrix = [ [ 500.0, 0.0, 320.0], [ 0.0, 500.0, 240.0], [ 0.0, 0.0, 1.0]]
distortions = [ 0.1, -0.01, 0.001, 0.002]
rotation = [ 0.1, 0.2, 0.3]
translation = [ 0.5, -0.2, 3.0]
fisheye = false

[cam_02]
name = "cam02"
size = [ 1920.0, 1080.0]
matrix = [ [ 1400.0, 0.0, 960.0], [ 0.0, 1400.0, 540.0], [ 0.0, 0.0, 1.0]]
distortions = [ 0.0, 0.0, 0.0, 0.0, 0.01]
rotation = [ -0.4, 1.2, 0.0]
translation = [ 0.0, 0.1, 4.0]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"""

INTRINSICS = """\
K = [[500.0, 0.0, 320.0], [0.0, 505.0, 240.0], [0.0, 0.0, 1.0]]
dist = [0.01, -0.002, 0.0, 0.0, 0.0]
width_px = 640
height_px = 480
rms_px = 0.3
per_image_rms_px = [0.2, 0.3, 0.4]
board = "9x6"
square_m = 0.025
"""

SEGMENT_MAPPING = """\
[imu.00B42268]
segment = "pelvis"

[imu.00B4227C]
segment = "femur_r_imu"
"""

MOT = """\
Coordinates
version=1
nRows=3
nColumns=4
inDegrees=yes

Units are S.I. units (second, meters, Newtons, ...)
Angles are in degrees.

endheader
time\tpelvis_tilt\tknee_angle_r\tankle_angle_r
0.000000\t1.000000\t-5.000000\t2.500000
0.016667\t1.100000\t-6.000000\t2.400000
0.033333\t1.200000\t-7.000000\t2.300000
"""

# unit quaternions (w, x, y, z) and specific forces for the IMU examples
QUATS = np.array([[1.0, 0.0, 0.0, 0.0], [0.9238795, 0.3826834, 0.0, 0.0],
                  [0.7071068, 0.0, 0.7071068, 0.0], [0.5, 0.5, 0.5, 0.5],
                  [0.0, 0.0, 0.0, 1.0], [0.7071068, 0.0, 0.0, -0.7071068]])
ACCS = np.array([[0.1, 0.2, 9.8], [0.0, 1.0, 9.7], [-0.3, 0.0, 9.9], [0.0, 0.0, 9.81],
                 [1.0, -1.0, 9.0], [0.2, 0.2, 9.6]])


def openpose_person(rng: np.random.Generator, centre_px: tuple[float, float]) -> list[float]:
    """An 18-point OpenPose COCO person around ``centre_px``: x, y, c triplets."""
    uv = np.asarray(centre_px) + rng.uniform(-80.0, 80.0, size=(18, 2))
    uv[:, 1] += np.linspace(-150.0, 150.0, 18)
    c = rng.uniform(0.3, 1.0, size=18)
    c[3] = 0.0  # one point undetected
    return [round(float(v), 3) for v in np.column_stack([uv, c]).ravel()]


def openpose_frames() -> dict[str, dict]:
    rng = np.random.default_rng(7)
    frames = {}
    for n in range(3):
        people = [{"person_id": [-1], "pose_keypoints_2d": openpose_person(rng, (320 + n, 240))}]
        if n == 1:  # a bystander
            people.append({"person_id": [-1],
                           "pose_keypoints_2d": openpose_person(rng, (100.0, 200.0))})
        frames[f"clip_{n:012d}_keypoints.json"] = {"version": 1.3, "people": people}
    return frames


def two_cameras() -> list[Camera]:
    return [
        Camera.look_at("left", 640, 480, 500.0, (3.0, -2.0, 1.5), (0.0, 0.0, 1.0),
                       dist=(0.01, -0.002, 0.0, 0.0, 0.0)),
        Camera.look_at("right", 1920, 1080, 1400.0, (-3.0, -2.0, 1.2), (0.0, 0.0, 1.0)),
    ]


def _small_recording(rec: Recording, n: int = 12) -> Recording:
    """``rec`` with three IMUs and the first ``n`` samples and frames of every stream."""
    import dataclasses

    imus = {name: dataclasses.replace(imu, t_s=imu.t_s[:n], quat_wxyz=imu.quat_wxyz[:n],
                                      acc_m_s2=imu.acc_m_s2[:n])
            for name, imu in list(rec.imus.items())[:3]}
    keypoints = {name: dataclasses.replace(track, t_s=track.t_s[:n], uv_px=track.uv_px[:n],
                                           conf=track.conf[:n])
                 for name, track in rec.keypoints.items()}
    truth = rec.truth
    truth = dataclasses.replace(truth, t_s=truth.t_s[:n], T_world_pelvis=truth.T_world_pelvis[:n],
                                joint_angles=truth.joint_angles[:n],
                                joint_positions_world=truth.joint_positions_world[:n])
    return dataclasses.replace(rec, imus=imus, keypoints=keypoints, truth=truth,
                               meta=dict(list(rec.meta.items())[:6]))


class Examples(dict):
    """The valid examples by name; shown by name only in Hypothesis's reports."""

    def __repr__(self) -> str:
        return f"<valid examples {', '.join(self)}>"

    def _repr_pretty_(self, printer, cycle) -> None:
        printer.text(repr(self))


@pytest.fixture(scope="module")
def valid(tmp_path_factory) -> Examples:
    """Every reader's valid example: name -> the file's text (or a folder for a recording)."""
    from fgposer.imu import load_sensor_layout as layout
    from fgposer.sim.cameras import cameras_for_motion
    from fgposer.sim.noise import load_noise_profile as noise
    from fgposer.sim.simulate import simulate
    from fgposer.sim.walk import WalkParams, make_walk

    root = tmp_path_factory.mktemp("valid")
    out = Examples({
        "bvh": BVH, "pose2sim": POSE2SIM_CALIBRATION, "intrinsics": INTRINSICS,
        "segment_mapping": SEGMENT_MAPPING, "mot": MOT, "openpose": openpose_frames(),
        "method": config_path("methods/fixed-lag.toml").read_text(encoding="utf-8"),
        "weights": config_path("weights/tuned-fixed-lag.toml").read_text(encoding="utf-8"),
        "layout": config_path("sensors/sparse6.toml").read_text(encoding="utf-8"),
        "noise": config_path("noise/realistic.toml").read_text(encoding="utf-8"),
    })

    walk = make_walk(WalkParams(duration_s=4.2, tpose_s=0.2))
    sim = simulate(walk, layout("sparse6"), cameras_for_motion(walk, 1), noise("realistic"),
                   seed=3)
    out["recording"] = save_recording(_small_recording(sim.recording), root / "recording")

    save_camera_rig(two_cameras(), root / "rig.toml", description="two cameras")
    out["rig"] = (root / "rig.toml").read_text(encoding="utf-8")

    n = len(QUATS)
    t_s = 10.0 + np.arange(n) / 100.0
    variants = {
        "xsens_matrix": dict(orientation="matrix"),
        "xsens_quat_stf": dict(orientation="quat", sample_time_fine_start=2**32 - 30),
        "xsens_euler_free": dict(orientation="euler", free_acc=True),
    }
    for name, options in variants.items():
        out[name] = write_xsens_txt(root / f"MT_{name}_00B42268.txt", t_s, QUATS, ACCS, 100.0,
                                    first_packet=65533, **options).read_text()
    out["dot"] = write_dot_csv(root / "dot.csv", np.arange(n) / 60.0, QUATS, ACCS,
                               acc_kind="both").read_text(encoding="utf-8")
    out["dot_euler"] = write_dot_csv(root / "dot_euler.csv", np.arange(n) / 60.0, QUATS, ACCS,
                                     euler=True, style="sdk", packet_counter=False,
                                     output_rate=False).read_text(encoding="utf-8")
    options = dict(time_unit="us", time_wraps_at=2**32, acc_frame="world", gravity="removed")
    out["imu_csv"] = write_imu_csv(root / "thigh.csv", 4294.9 + np.arange(n) / 50.0, QUATS,
                                   ACCS, **options).read_text(encoding="utf-8")
    out["csv_columns"] = write_csv_columns(root / "columns.toml", id_regex="^([a-z]+)",
                                           **options).read_text(encoding="utf-8")
    out["sto"] = write_orientations_sto(root / "o.sto", np.arange(n) / 100.0,
                                        {"pelvis_imu": QUATS, "femur_r_imu": QUATS[::-1]}
                                        ).read_text()
    out["mapping_xml"] = write_imu_mappings_xml(
        root / "map.xml", "MT_012005D6_009-001",
        {"00B42268": "pelvis_imu", "00B4227C": "femur_r_imu"}).read_text()
    write_trc(root / "m.trc", ["nose", "l_hip"], np.arange(3) / 30.0,
              np.arange(18, dtype=float).reshape(3, 2, 3) / 10.0, units="mm")
    out["trc"] = (root / "m.trc").read_text(encoding="utf-8")

    names = ["Pelvis", "L_Foot"]
    write_sensors(root / "s.sensors", names, np.stack([QUATS[:3], QUATS[3:]]),
                  np.stack([ACCS[:3], ACCS[3:]]))
    out["tc_sensors"] = (root / "s.sensors").read_text()
    write_quaternion_table(root / "ref.txt", {"Pelvis": np.eye(3),
                                              "L_Foot": Camera.look_at(
                                                  "c", 10, 10, 1.0, (1, 2, 3), (0, 0, 0)
                                              ).R_cam_world})
    out["tc_ref"] = (root / "ref.txt").read_text()
    write_calibration_cal(root / "calibration.cal", two_cameras())
    out["tc_cal"] = (root / "calibration.cal").read_text()
    R = np.broadcast_to(two_cameras()[0].R_cam_world, (3, 3, 3, 3))
    write_vicon(root, ["Hips", "Spine", "Head"],
                np.arange(27, dtype=float).reshape(3, 3, 3) / 10.0, R)
    out["tc_pos"] = (root / "gt_skel_gbl_pos.txt").read_text()
    out["tc_ori"] = (root / "gt_skel_gbl_ori.txt").read_text()
    return out


def write(folder: Path, name: str, data: bytes | str) -> Path:
    path = folder / name
    path.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8"))
    return path


# --------------------------------------------------------------------------- readers


def read_recording_checked(directory: Path, *names: str) -> None:
    rec = outcome(lambda: load_recording(directory), *names)
    if rec is not None:
        check_recording(rec)


@FUZZ
@given(data=st.data())
def test_recording_manifest(valid, tmp_path, data):
    folder = fresh_dir(tmp_path) / "rec"
    shutil.copytree(valid["recording"], folder)
    text = (folder / "recording.toml").read_text(encoding="utf-8")
    write(folder, "recording.toml", data.draw(mutated_toml(text)))
    read_recording_checked(folder, "recording.toml")


def _odd_array(draw, array: np.ndarray) -> Any:
    """``array`` reshaped, recast, cut, repeated or with odd values put in."""
    op = draw(st.sampled_from(("fill", "fill_all", "dtype", "cut", "repeat", "reverse",
                               "transpose", "add_axis", "ravel", "last_axis", "scalar",
                               "empty")))
    odd = draw(st.sampled_from((math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -1.0, 2.0,
                                5e-324, 1e20)))
    array = np.array(array)
    if op in ("fill", "fill_all") and array.size and array.dtype.kind == "f":
        if op == "fill_all":
            array[...] = odd
        else:
            array.flat[draw(st.integers(0, array.size - 1))] = odd
        return array
    if op == "dtype":
        kind = draw(st.sampled_from(("float32", "int64", "int8", "uint8", "bool", "complex128",
                                     "U5", "object", "float16")))
        return array.astype(kind)
    if op == "cut" and array.ndim:
        return array[:draw(st.integers(0, len(array)))]
    if op == "repeat" and array.ndim:
        return np.repeat(array, 2, axis=0)
    if op == "reverse" and array.ndim:
        return array[::-1]
    if op == "transpose":
        return array.T
    if op == "add_axis":
        return array[None]
    if op == "ravel":
        return array.ravel()
    if op == "last_axis" and array.ndim:
        return array[..., :-1]
    if op == "scalar":
        return np.float64(odd)
    return np.zeros((0,) * max(array.ndim, 1))


@FUZZ
@given(data=st.data())
def test_recording_arrays(valid, tmp_path, data):
    folder = fresh_dir(tmp_path) / "rec"
    shutil.copytree(valid["recording"], folder)
    path = data.draw(st.sampled_from(sorted(folder.rglob("*.npz"))))
    how = data.draw(st.sampled_from(("arrays", "arrays", "arrays", "bytes", "npy")))
    if how == "bytes":
        original = path.read_bytes()
        cut = data.draw(st.integers(0, len(original)))
        path.write_bytes(original[:cut] + data.draw(st.binary(max_size=40)))
    elif how == "npy":
        with open(path, "wb") as f:
            np.save(f, np.zeros(3))
    else:
        with np.load(path) as npz:
            arrays = {key: npz[key] for key in npz.files}
        for _ in range(data.draw(st.integers(1, 2))):
            key = data.draw(st.sampled_from(sorted(arrays)))
            op = data.draw(st.sampled_from(("change", "change", "change", "drop", "add",
                                            "rename")))
            if op == "drop" and len(arrays) > 1:
                del arrays[key]
            elif op == "add":
                arrays[data.draw(st.text(min_size=1, max_size=6))] = np.zeros(2)
            elif op == "rename":
                arrays[data.draw(st.sampled_from(("t_s", "uv_px", "conf", "quat_wxyz", "x")))] \
                    = arrays.pop(key)
            else:
                arrays[key] = _odd_array(data.draw, arrays[key])
        np.savez(path, **arrays)
    read_recording_checked(folder, path.name)


@FUZZ
@given(data=st.data(), drop_lead_in=st.booleans())
def test_bvh(valid, tmp_path, data, drop_lead_in):
    path = write(fresh_dir(tmp_path), "clip.bvh", data.draw(mutated_bytes(valid["bvh"])))
    motion = outcome(lambda: read_bvh(path, drop_lead_in=drop_lead_in), path.name)
    if motion is not None:
        check_bvh(motion)


@FUZZ
@given(data=st.data(), unit_m=st.sampled_from((0.01, 1.0, 1e-300, 1e300)))
def test_bvh_with_unit(valid, tmp_path, data, unit_m):
    path = write(fresh_dir(tmp_path), "clip.bvh", data.draw(mutated_bytes(valid["bvh"])))
    motion = outcome(lambda: read_bvh(path, unit_m=unit_m), path.name)
    if motion is not None:
        check_bvh(motion)


@FUZZ
@given(data=st.data(), layout=st.sampled_from((None, None, "coco18", "body25")))
def test_openpose(valid, tmp_path, data, layout):
    folder = fresh_dir(tmp_path) / "pose_json"
    folder.mkdir()
    frames = valid["openpose"]
    for name, doc in frames.items():
        write(folder, name, json.dumps(doc))
    first = frames[sorted(frames)[0]]
    changed = []  # the files edited, renamed or added
    for _ in range(data.draw(st.integers(1, 2))):
        name = data.draw(st.sampled_from(sorted(p.name for p in folder.glob("*.json"))))
        how = data.draw(st.sampled_from(("edit", "edit", "edit", "rename", "add")))
        if how == "edit":
            write(folder, name, data.draw(mutated_json(frames.get(name, first))))
        elif how == "rename":
            new = data.draw(st.sampled_from((
                "clip_000000000001_keypoints.json", "clip_keypoints.json", "clip.json",
                "clip_99999999999999999999_keypoints.json", "clip_99999999999999999998.json",
                "clip_-5.json", "clip_5.json.json", "1e400.json")))
            (folder / name).rename(folder / new)
            name = new
        else:
            name = data.draw(st.sampled_from(("clip_000000000007_keypoints.json", "x.json",
                                              "clip_99999999999999999999.json")))
            write(folder, name, data.draw(mutated_json(first)))
        changed.append(name)
    track = outcome(lambda: read_openpose(folder, layout=layout), *changed, str(folder))
    if track is not None:
        check_track(track)


@FUZZ
@given(data=st.data(), dialect=st.sampled_from(("pose2sim", "rig")),
       reader=st.sampled_from(("read_cameras", "own")))
def test_camera_calibration(valid, tmp_path, data, dialect, reader):
    path = write(fresh_dir(tmp_path), "calib.toml", data.draw(mutated_toml(valid[dialect])))
    own = read_calibration_toml if dialect == "pose2sim" else load_camera_rig
    cameras = outcome(lambda: (read_cameras if reader == "read_cameras" else own)(path),
                      path.name)
    if cameras is not None:
        for camera in (cameras.values() if isinstance(cameras, dict) else cameras):
            check_camera(camera)


@FUZZ
@given(data=st.data())
def test_intrinsics(valid, tmp_path, data):
    path = write(fresh_dir(tmp_path), "intrinsics.toml",
                 data.draw(mutated_toml(valid["intrinsics"])))
    result = outcome(lambda: load_intrinsics(path), path.name)
    if result is not None:
        K, dist, width_px, height_px = result
        finite(K, dist)
        assert K.shape == (3, 3) and dist.shape == (5,)
        assert 0 < width_px <= INT64_MAX and 0 < height_px <= INT64_MAX


@FUZZ
@given(data=st.data(), name=st.sampled_from(("xsens_matrix", "xsens_quat_stf",
                                             "xsens_euler_free")),
       rate_hz=st.sampled_from((None, None, 100.0)))
def test_xsens(valid, tmp_path, data, name, rate_hz):
    path = write(fresh_dir(tmp_path), "MT_012005D6_009-001_00B42268.txt",
                 data.draw(mutated_bytes(valid[name])))
    samples = outcome(lambda: read_xsens_txt(path, rate_hz=rate_hz), path.name)
    if samples is not None:
        check_samples(samples)


@FUZZ
@given(data=st.data(), name=st.sampled_from(("dot", "dot_euler")))
def test_dot(valid, tmp_path, data, name):
    path = write(fresh_dir(tmp_path), "DOT_pelvis.csv", data.draw(mutated_bytes(valid[name])))
    samples = outcome(lambda: read_dot_csv(path), path.name)
    if samples is not None:
        check_samples(samples)


@FUZZ
@given(data=st.data())
def test_imu_csv(valid, tmp_path, data):
    folder = fresh_dir(tmp_path)
    columns = load_csv_columns(write(folder, "columns.toml", valid["csv_columns"]))
    path = write(folder, "thigh_l.csv", data.draw(mutated_bytes(valid["imu_csv"])))
    samples = outcome(lambda: read_imu_csv(path, columns), path.name)
    if samples is not None:
        check_samples(samples)


@FUZZ
@given(data=st.data())
def test_imu_csv_columns(valid, tmp_path, data):
    folder = fresh_dir(tmp_path)
    csv = write(folder, "thigh_l.csv", valid["imu_csv"])
    path = write(folder, "columns.toml", data.draw(mutated_toml(valid["csv_columns"])))
    columns = outcome(lambda: load_csv_columns(path), path.name)
    if columns is not None:
        assert isinstance(columns, CsvColumns)
        # a valid mapping of other columns may not fit the CSV: then the CSV's error
        samples = outcome(lambda: read_imu_csv(csv, columns), csv.name, path.name)
        if samples is not None:
            check_samples(samples)


@FUZZ
@given(data=st.data(), rotate=st.booleans())
def test_opensense_sto(valid, tmp_path, data, rotate):
    path = write(fresh_dir(tmp_path), "walk_orientations.sto",
                 data.draw(mutated_bytes(valid["sto"])))
    R_zup_file = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]) if rotate \
        else None
    sensors = outcome(lambda: read_orientations_sto(path, R_zup_file), path.name)
    if sensors is not None:
        for samples in sensors.values():
            check_samples(samples)


@FUZZ
@given(data=st.data())
def test_opensense_mappings(valid, tmp_path, data):
    path = write(fresh_dir(tmp_path), "myIMUMappings.xml",
                 data.draw(mutated_bytes(valid["mapping_xml"])))
    mappings = outcome(lambda: read_imu_mappings(path), path.name)
    if mappings is not None:
        assert isinstance(mappings, ImuMappings) and mappings.sensors
        assert all(isinstance(k, str) and isinstance(v, str) and v
                   for k, v in mappings.sensors.items())


@FUZZ
@given(data=st.data(), kind=st.sampled_from(("toml", "xml")))
def test_segment_mapping(valid, tmp_path, data, kind):
    text = valid["segment_mapping"] if kind == "toml" else valid["mapping_xml"]
    mutated = data.draw(mutated_toml(text) if kind == "toml" else mutated_bytes(text))
    path = write(fresh_dir(tmp_path), f"mapping.{kind}", mutated)
    mapping = outcome(lambda: read_segment_mapping(path), path.name)
    if mapping is not None:
        assert isinstance(mapping, SegmentMapping) and mapping.segments
        assert all(canonical_segment(s) in JOINT_NAMES for s in mapping.segments.values())


def check_sensors(sensors: dict[str, SensorSamples]) -> None:
    for samples in sensors.values():
        check_samples(samples)


@FUZZ
@given(data=st.data())
def test_totalcapture_sensors(valid, tmp_path, data):
    path = write(fresh_dir(tmp_path), "s1_acting1_Xsens_AuxFields.sensors",
                 data.draw(mutated_bytes(valid["tc_sensors"])))
    sensors = outcome(lambda: read_sensors(path), path.name)
    if sensors is not None:
        check_sensors(sensors)


@FUZZ
@given(data=st.data(), which=st.sampled_from(("ref", "bone")))
def test_totalcapture_imu_calibration(valid, tmp_path, data, which):
    folder = fresh_dir(tmp_path)
    ref = write(folder, "s1_calib_imu_ref.txt", valid["tc_ref"])
    bone = write(folder, "s1_calib_imu_bone.txt", valid["tc_ref"])
    path = write(folder, (ref if which == "ref" else bone).name,
                 data.draw(mutated_bytes(valid["tc_ref"])))
    calibration = outcome(lambda: read_imu_calibration(ref, bone), path.name)
    if calibration is not None:
        assert isinstance(calibration, ImuCalibration)
        for R in [*calibration.R_vicon_imuworld.values(), *calibration.R_bone_sensor.values()]:
            finite(R)
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)


@FUZZ
@given(data=st.data())
def test_totalcapture_cameras(valid, tmp_path, data):
    path = write(fresh_dir(tmp_path), "calibration.cal", data.draw(mutated_bytes(valid["tc_cal"])))
    cameras = outcome(lambda: read_calibration_cal(path), path.name)
    if cameras is not None:
        for camera in cameras.values():
            check_camera(camera)


@FUZZ
@given(data=st.data(), which=st.sampled_from(("pos", "ori")))
def test_totalcapture_vicon(valid, tmp_path, data, which):
    folder = fresh_dir(tmp_path)
    pos = write(folder, "gt_skel_gbl_pos.txt", valid["tc_pos"])
    ori = write(folder, "gt_skel_gbl_ori.txt", valid["tc_ori"])
    path = pos if which == "pos" else ori
    write(folder, path.name, data.draw(mutated_bytes(valid[f"tc_{which}"])))
    truth = outcome(lambda: read_vicon(pos, ori), path.name)
    if truth is not None:
        assert isinstance(truth, ViconTruth)
        finite(truth.t_s, truth.p_world_m, truth.R_world_joint)


@FUZZ
@given(data=st.data())
def test_trc(valid, tmp_path, data):
    path = write(fresh_dir(tmp_path), "walk.trc", data.draw(mutated_bytes(valid["trc"])))
    markers = outcome(lambda: read_trc(path), path.name)
    if markers is not None:
        assert isinstance(markers, TrcMarkers)
        check_increasing(markers.t_s)
        assert markers.p_trc_m.shape == (len(markers.t_s), len(markers.marker_names), 3)
        assert not np.isinf(markers.p_trc_m).any()  # NaN is an empty cell, inf is not
        assert markers.frame_numbers.shape == markers.t_s.shape


@FUZZ
@given(data=st.data())
def test_mot(valid, tmp_path, data):
    path = write(fresh_dir(tmp_path), "walk.mot", data.draw(mutated_bytes(valid["mot"])))
    table = outcome(lambda: read_mot(path), path.name)
    if table is not None:
        assert isinstance(table, MotTable)
        finite(table.t_s, table.values)
        assert table.values.shape == (len(table.t_s), len(table.names))


def check_method(method: MethodConfig) -> None:
    assert isinstance(method, MethodConfig)
    assert method.backend in BACKENDS and method.solver in BACKENDS[method.backend]
    assert method.lag >= 1 and method.max_iterations >= 1 and method.updates_per_frame >= 1
    check_numbers(method)
    for weights in method.weights.terms.values():
        check_numbers(weights)
    check_numbers(method.weights.prior)


@FUZZ
@given(data=st.data())
def test_method_preset(valid, tmp_path, data):
    path = write(fresh_dir(tmp_path), "my-method.toml", data.draw(mutated_toml(valid["method"])))
    method = outcome(lambda: load_method(path), path.name)
    if method is not None:
        check_method(method)


@FUZZ
@given(data=st.data(), preset=st.sampled_from(("fixed-lag", "full")))
def test_method_weights(valid, tmp_path, data, preset):
    path = write(fresh_dir(tmp_path), "tuned.toml", data.draw(mutated_toml(valid["weights"])))
    method = outcome(lambda: load_method(preset, config=path), path.name)
    if method is not None:
        check_method(method)


@FUZZ
@given(data=st.data())
def test_sensor_layout(valid, tmp_path, data):
    path = write(fresh_dir(tmp_path), "layout.toml", data.draw(mutated_toml(valid["layout"])))
    layout = outcome(lambda: load_sensor_layout(path), path.name)
    if layout is not None:
        assert isinstance(layout, SensorLayout) and layout.segments
        assert set(layout.segments.values()) <= set(JOINT_NAMES)
        assert layout.reference is None or layout.reference in layout.segments


@FUZZ
@given(data=st.data())
def test_noise_profile(valid, tmp_path, data):
    path = write(fresh_dir(tmp_path), "noise.toml", data.draw(mutated_toml(valid["noise"])))
    profile = outcome(lambda: load_noise_profile(path), path.name)
    if profile is not None:
        assert isinstance(profile, NoiseProfile)
        check_numbers(profile.imu)
        check_numbers(profile.keypoints)


# --------------------------------------------------------------------------- the examples


def test_valid_examples_read(valid, tmp_path):
    """Every fuzz starts from a file its reader accepts."""
    check_recording(load_recording(valid["recording"]))
    assert read_bvh(write(tmp_path, "clip.bvh", valid["bvh"])).n_frames == 3
    folder = tmp_path / "pose_json"
    folder.mkdir()
    for name, doc in valid["openpose"].items():
        write(folder, name, json.dumps(doc))
    check_track(read_openpose(folder))
    assert len(read_cameras(write(tmp_path, "p.toml", valid["pose2sim"]))) == 2
    assert len(read_cameras(write(tmp_path, "r.toml", valid["rig"]))) == 2
    load_intrinsics(write(tmp_path, "i.toml", valid["intrinsics"]))
    for name in ("xsens_matrix", "xsens_quat_stf", "xsens_euler_free"):
        check_samples(read_xsens_txt(write(tmp_path, f"MT_{name}_00B42268.txt", valid[name])))
    for name in ("dot", "dot_euler"):
        check_samples(read_dot_csv(write(tmp_path, f"{name}.csv", valid[name])))
    columns = load_csv_columns(write(tmp_path, "columns.toml", valid["csv_columns"]))
    check_samples(read_imu_csv(write(tmp_path, "thigh_l.csv", valid["imu_csv"]), columns))
    assert len(read_orientations_sto(write(tmp_path, "o.sto", valid["sto"]))) == 2
    assert len(read_imu_mappings(write(tmp_path, "m.xml", valid["mapping_xml"])).sensors) == 2
    assert len(read_segment_mapping(write(tmp_path, "m.toml", valid["segment_mapping"]))
               .segments) == 2
    assert len(read_sensors(write(tmp_path, "s.sensors", valid["tc_sensors"]))) == 2
    ref = write(tmp_path, "ref.txt", valid["tc_ref"])
    read_imu_calibration(ref, ref)
    assert len(read_calibration_cal(write(tmp_path, "calibration.cal", valid["tc_cal"]))) == 2
    truth = read_vicon(write(tmp_path, "gt_skel_gbl_pos.txt", valid["tc_pos"]),
                       write(tmp_path, "gt_skel_gbl_ori.txt", valid["tc_ori"]))
    assert truth.p_world_m.shape == (3, 3, 3)
    assert read_trc(write(tmp_path, "m.trc", valid["trc"])).p_trc_m.shape == (3, 2, 3)
    assert read_mot(write(tmp_path, "m.mot", valid["mot"])).values.shape == (3, 3)
    check_method(load_method(write(tmp_path, "m.toml", valid["method"])))
    check_method(load_method("fixed-lag", config=write(tmp_path, "w.toml", valid["weights"])))
    assert len(load_sensor_layout(write(tmp_path, "l.toml", valid["layout"]))) == 6
    load_noise_profile(write(tmp_path, "n.toml", valid["noise"]))


# --------------------------------------------------------------------------- regressions
# The inputs found mishandled, each about the smallest that failed, and what it did before.


def refused(read: Callable[[], Any], path: Path, match: str) -> None:
    """``read()`` raises an FgposerError in one line naming ``path`` and matching ``match``."""
    with pytest.raises(FgposerError, match=match) as info:
        read()
    assert path.name in str(info.value) and len(str(info.value).splitlines()) == 1


def test_bvh_hierarchy_error_is_an_fgposer_error(tmp_path):
    # was a bare ValueError from the tokenizer
    path = write(tmp_path, "clip.bvh", BVH.replace("OFFSET 0.0 90.0 0.0", "OFFSET nan 90.0 0.0"))
    refused(lambda: read_bvh(path), path, r"clip.bvh:4: expected an OFFSET number, got 'nan'")


def test_bvh_frame_time_too_small_for_a_rate(tmp_path):
    # was OverflowError: 1 / 5e-324 is inf
    path = write(tmp_path, "clip.bvh", BVH.replace("Frame Time: 0.0333333", "Frame Time: 5e-324"))
    refused(lambda: read_bvh(path), path, r"clip.bvh:37: expected 'Frame Time: <seconds> > 0'")


def test_mapping_xml_with_an_unknown_encoding(tmp_path):
    # was LookupError from the XML parser
    path = write(tmp_path, "myIMUMappings.xml",
                 '<?xml version="1.0" encoding="UTFnan" ?>\n<OpenSimDocument/>\n')
    refused(lambda: read_imu_mappings(path), path, "not well-formed XML")


def test_trc_time_must_be_a_number(tmp_path, valid):
    # a row "nan" was read as a frame at time NaN
    lines = valid["trc"].split("\n")
    lines.insert(5, "nan")
    path = write(tmp_path, "walk.trc", "\n".join(lines))
    refused(lambda: read_trc(path), path, "line 6: Frame#: expected a whole number >= 0")
    path = write(tmp_path, "walk.trc", valid["trc"].replace("0.033333", "nan"))
    refused(lambda: read_trc(path), path, "line 8: Time: expected a finite time in s")
    path = write(tmp_path, "walk.trc", valid["trc"].replace("0.066667", "0.01"))
    refused(lambda: read_trc(path), path, "line 9: Time: expected times that increase")
    path = write(tmp_path, "walk.trc", valid["trc"].replace("\t700.000000", "\tinf"))
    refused(lambda: read_trc(path), path, "line 8: expected finite marker coordinates")
    empty = read_trc(write(tmp_path, "walk.trc", valid["trc"].replace("\t700.000000", "\t")))
    assert np.isnan(empty.p_trc_m[1, 0, 0])  # an empty cell is a missing marker, as before


def test_recording_keypoint_names_are_the_manifests(tmp_path, valid):
    # the message named keypoints/cam0.npz for names that come from recording.toml
    folder = tmp_path / "rec"
    shutil.copytree(valid["recording"], folder)
    manifest = folder / "recording.toml"
    manifest.write_text(manifest.read_text().replace('"nose"', '"nan"'))
    refused(lambda: load_recording(folder), manifest,
            r"recording.toml: \[keypoints.cam0\] field 'names': expected the coco17 keypoint")


def test_config_number_too_large_for_a_float(tmp_path, valid):
    # was OverflowError: a TOML integer has any size, a float does not
    path = write(tmp_path, "noise.toml", valid["noise"].replace("tilt_noise_deg = 0.3",
                                                                "tilt_noise_deg = 1" + "0" * 400))
    refused(lambda: load_noise_profile(path), path,
            r"\[imu\] tilt_noise_deg: expected a finite number")
    path = write(tmp_path, "rig.toml", valid["rig"].replace("500.0", "1" + "0" * 400, 1))
    refused(lambda: load_camera_rig(path), path, r"\[camera.left\] K: expected finite numbers")


def test_intrinsics_number_too_large_for_a_float(tmp_path):
    path = write(tmp_path, "intrinsics.toml", INTRINSICS.replace("500.0", "1" + "0" * 400))
    refused(lambda: load_intrinsics(path), path, "key 'K': expected")


def test_pose2sim_number_too_large_for_a_float(tmp_path):
    path = write(tmp_path, "calib.toml", POSE2SIM_CALIBRATION.replace("500.0", "1" + "0" * 400))
    refused(lambda: read_cameras(path), path, r"\[cam_01\]: key 'matrix': expected finite")


def test_recording_numbers_too_large_for_a_float(tmp_path, valid):
    folder = tmp_path / "rec"
    shutil.copytree(valid["recording"], folder)
    manifest = folder / "recording.toml"
    text = manifest.read_text()
    manifest.write_text(text.replace("height_m = 1.75", "height_m = 1" + "0" * 400))
    refused(lambda: load_recording(folder), manifest, r"\[subject\] field 'height_m'")
    manifest.write_text(text.replace("1400.0", "1" + "0" * 400, 1))
    refused(lambda: load_recording(folder), manifest, r"\[camera.cam0\].*'K'")


def test_openpose_number_too_large_for_a_float(tmp_path, valid):
    folder = tmp_path / "pose_json"
    folder.mkdir()
    for name, doc in valid["openpose"].items():
        write(folder, name, json.dumps(doc))
    name = sorted(valid["openpose"])[0]
    doc = copy.deepcopy(valid["openpose"][name])
    doc["people"][0]["pose_keypoints_2d"][0] = 10**400
    path = write(folder, name, json.dumps(doc))
    refused(lambda: read_openpose(folder), path, r"people\[0\]: expected numbers")


def test_totalcapture_camera_image_size_too_large(tmp_path, valid):
    # was OverflowError: the width max_col - min_col + 1 was inf
    path = write(tmp_path, "calibration.cal",
                 valid["tc_cal"].replace("0 479 0 639", "0 479 -1e308 1e308"))
    refused(lambda: read_calibration_cal(path), path, "calibration.cal:2: expected whole pixel")


def test_totalcapture_vicon_zero_quaternion(tmp_path, valid):
    # the message named no file: a zero quaternion was divided by its norm
    pos = write(tmp_path, "gt_skel_gbl_pos.txt", valid["tc_pos"])
    ori = write(tmp_path, "gt_skel_gbl_ori.txt", valid["tc_ori"].replace(
        "0.664878690430 0.355832276483 -0.309892389226 0.579039225895", "0 0 0 0", 1))
    refused(lambda: read_vicon(pos, ori), ori, "gt_skel_gbl_ori.txt:2")


def test_imu_csv_counter_modulus_beyond_64_bits(tmp_path, valid):
    # was OverflowError from numpy when unwrapping
    path = write(tmp_path, "columns.toml",
                 valid["csv_columns"].replace("4294967296", str(2**70)))
    refused(lambda: load_csv_columns(path), path, r"\[time\] wraps_at")


def test_xsens_update_rate_too_small(tmp_path, valid):
    # the times came out inf: PacketCounter / 1e-320 Hz
    path = write(tmp_path, "MT_012005D6_009-001_00B42268.txt",
                 valid["xsens_matrix"].replace("100.0Hz", "1e-320Hz"))
    refused(lambda: read_xsens_txt(path), path, "sample 0 is at t = inf s; expected finite")


HUGE_INTEGER = "9" * 5000  # more digits than int() converts: parsers raise a plain ValueError


@pytest.mark.parametrize("count", [HUGE_INTEGER, "²"])
def test_bvh_counts_that_int_refuses(tmp_path, count):
    # str.isdigit() took them, then int() raised ValueError
    path = write(tmp_path, "clip.bvh", BVH.replace("CHANNELS 3", f"CHANNELS {count}", 1))
    refused(lambda: read_bvh(path), path, r"clip.bvh:9: expected a channel count \(integer\)")
    path = write(tmp_path, "clip.bvh", BVH.replace("Frames: 3", f"Frames: {count}"))
    refused(lambda: read_bvh(path), path, r"clip.bvh:36: expected 'Frames: <integer>'")


def test_mot_row_count_that_int_refuses(tmp_path):
    path = write(tmp_path, "walk.mot", MOT.replace("nRows=3", "nRows=²"))
    assert read_mot(path).values.shape == (3, 3)  # not a count: not checked, as before
    path = write(tmp_path, "walk.mot", MOT.replace("nRows=3", f"nRows={HUGE_INTEGER}"))
    assert read_mot(path).values.shape == (3, 3)


def test_integers_too_long_for_the_parsers(tmp_path, valid):
    path = write(tmp_path, "clip_000000000000_keypoints.json",
                 json.dumps(valid["openpose"]["clip_000000000000_keypoints.json"])
                 .replace("1.3", HUGE_INTEGER))
    refused(lambda: read_openpose([path]), path, "cannot read as JSON")
    folder = tmp_path / "rec"
    shutil.copytree(valid["recording"], folder)
    manifest = folder / "recording.toml"
    manifest.write_text(manifest.read_text().replace("seed = 3", f"seed = {HUGE_INTEGER}"))
    refused(lambda: load_recording(folder), manifest, "recording.toml: invalid TOML")
    for name, text, read in [
        ("calib.toml", POSE2SIM_CALIBRATION, read_cameras),
        ("mapping.toml", SEGMENT_MAPPING, read_segment_mapping),
        ("method.toml", valid["method"], load_method),
    ]:
        path = write(tmp_path, name, text + f"\nhuge = {HUGE_INTEGER}\n")
        refused(lambda read=read, path=path: read(path), path, "TOML")


def test_camera_image_size_beyond_a_c_int(tmp_path, valid):
    path = write(tmp_path, "rig.toml", valid["rig"].replace("width_px = 640",
                                                            f"width_px = {2**40}"))
    refused(lambda: read_cameras(path), path, r"\[camera.left\].*width_px: expected a positive "
                                              r"integer up to 2147483647")
    path = write(tmp_path, "calib.toml", POSE2SIM_CALIBRATION.replace("640.0", "1e300"))
    refused(lambda: read_cameras(path), path, r"\[cam_01\].*width_px: expected a positive")


def test_openpose_frame_numbers_that_round_to_one_time(tmp_path, valid):
    # the track's own check refused the times without naming a file
    docs = list(valid["openpose"].values())
    write(tmp_path, "clip_99999999999999999998.json", json.dumps(docs[0]))
    path = write(tmp_path, "clip_99999999999999999999.json", json.dumps(docs[2]))
    refused(lambda: read_openpose(tmp_path), path, "gives the time of "
            "clip_99999999999999999998.json")


def test_dot_output_rate_beyond_the_clock(tmp_path, valid):
    # the dropped-sample count came out negative: the rate overflowed the counter's int64
    path = write(tmp_path, "DOT_pelvis.csv",
                 valid["dot"].replace("OutputRate:,60Hz", "OutputRate:,1" + "0" * 25 + "Hz"))
    refused(lambda: read_dot_csv(path), path, r"output rate: expected a rate such as '60Hz' "
                                              r"\(at most 1e\+06 Hz")


def test_key_names_that_do_not_print(tmp_path):
    # a newline in a table's name made the message two lines
    path = write(tmp_path, "calib.toml", POSE2SIM_CALIBRATION + '\n["\\n"]\nsize = 0\n')
    refused(lambda: read_cameras(path), path, r"calib.toml \[\\n\]: key 'size'")
    path = write(tmp_path, "rig.toml", '[camera."a\\nb"]\nwidth_px = 1.5\n')
    refused(lambda: load_camera_rig(path), path, r"\[camera.a\\nb\] width_px")


def test_integers_beyond_64_bits(tmp_path, valid):
    # were accepted: a lag or an image width of 10**25
    path = write(tmp_path, "my-method.toml",
                 valid["method"].replace("lag = 10", "lag = 1" + "0" * 25))
    refused(lambda: load_method(path), path, "lag: expected a 64-bit integer")
    path = write(tmp_path, "intrinsics.toml",
                 INTRINSICS.replace("width_px = 640", "width_px = 1" + "0" * 25))
    refused(lambda: load_intrinsics(path), path, "key 'width_px': expected a positive integer "
                                                 "up to 2147483647")


def test_bvh_lengths_that_overflow(tmp_path):
    # the offsets came out inf with unit_m = 1e300, and forward kinematics with them
    path = write(tmp_path, "clip.bvh", BVH.replace("OFFSET 0.0 90.0 0.0", "OFFSET 1e308 90.0 0.0"))
    refused(lambda: read_bvh(path, unit_m=1e300), path, "a length of inf m .* expected "
                                                        "lengths within 1e\\+06 m")
    refused(lambda: read_bvh(path, unit_m=0.01), path, "a length of 1e\\+306 m")


def test_names_that_do_not_print_in_a_recording_or_mapping(tmp_path, valid):
    # a line separator in a table, file or array name broke the message's line
    folder = tmp_path / "rec"
    shutil.copytree(valid["recording"], folder)
    manifest = folder / "recording.toml"
    doc = tomllib.loads(manifest.read_text())
    manifest.write_text(tomli_w.dumps({**doc, "imu": {**doc["imu"], "\x1e": 0}}))
    refused(lambda: load_recording(folder), manifest, r"expected a \[imu.\\x1e\] table")
    head = {**doc["imu"]["head"], "file": "imu/\r.npz"}
    manifest.write_text(tomli_w.dumps({**doc, "imu": {**doc["imu"], "head": head}}))
    refused(lambda: load_recording(folder), manifest, r"imu/\\r.npz: file not found")
    manifest.write_text(tomli_w.dumps(doc))
    npz = folder / "imu" / "head.npz"
    with np.load(npz) as arrays:
        np.savez(npz, t_s=arrays["t_s"], quat_wxyz=arrays["quat_wxyz"], **{"\x1e0": np.zeros(2)})
    refused(lambda: load_recording(folder), npz, r"the file holds t_s, quat_wxyz, \\x1e0")
    path = write(tmp_path, "mapping.toml", '[imu."\\r"]\nsegment = 0\n')
    refused(lambda: read_segment_mapping(path), path, r"\[imu.\\r\]: expected segment")
