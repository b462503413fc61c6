"""The raw log of a live session: everything that came in, written as it arrives.

``fgposer live ... --log FILE.jsonl`` appends one JSON line per sample as it is received,
before it is estimated, so a take survives a crash or a ``kill -9`` up to its last whole
line. ``fgposer import --live-log FILE.jsonl -o REC`` turns it into a Recording, to be run
again offline (``fgposer run REC``: the smoothed result, other methods, other settings).

The format (docs/live.md, "Raw log"):

- line 1, ``{"v": 1, "type": "setup", ...}``: the setup: ``name``, ``subject``
  (``height_m``, ``weight_kg``), ``sensors`` (name -> segment), ``cameras`` (name -> the
  camera's ``Camera.to_dict()``), ``layouts`` (camera -> keypoint layout), ``meta``, and
  ``started`` (UTC, ISO 8601);
- every other line: an ``imu`` or ``keypoints`` message of the UDP schema
  (``fgposer.live.udp``), with an extra ``arrival_s`` (when it came in, perf_counter clock,
  s, for looking at the latencies afterwards).

Reading it back, samples out of order (as the live estimator drops them) are dropped and
counted, and a last line cut off mid-write is left out with a warning. Anything else
malformed is an error naming the file, the line and the field.
"""

from __future__ import annotations

import json
import os
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from fgposer.camera import Camera
from fgposer.errors import FgposerError, MissingFileError, OutputExistsError
from fgposer.live.udp import MessageError, imu_message, keypoints_message, validate_message
from fgposer.recording import ImuStream, KeypointTrack, Recording, Subject

SCHEMA_VERSION = 1


class RawLog:
    """Append-only JSON lines (module docstring); each line goes to the OS as it is written.

    Args:
        path: the log file; it must not exist (a log is never mixed with an earlier one's)
            unless ``overwrite``.
        online: the estimator the samples go to (its subject, sensors, cameras, layouts
            and meta are the setup line).
        name: the take's name.
    """

    def __init__(self, path: str | os.PathLike, online, name: str = "live", *,
                 overwrite: bool = False):
        self.path = Path(path)
        if self.path.is_dir():
            raise FgposerError(f"--log {self.path}: is a folder; expected a file to write")
        if self.path.exists() and not overwrite:
            raise OutputExistsError(f"--log {self.path}: exists; a raw log is never appended "
                                    f"to an earlier one (remove it or pass --overwrite)")
        self._layouts = dict(online.layouts)
        try:
            self._fh = self.path.open("w", buffering=1, encoding="utf-8")
        except OSError as err:
            raise FgposerError(f"--log {self.path}: cannot write it ({err.strerror})") from None
        self.lines = 0
        self.skipped = 0  # samples the schema refuses (a non-finite number, a bad quaternion)
        self._write({
            "v": SCHEMA_VERSION, "type": "setup", "name": name,
            "subject": {"height_m": online.subject.height_m,
                        "weight_kg": online.subject.weight_kg},
            "sensors": online.sensors,
            "cameras": {c: online.cameras[c].to_dict() for c in self._layouts},
            "layouts": self._layouts, "meta": dict(online.meta),
            "started": datetime.now(UTC).isoformat(timespec="seconds")})

    def _write(self, obj: dict) -> None:
        self._fh.write(json.dumps(obj, separators=(",", ":"), allow_nan=False) + "\n")
        self.lines += 1

    def sample(self, sample) -> None:
        """Append one ``fgposer.live.sources.Sample``."""
        try:  # the schema's own builders: never a line the reader would refuse
            if sample.kind == "imu":
                msg = imu_message(sample.name, sample.t_s, sample.a, sample.b)
            else:
                msg = keypoints_message(sample.name, sample.t_s, sample.a, sample.b,
                                        self._layouts.get(sample.name, "coco17"))
            if sample.arrival_s is not None:
                msg["arrival_s"] = float(sample.arrival_s)
            self._write(msg)
        except ValueError:  # a NaN, an infinity, or what the schema refuses
            self.skipped += 1

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> RawLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _fail(path: Path, line: int, message: str):
    raise FgposerError(f"{path}:{line}: {message}")


