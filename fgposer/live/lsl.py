"""Lab Streaming Layer (LSL) IMU input: :class:`LslImuSource` reads IMU streams into
:class:`~fgposer.live.sources.Sample` s for the streaming estimator; :class:`LslImuOutlet`
publishes samples the way it reads them (what a sensor bridge should send; the tests use it).

Command::

    fgposer live --lsl --camera 0 --setup REC          # streams named <sensor>
    fgposer live --lsl imu_ --camera 0 --setup REC     # streams named imu_<sensor>

Every sensor of the setup must be found, within the resolve timeout, in a stream of one of
two layouts (the layouts can be mixed; a sensor in two streams is an error):

1. One stream per sensor, named ``PREFIX + sensor``, with 4 channels ``qw qx qy qz``
   (orientation only) or 7 channels ``qw qx qy qz ax ay az``. Channel labels (the
   ``<channels><channel><label>`` elements of the stream's description) may be left out:
   the channels are then in that order. If given, they must name those channels, in any
   order, case-insensitive; ``w``, ``q_w``, ``quat_w``, ``a_x`` and ``acc_x`` are read too.
2. One stream, named ``PREFIX`` + anything, carrying several sensors sampled together:
   channels labelled ``<sensor>_qw <sensor>_qx <sensor>_qy <sensor>_qz`` and optionally
   ``<sensor>_ax <sensor>_ay <sensor>_az``, in any order (the same variants of the
   suffixes are read). Channels of other sensors, and channels these labels do not name,
   are ignored. A bridge whose sensors are sampled at different times publishes layout 1.

Channels are float32 or double64. ``q`` is the quaternion (w, x, y, z) of
R_imuworld_sensor, ``a`` the specific force in the sensor frame, m/s², gravity included
(as ``quat_wxyz`` and ``acc_m_s2`` of ``fgposer.live.udp``); NaN in all of ``ax ay az``
means no acceleration in that sample. A quaternion whose norm is within 0.01 of 1 is
normalised; one that is not finite, or further from unit norm, is dropped and counted in
``counts["rejected"]``, as is an acceleration with some but not all channels finite.

Clock: inlets are opened with ``proc_clocksync | proc_dejitter``. liblsl maps each
timestamp (the sender's ``pylsl.local_clock()`` at the time the sample was measured) onto
this machine's ``pylsl.local_clock()``, which on Linux is CLOCK_MONOTONIC, the clock of
``time.perf_counter()`` and of the camera frames: a sample's ``t_s`` is on that clock, in
seconds. For a stream with a nominal rate liblsl also smooths the timestamps, assuming
that rate; a sensor that can drop samples is better published with an irregular rate (0).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fgposer.errors import FgposerError
from fgposer.live.sources import Sample
from fgposer.live.udp import QUAT_NORM_TOLERANCE

# channel label (lower case, without a sensor) -> ("q", index in wxyz) or ("a", index in xyz)
_CHANNELS: dict[str, tuple[str, int]] = {
    **{alias: ("q", i) for i, c in enumerate("wxyz")
       for alias in (f"q{c}", f"q_{c}", f"quat_{c}", c)},
    **{alias: ("a", i) for i, c in enumerate("xyz")
       for alias in (f"a{c}", f"a_{c}", f"acc_{c}")},
}
_LONGEST_FIRST = sorted(_CHANNELS, key=len, reverse=True)  # "acc_x" before "x"
_CHANNEL_NAMES = {("q", i): f"q{c}" for i, c in enumerate("wxyz")} | {
    ("a", i): f"a{c}" for i, c in enumerate("xyz")}
_EXPECTED = "4 channels qw qx qy qz, or 7 channels qw qx qy qz ax ay az"
_RESOLVE_POLL_S = 0.01
_MIN_WAIT_S = 2.0  # for a stream's description, connection and first clock offset (~0.7 s)
_CHUNK = 1024  # samples per pull
_SHOWN_STREAMS = 20  # in the error listing the streams seen


def _import_pylsl() -> Any:
    try:
        import pylsl
    except ImportError as err:
        raise FgposerError("--lsl: needs pylsl (pip install 'fgposer[lsl]')") from err
    return pylsl


@dataclass(frozen=True)
class _Route:
    """Where one sensor is in a stream's samples: the columns of qw qx qy qz, and of ax ay
    az (None: no acceleration channels)."""

    sensor: str
    quat_cols: tuple[int, ...]
    acc_cols: tuple[int, ...] | None


def _route(sensor: str, keyed: Sequence[tuple[tuple[str, int], int]]) -> _Route | str:
    """The route of ``sensor`` from (channel, column) pairs, or what is wrong with them."""
    cols: dict[tuple[str, int], int] = {}
    for key, col in keyed:
        if key in cols:
            return f"two channels for {_CHANNEL_NAMES[key]}"
        cols[key] = col
    quat = [cols.get(("q", i)) for i in range(4)]
    acc = [cols.get(("a", i)) for i in range(3)]
    if None in quat:
        return "no channel for " + " ".join(
            _CHANNEL_NAMES["q", i] for i in range(4) if quat[i] is None)
    if all(c is None for c in acc):
        return _Route(sensor, tuple(quat), None)
    if None in acc:
        return "no channel for " + " ".join(
            _CHANNEL_NAMES["a", i] for i in range(3) if acc[i] is None)
    return _Route(sensor, tuple(quat), tuple(acc))


def _labels(info: Any) -> list[str]:
    """The channel labels in a stream's full description, "" for a channel without one;
    empty when the description lists no channels."""
    labels = []
    channel = info.desc().child("channels").child("channel")
    while not channel.empty():
        labels.append(channel.child_value("label").strip())
        channel = channel.next_sibling("channel")
    return labels


def _by_sensor(labels: Sequence[str]) -> dict[str, list[tuple[tuple[str, int], int]]]:
    """Layout 2: the (channel, column) pairs of every sensor named in ``<sensor>_<channel>``
    labels."""
    out: dict[str, list[tuple[tuple[str, int], int]]] = {}
    for col, label in enumerate(labels):
        low = label.lower()
        if low in _CHANNELS:  # a channel without a sensor ("quat_w", "acc_x"): layout 1
            continue
        for alias in _LONGEST_FIRST:
            if low.endswith("_" + alias) and len(label) > len(alias) + 1:
                out.setdefault(label[:-len(alias) - 1], []).append((_CHANNELS[alias], col))
                break
    return out


def _describe(info: Any, sensors: Sequence[str] = ()) -> str:
    text = f"'{info.name()}' ({info.type() or 'no type'}, {info.channel_count()} ch"
    return text + (f": sensors {' '.join(sensors)})" if sensors else ")")


class LslImuSource:
    """IMU samples from LSL inlets (the layouts and the clock: the module docstring).

    ``sensors`` must all be found within ``resolve_timeout_s`` among the streams whose name
    starts with ``stream_prefix`` (and whose type is ``stream_type``, case-insensitive, if
    given), else :class:`FgposerError` names the missing sensors and the streams seen; a
    stream named for a sensor whose channels do not fit is an error too. The constructor
    then connects to the streams and waits for their first clock offsets (about 0.7 s,
    for all streams at once; at most ``max(resolve_timeout_s, 2)`` s).

    :meth:`poll` never waits: it returns the samples queued, as
    :class:`~fgposer.live.sources.Sample` ("imu", sensor, ``t_s`` on this machine's
    ``pylsl.local_clock()``, quat_wxyz (4,), acc_m_s2 (3,) or None, ``arrival_s`` on
    ``time.perf_counter()``), sorted by ``t_s``; ``counts`` has "received", "rejected"
    and "lost" (streams), ``last_error`` the last reason for a rejection or a loss.
    ``done`` stays False: an LSL stream goes idle, it does not end (liblsl reconnects to a
    sender that restarts with the same source_id). ``streams`` maps each sensor to the
    name of the stream it comes from.
    """

    def __init__(self, sensors: Sequence[str], *, stream_prefix: str = "",
                 resolve_timeout_s: float = 5.0, stream_type: str | None = None):
        pylsl = _import_pylsl()
        self._pylsl = pylsl
        self.sensors = list(sensors)
        if not self.sensors or len(set(self.sensors)) != len(self.sensors):
            raise FgposerError(f"LslImuSource: expected distinct sensor names, got "
                               f"{self.sensors}")
        self.stream_prefix = stream_prefix
        self.stream_type = stream_type
        self.counts = {"received": 0, "rejected": 0, "lost": 0}
        self.last_error = ""
        self.done = False
        self.streams: dict[str, str] = {}
        self._inlets: list[tuple[Any, list[_Route]]] = []
        try:
            self._resolve(float(resolve_timeout_s))
            self._connect(max(float(resolve_timeout_s), _MIN_WAIT_S))
        except BaseException:
            self.close()
            raise

    def _resolve(self, timeout_s: float) -> None:
        """Examine the streams as they appear until every sensor has one, or time is up."""
        deadline = time.monotonic() + timeout_s
        resolver = self._pylsl.ContinuousResolver()
        seen: dict[str, str] = {}  # uid -> description
        while True:
            for info in resolver.results():
                if info.uid() not in seen:
                    seen[info.uid()] = self._examine(info, deadline)
            missing = [s for s in self.sensors if s not in self.streams]
            if not missing:
                return
            if time.monotonic() >= deadline:
                break
            time.sleep(_RESOLVE_POLL_S)
        shown = sorted(seen.values())
        listing = ", ".join(shown[:_SHOWN_STREAMS]) + (
            f" and {len(shown) - _SHOWN_STREAMS} more" if len(shown) > _SHOWN_STREAMS else "")
        p = self.stream_prefix
        kind = "" if self.stream_type is None else f" of type {self.stream_type}"
        raise FgposerError(
            f"LSL: no stream for sensor(s) {' '.join(missing)} within {timeout_s:g} s; "
            f"expected streams{kind} named '{p}<sensor>' ({_EXPECTED}), or a stream named "
            f"'{p}...' with channels labelled <sensor>_qw <sensor>_qx <sensor>_qy "
            f"<sensor>_qz; streams seen: {listing or 'none'}")

    def _examine(self, info: Any, deadline: float) -> str:
        """Take the sensors that a resolved stream carries (opening its inlet); returns the
        stream's description for the error listing the streams seen."""
        pylsl = self._pylsl
        name = info.name()
        named = name[len(self.stream_prefix):] if name.startswith(self.stream_prefix) else None
        if named not in self.sensors:
            named = None
        floats = info.channel_format() in (pylsl.cf_float32, pylsl.cf_double64)
        if self.stream_type is not None and info.type().lower() != self.stream_type.lower():
            return _describe(info)
        if named is None and (not name.startswith(self.stream_prefix) or not floats
                              or info.channel_count() < 4):
            return _describe(info)
        if not floats:
            raise FgposerError(f"LSL stream {_describe(info)}: channels are not float32 or "
                               f"double64 numbers; expected {_EXPECTED}")
        # the full description answers the dejitter's question for the stream's rate, on
        # the first sample, without waiting for a sender that may be gone by then
        inlet = pylsl.StreamInlet(info, processing_flags=pylsl.proc_clocksync
                                  | pylsl.proc_dejitter, as_numpy=True)
        try:
            full = inlet.info(timeout=max(deadline - time.monotonic(), _MIN_WAIT_S))
        except (pylsl.util.TimeoutError, pylsl.util.LostError):
            return _describe(info) + " (no description)"
        labels = _labels(full)[:info.channel_count()]
        groups = _by_sensor(labels)
        routes = []
        if named is not None and all(label.lower() in _CHANNELS for label in labels if label):
            routes.append(self._named_route(info, named, labels))
        else:
            for sensor, keyed in groups.items():
                if sensor not in self.sensors:
                    continue
                route = _route(sensor, keyed)
                if isinstance(route, str):
                    raise FgposerError(f"LSL stream {_describe(info)}: sensor {sensor}: "
                                       f"{route}")
                routes.append(route)
            if named is not None and not any(r.sensor == named for r in routes):
                raise FgposerError(f"LSL stream {_describe(info)}: channel labels "
                                   f"{' '.join(labels)}; expected {_EXPECTED}")
        for route in routes:
            if route.sensor in self.streams:
                raise FgposerError(
                    f"LSL: sensor {route.sensor} is in two streams, "
                    f"'{self.streams[route.sensor]}' and {_describe(info)} on "
                    f"{info.hostname()}; stop one, or pick one with a stream prefix")
            self.streams[route.sensor] = name
        if routes:
            self._inlets.append((inlet, routes))
        return _describe(info, sorted(s for s, keyed in groups.items()
                                      if isinstance(_route(s, keyed), _Route)))

    @staticmethod
    def _named_route(info: Any, sensor: str, labels: Sequence[str]) -> _Route:
        """Layout 1: the stream ``prefix + sensor``, its labels (if any) plain channel names."""
        n = info.channel_count()
        route: _Route | str
        if n not in (4, 7):
            route = f"{n} channels"
        elif not any(labels):
            route = _Route(sensor, (0, 1, 2, 3), (4, 5, 6) if n == 7 else None)
        elif len(labels) != n or not all(labels):
            route = f"{sum(map(bool, labels))} channel labels for {n} channels"
        else:
            route = _route(sensor, [(_CHANNELS[label.lower()], col)
                                    for col, label in enumerate(labels)])
        if isinstance(route, str):
            shown = f" (labels {' '.join(labels)})" if any(labels) else ""
            raise FgposerError(f"LSL stream {_describe(info)}{shown}: {route}; expected "
                               f"{_EXPECTED}")
        return route

    def _connect(self, timeout_s: float) -> None:
        """Subscribe to the streams and wait for their first clock offsets, so that poll
        never waits for one."""
        timeout_error = self._pylsl.util.TimeoutError
        for inlet, _ in self._inlets:
            try:  # starts the clock offset estimation of every stream at once
                inlet.time_correction(timeout=0.0)
            except timeout_error:
                pass
        deadline = time.monotonic() + timeout_s
        for inlet, routes in self._inlets:
            name = self.streams[routes[0].sensor]
            try:
                inlet.open_stream(timeout=max(deadline - time.monotonic(), 0.0))
                inlet.time_correction(timeout=max(deadline - time.monotonic(), 0.0))
            except (timeout_error, self._pylsl.util.LostError) as err:
                raise FgposerError(f"LSL stream '{name}': no connection and clock offset "
                                   f"within {timeout_s:g} s ({err})") from err

    def poll(self) -> list[Sample]:
        """The samples queued in every inlet, sorted by ``t_s``; never waits. A stream
        that is lost (its sender stopped, and it has no source_id to be found again by) is
        dropped and counted in ``counts["lost"]``."""
        arrival_s = time.perf_counter()
        out: list[Sample] = []
        for inlet, routes in list(self._inlets):
            while True:
                try:
                    data, stamps = inlet.pull_chunk(timeout=0.0, max_samples=_CHUNK)
                except self._pylsl.util.LostError:
                    name = self.streams[routes[0].sensor]
                    self.counts["lost"] += 1
                    self.last_error = (f"stream '{name}' lost (its sender stopped; a sender "
                                       f"with a source_id is reconnected to instead)")
                    self._inlets.remove((inlet, routes))
                    break
                if len(stamps):
                    values = np.asarray(data, dtype=float)
                    for route in routes:
                        out.extend(self._samples(route, values, stamps, arrival_s))
                if len(stamps) < _CHUNK:
                    break
        out.sort(key=lambda s: s.t_s)
        return out

    def _samples(self, route: _Route, values: np.ndarray, stamps: np.ndarray,
                 arrival_s: float) -> list[Sample]:
        """One sensor's samples of a chunk (``values`` (N, channels), ``stamps`` (N,) s)."""
        quat = values[:, route.quat_cols]
        norm = np.linalg.norm(quat, axis=1)
        ok = np.abs(norm - 1.0) <= QUAT_NORM_TOLERANCE  # False for NaN and inf
        acc = None if route.acc_cols is None else values[:, route.acc_cols]
        no_acc = np.ones(len(quat), bool) if acc is None else np.isnan(acc).all(axis=1)
        if acc is not None:
            bad_acc = ~np.isfinite(acc).all(axis=1) & ~no_acc
            if bad_acc.any():
                self.last_error = (f"sensor {route.sensor}: acceleration "
                                   f"{acc[np.flatnonzero(bad_acc)[-1]].tolist()} is not finite")
            ok &= ~bad_acc
        if not ok.all():
            i = int(np.flatnonzero(~ok)[-1])
            if not abs(norm[i] - 1.0) <= QUAT_NORM_TOLERANCE:
                self.last_error = (f"sensor {route.sensor}: quaternion {quat[i].tolist()} has "
                                   f"norm {norm[i]:.6g}, expected within "
                                   f"{QUAT_NORM_TOLERANCE:g} of 1")
        self.counts["rejected"] += int((~ok).sum())
        self.counts["received"] += int(ok.sum())
        quat = quat / np.where(ok, norm, 1.0)[:, None]
        return [Sample("imu", route.sensor, float(stamps[i]), quat[i],
                       None if no_acc[i] else acc[i], arrival_s=arrival_s)
                for i in np.flatnonzero(ok)]

    def close(self) -> None:
        """Unsubscribe from the streams (the inlets are destroyed with their last
        reference)."""
        for inlet, _ in self._inlets:
            inlet.close_stream()
        self._inlets = []

    def __enter__(self) -> LslImuSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LslImuOutlet:
    """Publishes IMU samples as LSL streams that :class:`LslImuSource` reads: one stream
    per sensor named ``stream_prefix + sensor`` (``stream_name`` None), or one stream named
    ``stream_prefix + stream_name`` carrying all ``sensors`` (channels ``<sensor>_qw`` ...).

    Channels are float32 and labelled; ``acc`` adds ``ax ay az`` (m/s²) to every sensor.
    Each stream's source_id is its name, so that a receiver reconnects when the sender
    restarts. ``rate_hz`` is the nominal rate: 0 for irregular; a receiver smooths the
    timestamps of a stream with a rate on the assumption that no sample is ever dropped.
    """

    def __init__(self, sensors: Sequence[str], *, stream_prefix: str = "",
                 stream_name: str | None = None, acc: bool = True, rate_hz: float = 0.0,
                 stream_type: str = "IMU"):
        pylsl = _import_pylsl()
        self.sensors = list(sensors)
        self.acc = acc
        channels = ["qw", "qx", "qy", "qz"] + (["ax", "ay", "az"] if acc else [])
        units = ["none"] * 4 + (["m/s^2"] * 3 if acc else [])
        # {sensor, or "" for the multi-sensor stream: (stream name, labels, units)}
        if stream_name is None:
            streams = {s: (stream_prefix + s, channels, units) for s in self.sensors}
        else:
            streams = {"": (stream_prefix + stream_name,
                            [f"{s}_{c}" for s in self.sensors for c in channels],
                            units * len(self.sensors))}
        self._outlets: dict[str, Any] = {}
        for key, (name, labels, label_units) in streams.items():
            info = pylsl.StreamInfo(name, stream_type, len(labels), rate_hz, pylsl.cf_float32,
                                    name)
            info.set_channel_labels(labels)
            info.set_channel_units(label_units)
            self._outlets[key] = pylsl.StreamOutlet(info)

    def push(self, t_s: float, quat_wxyz: Mapping[str, Any],
             acc_m_s2: Mapping[str, Any] | None = None) -> None:
        """Push the samples of the sensors in ``quat_wxyz`` ({sensor: (4,) quaternion
        w, x, y, z of R_imuworld_sensor}), measured at ``t_s`` (s, on this machine's
        ``pylsl.local_clock()``), with ``acc_m_s2`` ({sensor: (3,) specific force in the
        sensor frame, m/s²}; NaN is sent for a sensor left out). The multi-sensor stream
        needs every sensor in each push."""
        unknown = sorted(set(quat_wxyz) - set(self.sensors))
        if unknown:
            raise FgposerError(f"LslImuOutlet: unknown sensor(s) {' '.join(unknown)}; "
                               f"publishing {' '.join(self.sensors)}")
        if "" in self._outlets and set(quat_wxyz) != set(self.sensors):
            raise FgposerError(f"LslImuOutlet: a multi-sensor sample needs every sensor, got "
                               f"{' '.join(quat_wxyz)}")
        rows = {}
        for sensor, quat in quat_wxyz.items():
            row = [np.asarray(quat, dtype=float).reshape(4)]
            if self.acc:
                given = (acc_m_s2 or {}).get(sensor)
                row.append(np.full(3, math.nan) if given is None
                           else np.asarray(given, dtype=float).reshape(3))
            rows[sensor] = np.concatenate(row)
        if "" in self._outlets:
            self._outlets[""].push_sample(
                np.concatenate([rows[s] for s in self.sensors]).tolist(), t_s)
        else:
            for sensor, row in rows.items():
                self._outlets[sensor].push_sample(row.tolist(), t_s)

    def close(self) -> None:
        """Withdraw the streams (an outlet is destroyed with its last reference)."""
        self._outlets = {}

    def __enter__(self) -> LslImuOutlet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["LslImuOutlet", "LslImuSource"]
