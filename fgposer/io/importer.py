"""``fgposer import``: a Recording from a lab's own files.

One IMU source (a folder of Xsens MT Manager ``.txt`` exports, a folder of Movella DOT CSV
exports, an OpenSense ``.sto`` orientation table, or a folder of CSV files with a column
mapping; see the readers in :mod:`fgposer.io`), an optional sensor-to-segment mapping, and
per camera a 2D keypoint source (an OpenPose JSON folder, or a ``fgposer detect`` output)
with the camera's calibration, become one :class:`~fgposer.recording.Recording`:

- **Segments.** Each sensor is put on the segment its mapping names: an OpenSense
  ``myIMUMappings.xml`` (``<name_in_model>`` an OpenSim frame such as ``femur_r_imu``, see
  :func:`~fgposer.io.opensense.opensim_segment`) or a TOML with ``[imu.<sensor id or file
  stem>] segment = "r_thigh"``. Without a mapping, a sensor whose id or file stem is itself a
  segment name (an OpenSense column ``pelvis_imu``, a DOT tagged ``l_shank``) goes there;
  any other sensor is an error naming it. With a mapping, sensors it does not list are left
  out (and listed in the report); a mapped sensor without a file is an error. The sensors
  are named by their segment in the recording (``r_thigh``); their vendor ids go to meta.
- **One clock.** The vendor clocks of one system are shared (an Awinda station's packet
  counter, a DOT set's synchronised SampleTimeFine), so the streams keep their relative
  times; the earliest sample becomes t = 0. A sensor whose clock reads more than half a wrap
  period away from the others started on the other side of a wrap-around and is moved by
  one period. Gaps stay gaps.
- **Cameras.** A JSON folder's frame n is at t = n / fps, fps read from a video beside the
  folder, else ``--fps``. Its clock and the IMUs' are different clocks: ``fgposer run``
  estimates the offset from a foot stamp, or takes ``--clock-offset-ms`` (here or there).
- Writing is atomic (``save_recording``): a failed import leaves nothing behind.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from fgposer.body.segments import JOINT_NAMES, canonical_segment
from fgposer.camera import Camera
from fgposer.config import printable
from fgposer.errors import FgposerError
from fgposer.estimator.heading import parse_axis
from fgposer.estimator.poses import POSES
from fgposer.io.atomic import check_target
from fgposer.io.calibration_toml import find_camera, read_cameras
from fgposer.io.dot import read_dot_csv, read_dot_folder
from fgposer.io.imu_csv import (
    DEFAULT_COLUMNS_FILE,
    load_csv_columns,
    read_imu_csv,
    read_imu_csv_folder,
)
from fgposer.io.imu_files import ImuFileError, SensorSamples
from fgposer.io.openpose import FILE_LAYOUTS, read_openpose, video_beside, video_fps
from fgposer.io.opensense import opensim_segment, read_imu_mappings, read_orientations_sto
from fgposer.io.xsens import read_xsens_folder, read_xsens_txt
from fgposer.recording import (
    ImuStream,
    KeypointTrack,
    Recording,
    Subject,
    load_recording,
    save_recording,
)
from fgposer.timing import sample_rate_hz

IMU_FORMATS = {
    "xsens": "a folder of Xsens MT Manager .txt exports (or one file)",
    "dot": "a folder of Movella DOT CSV exports (or one file)",
    "sto": "an OpenSense orientation table (.sto)",
    "totalcapture": "a TotalCapture sequence folder (S1/acting1/ with "
                    "*_Xsens_AuxFields.sensors) or one .sensors file",
    "csv": f"a folder of CSV files with a {DEFAULT_COLUMNS_FILE} column mapping (or one file)",
}
KEYPOINT_FORMATS = {
    "openpose": "a folder of OpenPose JSON files (BODY_25, BODY_25B, COCO, HALPE_26, "
                "COCO-133)",
    "fgposer": "the output folder of fgposer detect",
}
# the frame of the world an .sto's orientations are in
STO_WORLDS = ("z-up", "y-up")
_R_ZUP_FROM_YUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # +90° about x
MIN_DETECTION_RATE = 0.5  # a camera that sees the subject in fewer frames gets a warning


class ImportFilesError(FgposerError):
    """The files given to ``fgposer import`` do not fit together; the message says which."""


@dataclass(frozen=True)
class Source:
    """A ``FORMAT:PATH[@CAMERA]`` command-line value."""

    format: str
    path: Path
    camera: str | None = None


def parse_imu_source(text: str) -> Source:
    """``xsens:DIR`` -> Source; ValueError naming the formats when malformed."""
    fmt, sep, path = text.partition(":")
    if not sep or fmt not in IMU_FORMATS or not path:
        raise ImportFilesError(f"--imu {text!r}: expected FORMAT:PATH with FORMAT one of "
                           + "; ".join(f"{k} ({v})" for k, v in IMU_FORMATS.items()))
    return Source(fmt, Path(path))


def parse_keypoint_source(text: str) -> Source:
    """``openpose:DIR@CAMERA`` (or ``fgposer:DIR[@CAMERA]``) -> Source."""
    fmt, sep, rest = text.partition(":")
    if not sep or fmt not in KEYPOINT_FORMATS or not rest:
        raise ImportFilesError(f"--keypoints {text!r}: expected FORMAT:PATH@CAMERA with FORMAT one "
                           f"of " + "; ".join(f"{k} ({v})" for k, v in KEYPOINT_FORMATS.items()))
    path, at, camera = rest.rpartition("@")
    if not at:
        path, camera = rest, ""
    if not path:
        raise ImportFilesError(f"--keypoints {text!r}: no path before '@'")
    return Source(fmt, Path(path), camera or None)


# --------------------------------------------------------------------------- IMUs


def read_imu_source(source: Source, columns: str | os.PathLike | None = None,
                    trial_prefix: str | None = None, sto_world: str = "z-up"
                    ) -> dict[str, SensorSamples]:
    """Every sensor of an IMU source, keyed by its id in the files."""
    path = source.path
    if not path.exists():
        raise ImuFileError(f"{path}: not found; expected {IMU_FORMATS[source.format]}")
    if source.format == "xsens":
        if path.is_dir():
            return read_xsens_folder(path, trial_prefix)
        samples = read_xsens_txt(path)
        return {samples.sensor_id: samples}
    if source.format == "dot":
        if path.is_dir():
            return read_dot_folder(path)
        samples = read_dot_csv(path)
        return {samples.sensor_id: samples}
    if source.format == "totalcapture":
        from fgposer.io.totalcapture import read_imu_folder

        return read_imu_folder(path)
    if source.format == "sto":
        if sto_world not in STO_WORLDS:
            raise ImportFilesError(f"--sto-world {sto_world!r}: expected one of "
                               f"{', '.join(STO_WORLDS)}")
        if path.is_dir():
            raise ImuFileError(f"{path}: a folder; expected an orientation table (.sto) file")
        return read_orientations_sto(path, _R_ZUP_FROM_YUP if sto_world == "y-up" else None)
    if path.is_dir():
        return read_imu_csv_folder(path, columns)
    mapping = Path(columns) if columns is not None else path.parent / DEFAULT_COLUMNS_FILE
    samples = read_imu_csv(path, load_csv_columns(mapping))
    return {samples.sensor_id: samples}


@dataclass(frozen=True)
class SegmentMapping:
    """Sensor id (or file stem) -> fgposer segment, from a mapping file."""

    path: Path
    segments: dict[str, str]
    trial_prefix: str | None = None


def read_segment_mapping(path: str | os.PathLike) -> SegmentMapping:
    """An OpenSense mapping XML or a TOML ``[imu.<id>] segment = "..."``."""
    path = Path(path)
    if not path.is_file():
        raise ImportFilesError(f"{path}: mapping file not found")
    if path.suffix.lower() == ".xml":
        mappings = read_imu_mappings(path)
        segments = {}
        for sensor, frame in mappings.sensors.items():
            try:
                segments[sensor] = opensim_segment(frame)
            except ValueError as exc:
                raise ImportFilesError(f"{path}: sensor {sensor!r}: <name_in_model>{frame}: "
                                   f"{exc}") from None
        return SegmentMapping(path, segments, mappings.trial_prefix)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:  # TOMLDecodeError, UnicodeDecodeError, a 4300-digit integer
        raise ImportFilesError(f"{path}: not valid TOML ({exc}); expected [imu.<sensor>] tables "
                           f"with segment = \"...\", or an OpenSense .xml mapping") from None
    table = doc.get("imu")
    if not isinstance(table, dict) or not table:
        raise ImportFilesError(f"{path}: no [imu.<sensor>] tables; expected e.g. [imu.00B42279] "
                           f"segment = \"pelvis\"")
    segments = {}
    for sensor, entry in table.items():
        segment = entry.get("segment") if isinstance(entry, dict) else None
        if not isinstance(segment, str):
            raise ImportFilesError(f"{path}: [imu.{printable(sensor)}]: expected segment = "
                                   f"\"<segment>\" (e.g. \"pelvis\", \"l_thigh\", \"femur_r\")")
        try:
            segments[str(sensor)] = opensim_segment(segment)
        except ValueError as exc:
            raise ImportFilesError(f"{path}: [imu.{printable(sensor)}] segment: {exc}") from None
    unknown = sorted(set(doc) - {"imu"})
    if unknown:
        raise ImportFilesError(f"{path}: unknown top-level keys {unknown}; expected only [imu.*]")
    return SegmentMapping(path, segments, None)


def _key(name: str) -> str:
    return name.strip().lstrip("_").lower()


def _segment_of_name(name: str) -> str | None:
    from fgposer.io.totalcapture import SENSOR_SEGMENTS

    if name in SENSOR_SEGMENTS:  # TotalCapture's Xsens names (L_UpArm, ...)
        return SENSOR_SEGMENTS[name]
    try:
        return opensim_segment(name)
    except ValueError:
        return None


def assign_segments(sensors: dict[str, SensorSamples], mapping: SegmentMapping | None
                    ) -> tuple[dict[str, tuple[str, SensorSamples]], list[str]]:
    """(recording sensor name -> (segment, samples), ids left out) per the module doc."""
    chosen: dict[str, tuple[str, SensorSamples]] = {}
    left_out: list[str] = []
    if mapping is not None:
        by_key = {_key(k): v for k, v in mapping.segments.items()}
        found = set()
        for sensor_id, samples in sensors.items():
            for name in (sensor_id, samples.path.stem):
                if _key(name) in by_key:
                    chosen[sensor_id] = (by_key[_key(name)], samples)
                    found.add(_key(name))
                    break
            else:
                left_out.append(sensor_id)
        missing = [k for k in mapping.segments if _key(k) not in found]
        if missing:
            raise ImportFilesError(
                f"{mapping.path}: no file for sensor(s) {', '.join(missing)}; the files have "
                f"{', '.join(sorted(sensors))}")
    else:
        unnamed = []
        for sensor_id, samples in sensors.items():
            segment = _segment_of_name(sensor_id) or _segment_of_name(samples.path.stem)
            if segment is None:
                unnamed.append(sensor_id)
            else:
                chosen[sensor_id] = (segment, samples)
        if unnamed:
            raise ImportFilesError(
                f"sensor(s) {', '.join(unnamed)} ({next(iter(sensors.values())).path.parent}): "
                f"no segment; pass --imu-mapping FILE (an OpenSense myIMUMappings.xml, or a "
                f"TOML with [imu.<id>] segment = \"...\"), or name the files after segments")
    if not chosen:
        raise ImportFilesError("no sensor is on a segment: the mapping lists none of the files' "
                           f"sensors ({', '.join(sorted(sensors))})")
    out: dict[str, tuple[str, SensorSamples]] = {}
    order = sorted(chosen, key=lambda k: JOINT_NAMES.index(canonical_segment(chosen[k][0])))
    for sensor_id in order:
        segment, samples = chosen[sensor_id]
        name = re.sub(r"[^A-Za-z0-9_-]", "_", segment)
        if name in out:
            raise ImportFilesError(f"sensors {out[name][1].sensor_id} and {sensor_id} are both on "
                               f"segment {segment!r}; expected one sensor per segment")
        out[name] = (segment, samples)
    joints = {}
    for name, (segment, _) in out.items():
        joint = canonical_segment(segment)
        if joint in joints:
            raise ImportFilesError(f"sensors {joints[joint]!r} and {name!r} are on the same bone "
                               f"({joint}); expected one sensor per segment")
        joints[joint] = name
    return out, left_out


def common_clock(streams: dict[str, SensorSamples]) -> tuple[dict[str, np.ndarray], float]:
    """Each stream's times on one clock starting at 0 at the earliest sample, and the vendor
    time (s) that became 0 (module doc: clocks of one system are shared; wraps undone)."""
    names = list(streams)
    starts = {}
    ref = float(streams[names[0]].t_s[0])
    for name in names:
        s = streams[name]
        t0 = float(s.t_s[0])
        if s.clock_wrap_s:
            wrap = float(s.clock_wrap_s)
            t0 -= wrap * round((t0 - ref) / wrap)
        starts[name] = t0 - float(s.t_s[0])
    t = {name: np.asarray(streams[name].t_s, dtype=float) + starts[name] for name in names}
    zero = min(float(v[0]) for v in t.values())
    return {name: v - zero for name, v in t.items()}, zero


# --------------------------------------------------------------------------- cameras


@dataclass(frozen=True)
class CameraImport:
    camera: Camera
    track: KeypointTrack
    source: str
    fps: float
    fps_source: str
    warnings: tuple[str, ...] = ()


def _renamed(camera: Camera, name: str) -> Camera:
    return Camera.from_dict({**camera.to_dict(), "name": name}, f"camera {name}")


def _detection_rate(track: KeypointTrack) -> float:
    return float((track.conf > 0).any(axis=1).mean()) if len(track.t_s) else 0.0


def read_keypoint_source(source: Source, cameras: dict[str, Camera] | None,
                         calibration: Path | None, fps: float | None,
                         layout: str | None) -> CameraImport:
    """One camera's track and calibrated camera."""
    path = source.path
    warnings: list[str] = []
    if source.format == "fgposer":
        root = path / "recording" if (path / "recording" / "recording.toml").is_file() \
            else path
        if not (root / "recording.toml").is_file():
            raise ImportFilesError(f"{path}: no recording.toml here or in {path}/recording; "
                               f"expected the output folder of fgposer detect")
        rec = load_recording(root)
        if len(rec.keypoints) != 1:
            raise ImportFilesError(f"{root}: {len(rec.keypoints)} keypoint tracks; expected the "
                               f"one of a fgposer detect output")
        own_name, track = next(iter(rec.keypoints.items()))
        if cameras is not None:
            camera = find_camera(cameras, source.camera or own_name, str(calibration))
        else:
            camera = rec.cameras[own_name]
            if source.camera and source.camera != own_name:
                camera = _renamed(camera, source.camera)
            if not rec.meta.get("camera_calibrated", False):
                warnings.append(f"camera {camera.name}: uncalibrated (fgposer detect ran "
                                f"without --calibration); pass --calibration for 3D use")
        rate = sample_rate_hz(track.t_s, fallback=0.0)
        return CameraImport(camera, track, f"fgposer detect output {root}", rate,
                            "the video's frame times", tuple(warnings))

    if cameras is None:
        raise ImportFilesError(f"--keypoints {source.format}:{path}: needs --calibration (the "
                           f"camera's intrinsics and pose) to be used in 3D")
    if not source.camera:
        if len(cameras) != 1:
            raise ImportFilesError(f"--keypoints {source.format}:{path}: name the camera after "
                               f"'@' (the calibration has {', '.join(cameras)})")
        camera = next(iter(cameras.values()))
    else:
        camera = find_camera(cameras, source.camera, str(calibration))
    if not path.is_dir():
        raise ImportFilesError(f"{path}: not a folder; expected OpenPose JSON files")
    try:
        video = video_beside(path)
    except FgposerError:
        if fps is None:
            raise
        video = None  # with --fps, a video is only shown on the timeline: not needed
    if fps is not None:
        rate, rate_source = float(fps), "--fps"
    else:
        if video is None:
            raise ImportFilesError(f"{path}: no video beside the JSON folder to read the frame "
                               f"rate from; pass --fps F")
        rate, rate_source = video_fps(video), f"video {video.name}"
    track = read_openpose(path, layout=layout, fps=rate)
    if video is not None:  # the timeline shows it under the detections (frame n at n / fps)
        track = replace(track, video=str(video.resolve()), video_offset_s=0.0)
    w, h = camera.width_px, camera.height_px
    seen = track.uv_px[np.isfinite(track.uv_px[..., 0])]
    if len(seen) and ((seen[:, 0] > 1.5 * w).mean() > 0.05
                      or (seen[:, 1] > 1.5 * h).mean() > 0.05):
        warnings.append(f"camera {camera.name}: many keypoints lie outside its "
                            f"{w}x{h} px image: is this the right camera for {path}?")
    return CameraImport(camera, track, f"OpenPose JSON {path}", rate, rate_source,
                        tuple(warnings))