def read_raw_log(path: str | os.PathLike) -> tuple[Recording, dict]:
    """The Recording in a raw log, and a report: ``samples``, ``dropped_late`` (out of order),
    ``cut_off`` (1 when the last line was cut mid-write), per-stream sample counts."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"--live-log {path}: no such file")
    with path.open(encoding="utf-8") as fh:
        lines = fh.read().split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    if not lines:
        raise FgposerError(f"{path}: empty; expected a setup line, then samples")
    report = {"samples": 0, "dropped_late": 0, "cut_off": 0}
    try:
        setup = json.loads(lines[0])
    except json.JSONDecodeError as err:
        _fail(path, 1, f"not JSON ({err.msg}); expected the setup line of a raw log")
    if not isinstance(setup, dict) or setup.get("type") != "setup":
        _fail(path, 1, "expected the setup line ({\"type\": \"setup\", ...}) of an fgposer "
                       "raw log")
    if setup.get("v") != SCHEMA_VERSION:
        _fail(path, 1, f"field 'v': expected {SCHEMA_VERSION}, got {setup.get('v')!r}")
    try:
        subject = Subject(**setup["subject"])
        sensors = dict(setup["sensors"])
        layouts = dict(setup.get("layouts", {}))
        cameras = {c: Camera.from_dict(d, where=f"{path}:1 cameras[{c!r}]")
                   for c, d in setup.get("cameras", {}).items()}
        meta = dict(setup.get("meta", {}))
        name = str(setup.get("name", path.stem))
    except KeyError as err:
        _fail(path, 1, f"setup: missing field {err.args[0]!r}")
    except (TypeError, ValueError) as err:
        _fail(path, 1, f"setup: {err}")
    imu = {s: ([], [], []) for s in sensors}
    kp = {c: ([], [], []) for c in layouts}
    for n, text in enumerate(lines[1:], start=2):
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as err:
            if n == len(lines):  # the last line, cut off by a kill mid-write
                report["cut_off"] = 1
                break
            _fail(path, n, f"not JSON ({err.msg})")
        if isinstance(obj, dict):
            obj = {k: v for k, v in obj.items() if k != "arrival_s"}
        try:
            msg = validate_message(obj)
        except MessageError as err:
            _fail(path, n, str(err))
        if msg["type"] == "imu":
            stream = imu.get(msg["sensor"])
            if stream is None:
                _fail(path, n, f"sensor {msg['sensor']!r} is not in the setup's sensors "
                               f"({', '.join(sensors)})")
            row = (msg["quat_wxyz"], msg["acc_m_s2"])
        elif msg["type"] == "keypoints":
            stream = kp.get(msg["camera"])
            if stream is None:
                _fail(path, n, f"camera {msg['camera']!r} is not in the setup's cameras "
                               f"({', '.join(layouts) or 'none'})")
            row = ([p if p is not None else [np.nan, np.nan] for p in msg["uv_px"]],
                   msg["conf"])
        else:
            _fail(path, n, f"field 'type': expected imu or keypoints, got {msg['type']!r}")
        t, a, b = stream
        if t and msg["t_s"] <= t[-1]:
            report["dropped_late"] += 1
            continue
        t.append(msg["t_s"])
        a.append(row[0])
        b.append(row[1])
        report["samples"] += 1
    imus = {}
    for sensor, (t, q, acc) in imu.items():
        if len(t) < 2:
            raise FgposerError(f"{path}: sensor {sensor!r} has {len(t)} sample(s); a "
                               f"recording needs at least 2 per sensor")
        has_acc = [a is not None for a in acc]
        if any(has_acc) and not all(has_acc):
            raise FgposerError(f"{path}: sensor {sensor!r} sends an accelerometer in some "
                               f"samples and not in others")
        imus[sensor] = ImuStream(sensors[sensor], np.array(t), np.array(q),
                                 np.array(acc, float) if all(has_acc) else None)
        report[f"imu.{sensor}"] = len(t)
    keypoints = {}
    from fgposer.body.keypoints import LAYOUTS

    for camera, (t, uv, conf) in kp.items():
        if not t:
            continue
        layout = LAYOUTS[layouts[camera]]
        keypoints[camera] = KeypointTrack(layout.name, layout.names, np.array(t),
                                          np.array(uv, float), np.array(conf, float))
        report[f"keypoints.{camera}"] = len(t)
    rec = Recording(name, subject, imus, {c: cameras[c] for c in keypoints}, keypoints,
                    meta=meta)
    return rec, report


__all__ = ["RawLog", "read_raw_log"]