# --------------------------------------------------------------------------- the import


@dataclass
class ImportReport:
    """What an import found, for the user to check (``fgposer import`` prints it)."""

    output: Path
    sensors: list[dict] = field(default_factory=list)
    left_out: list[str] = field(default_factory=list)
    cameras: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def import_recording(
    output: str | os.PathLike,
    height_m: float,
    imu: str | Source,
    mapping: str | os.PathLike | None = None,
    keypoints: list[str | Source] = (),
    calibration: str | os.PathLike | None = None,
    fps: float | None = None,
    *,
    columns: str | os.PathLike | None = None,
    openpose_layout: str | None = None,
    sto_world: str = "z-up",
    pose: str | None = None,
    heading_axis: str | None = None,
    reference: str | None = None,
    clock_offset_ms: float | None = None,
    weight_kg: float | None = None,
    name: str | None = None,
    overwrite: bool = False,
) -> tuple[Recording, ImportReport]:
    """Read the files, build the Recording, write it to ``output`` (atomically).

    ``pose``, ``heading_axis``, ``reference`` and ``clock_offset_ms`` go to the recording's
    meta, where ``fgposer run`` reads them (``calibration_pose``, ``reference_heading_axis``,
    ``sensor_reference``, ``given_clock_offset_ms``); ``run``'s own flags override them.
    """
    imu = imu if isinstance(imu, Source) else parse_imu_source(imu)
    sources = [k if isinstance(k, Source) else parse_keypoint_source(k) for k in keypoints]
    if not (isinstance(height_m, (int, float)) and 0.5 <= height_m <= 2.5):
        raise ImportFilesError(f"--height {height_m!r}: expected the subject's height in metres "
                           f"(0.5-2.5)")
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ImportFilesError(f"--fps {fps!r}: expected a positive frame rate in Hz")
    if pose is not None and pose not in (*POSES, "auto"):
        raise ImportFilesError(f"--pose {pose!r}: expected auto or one of {', '.join(POSES)}")
    if heading_axis is not None:
        parse_axis(heading_axis)
    if openpose_layout is not None and openpose_layout not in FILE_LAYOUTS:
        raise ImportFilesError(f"--openpose-layout {openpose_layout!r}: expected one of "
                           f"{', '.join(FILE_LAYOUTS)}")
    output = Path(output)
    check_target(output, "recording.toml", "a recording", overwrite)  # before any work
    report = ImportReport(output)

    seg_map = read_segment_mapping(mapping) if mapping is not None else None
    samples = read_imu_source(imu, columns, seg_map.trial_prefix if seg_map else None,
                              sto_world)
    placed, report.left_out = assign_segments(samples, seg_map)
    t, zero = common_clock({n: s for n, (_, s) in placed.items()})
    imus = {}
    meta: dict = {"source": f"fgposer import {imu.format}", "imu_source": str(imu.path),
                  "imu_clock_zero_s": zero}
    for sensor, (segment, s) in placed.items():
        imus[sensor] = ImuStream(segment=segment, t_s=t[sensor], quat_wxyz=s.quat_wxyz,
                                 acc_m_s2=s.acc_m_s2)
        meta[f"sensor_id_{sensor}"] = s.sensor_id
        report.sensors.append({
            "name": sensor, "id": s.sensor_id, "file": s.path.name, "segment": segment,
            "rate_hz": s.rate_hz, "samples": len(s.t_s), "start_s": float(t[sensor][0]),
            "duration_s": s.duration_s, "dropped": s.dropped_samples,
            "accelerometer": s.acc_m_s2 is not None, "notes": list(s.notes)})
        dt = np.diff(t[sensor])
        if s.dropped_samples > 0.01 * len(s.t_s):
            report.warnings.append(f"sensor {sensor} ({s.sensor_id}): {s.dropped_samples} "
                                   f"samples dropped ({100 * s.dropped_samples / len(s.t_s):.1f}"
                                   f"%); frames in the gaps have no reading from it")
        if len(dt) and dt.max() > 1.0:
            report.warnings.append(f"sensor {sensor}: a gap of {dt.max():.1f} s in its samples")
    if seg_map is not None:
        meta["imu_mapping"] = str(seg_map.path)
    ends = [float(v[-1]) for v in t.values()]
    if max(ends) - min(ends) > 1.0:
        report.warnings.append(f"the sensors' recordings end {max(ends) - min(ends):.1f} s "
                               f"apart; frames after {min(ends):.1f} s miss some sensors")

    cameras = read_cameras(calibration) if calibration is not None else None
    if cameras is not None:
        meta["camera_calibration"] = str(calibration)
    rec_cameras: dict[str, Camera] = {}
    tracks: dict[str, KeypointTrack] = {}
    for src in sources:
        got = read_keypoint_source(src, cameras, Path(calibration) if calibration else None,
                                   fps, openpose_layout)
        key = re.sub(r"[^A-Za-z0-9_-]", "_", got.camera.name)
        camera = got.camera if key == got.camera.name else _renamed(got.camera, key)
        if key in tracks:
            raise ImportFilesError(f"camera {key!r} is given twice in --keypoints; expected one "
                               f"source per camera")
        rec_cameras[key], tracks[key] = camera, got.track
        meta[f"keypoints_source_{key}"] = got.source
        rate = _detection_rate(got.track)
        report.cameras.append({
            "name": key, "source": got.source, "layout": got.track.layout,
            "frames": len(got.track.t_s), "fps": got.fps, "fps_source": got.fps_source,
            "duration_s": float(got.track.t_s[-1] - got.track.t_s[0]) if len(got.track.t_s)
            else 0.0, "detection_rate": rate,
            "keypoints_detected": float((got.track.conf > 0).mean())})
        report.warnings += got.warnings
        if rate < MIN_DETECTION_RATE:
            report.warnings.append(f"camera {key}: the subject is found in only "
                                   f"{100 * rate:.0f}% of frames")
    if cameras is not None and not sources:
        report.warnings.append("--calibration given without --keypoints: no camera is used")
    if tracks and clock_offset_ms is None:
        report.warnings.append(
            "the camera and the IMUs have separate clocks: fgposer run will look for a foot "
            "stamp after the hold to sync them; without one, pass --clock-offset-ms")

    for key, value in (("calibration_pose", pose), ("reference_heading_axis", heading_axis),
                       ("sensor_reference", reference),
                       ("given_clock_offset_ms", clock_offset_ms)):
        if value is not None:
            meta[key] = value
    if reference is not None and reference not in imus:
        raise ImportFilesError(f"--reference {reference!r}: no such sensor; the sensors are "
                           f"{', '.join(imus)}")
    subject = Subject(height_m=float(height_m), weight_kg=weight_kg)
    rec_name = name or (imu.path.stem if imu.path.suffix else imu.path.name) or "import"
    rec = Recording(name=rec_name, subject=subject, imus=imus, cameras=rec_cameras,
                    keypoints=tracks, meta=meta)
    save_recording(rec, output, overwrite=overwrite)
    return rec, report


__all__ = ["IMU_FORMATS", "KEYPOINT_FORMATS", "ImportReport", "SegmentMapping", "Source",
           "assign_segments", "common_clock", "import_recording", "parse_imu_source",
           "parse_keypoint_source", "read_imu_source", "read_keypoint_source",
           "read_segment_mapping", "ImportFilesError"]
