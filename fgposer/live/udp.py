"""UDP JSON lines: IMU samples and 2D keypoints in, poses and status out (``docs/live.md``).

One message is one JSON object, UTF-8, ending in ``"\\n"``, alone in one UDP datagram. Every
message has ``"v": 1`` and a ``"type"``: ``imu`` and ``keypoints`` come in, ``hello``,
``pose`` and ``status`` go out. The schema is strict: every field is required, no other field
is allowed, numbers are finite and arrays have the documented shapes. A change of any of that
is a new version.

- :func:`validate_message` checks one decoded message and raises :class:`MessageError` (an
  :class:`~fgposer.errors.FgposerError`) naming the field and what was expected;
  :func:`encode` / :func:`decode` turn messages into datagrams and back, validating.
- :class:`UdpSender` sends validated messages to one host:port, and (given a ``hello``) the
  hello at the start and again every ``hello_every_s`` so that a late listener can join.
- :class:`UdpReceiver` listens on host:port; :meth:`UdpReceiver.poll` returns the valid
  messages queued and counts the malformed datagrams in ``rejected`` (the last reason in
  ``last_error``) instead of raising.
- :func:`imu_message`, :func:`keypoints_message`, :func:`hello_message`,
  :func:`pose_message` and :func:`status_message` build valid messages from numpy arrays.

Standard library and numpy only, so that a viewer can use this module on its own.
"""

from __future__ import annotations

import json
import math
import numbers
import re
import select
import socket
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from functools import cache
from typing import Any

import numpy as np

from fgposer.errors import FgposerError
from fgposer.flags import FLAG_NAMES

SCHEMA_VERSION = 1
INPUT_TYPES = ("imu", "keypoints")
OUTPUT_TYPES = ("hello", "pose", "status")
MESSAGE_TYPES = INPUT_TYPES + OUTPUT_TYPES
POSE_KINDS = ("online", "smoothed")
# the states of fgposer.live.online.LiveState, in their order
STATUS_STATES = ("waiting_for_hold", "hold_found", "waiting_for_stamp", "waiting_for_steps",
                 "running")
DEFAULT_HELLO_EVERY_S = 5.0
MAX_DATAGRAM_BYTES = 65507  # the largest UDP payload over IPv4
QUAT_NORM_TOLERANCE = 1e-2
ROTATION_TOLERANCE = 1e-2  # max |R^T R - I| of T_world_pelvis's rotation
DEFAULT_RCVBUF_BYTES = 4 << 20  # asked for; the kernel may grant less (Linux: net.core.rmem_max)

_NAME = re.compile(r"^[A-Za-z0-9_-]+$")  # sensor and camera names, as in a recording
_FLAG = re.compile(r"^[a-z0-9_]+$")
_DRAIN_LIMIT = 100_000  # datagrams per poll without max_messages, so a flood cannot hold it

_FIELDS: dict[str, tuple[str, ...]] = {
    "imu": ("v", "type", "sensor", "t_s", "quat_wxyz", "acc_m_s2"),
    "keypoints": ("v", "type", "camera", "t_s", "layout", "uv_px", "conf"),
    "hello": ("v", "type", "joint_names", "dof_names", "method", "rate_hz"),
    "pose": ("v", "type", "kind", "frame", "t_s", "T_world_pelvis", "q_rad", "joints_world_m",
             "flags", "latency_ms"),
    "status": ("v", "type", "state", "message"),
}


class MessageError(FgposerError):
    """A message or datagram that does not follow the UDP JSON lines schema."""


# ------------------------------------------------------------------------------------------
# validation


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _what(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"a boolean ({value})"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)}"
    if isinstance(value, np.ndarray):
        return "a numpy array (convert it with .tolist())"
    if isinstance(value, str):
        return f"the string {_show(value)}"
    return f"{type(value).__name__} {_show(value)}"


class _Checker:
    """Checks the fields of one message; errors start with the message type and field."""

    def __init__(self, obj: Mapping[str, Any], kind: str) -> None:
        self.obj = obj
        self.kind = kind

    def fail(self, field: str, expected: str, value: Any) -> MessageError:
        return MessageError(f"{self.kind} message: field {field}: expected {expected}, "
                            f"got {_what(value)}")

    def number(self, field: str, value: Any, *, minimum: float | None = None,
               maximum: float | None = None, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise self.fail(field, "a number", value)
        try:
            x = float(value)
        except OverflowError:  # an integer too large for a float
            x = math.inf
        if not math.isfinite(x):
            raise self.fail(field, "a finite number", value)
        if positive and not x > 0:
            raise self.fail(field, "a number > 0", value)
        if minimum is not None and x < minimum:
            raise self.fail(field, f"a number >= {minimum:g}", value)
        if maximum is not None and x > maximum:
            raise self.fail(field, f"a number <= {maximum:g}", value)
        return x

    def vector(self, field: str, value: Any, n: int | None) -> list[float]:
        if not isinstance(value, list | tuple) or (n is not None and len(value) != n):
            size = "" if n is None else f"{n} "
            raise self.fail(field, f"a list of {size}numbers", value)
        try:  # fast path: plain JSON numbers whose sum is finite are all finite
            if all(type(x) is float or type(x) is int for x in value) and math.isfinite(
                    sum(value)):
                return list(value)
        except OverflowError:
            pass
        return [self.number(f"{field}[{i}]", x) for i, x in enumerate(value)]

    def matrix(self, field: str, value: Any, rows: int | None, cols: int) -> np.ndarray:
        if not isinstance(value, list | tuple) or (rows is not None and len(value) != rows):
            size = "" if rows is None else f"{rows} "
            raise self.fail(field, f"a list of {size}rows of {cols} numbers", value)
        return np.array([self.vector(f"{field}[{i}]", row, cols) for i, row in enumerate(value)],
                        dtype=float).reshape(len(value), cols)

    def string(self, field: str, value: Any, *, pattern: re.Pattern | None = None,
               choices: Sequence[str] | None = None, empty: bool = False) -> str:
        if not isinstance(value, str):
            raise self.fail(field, "a string", value)
        if choices is not None and value not in choices:
            raise self.fail(field, "one of " + ", ".join(choices), value)
        if not empty and not value:
            raise self.fail(field, "a non-empty string", value)
        if pattern is not None and not pattern.match(value):
            raise self.fail(field, f"a string matching {pattern.pattern}", value)
        return value

    def names(self, field: str, value: Any, *, pattern: re.Pattern | None = None,
              empty: bool = False) -> list[str]:
        if not isinstance(value, list | tuple) or (not empty and not value):
            raise self.fail(field, "a list of strings" if empty else
                            "a non-empty list of strings", value)
        out = [self.string(f"{field}[{i}]", x, pattern=pattern) for i, x in enumerate(value)]
        seen: set[str] = set()
        for i, name in enumerate(out):
            if name in seen:
                raise self.fail(f"{field}[{i}]", "names without repeats", name)
            seen.add(name)
        return out


@cache
def _layout_sizes() -> dict[str, int]:
    # imported on first use: fgposer.body loads the kinematics (numba), which a viewer does
    # not need
    from fgposer.body.keypoints import LAYOUTS

    return {name: layout.n for name, layout in LAYOUTS.items()}


def validate_message(obj: Any, *, hello: Mapping[str, Any] | None = None) -> dict:
    """Check one decoded message against the schema and return it (the same dict).

    Args:
        obj: the message, a dict as :func:`json.loads` gives it (lists, not numpy arrays).
        hello: optionally a valid hello message: a pose must then have as many angles and
            joints as the hello names.

    Raises:
        MessageError: naming the field and what was expected: an unknown ``type``, ``v`` not
            1, a missing or unknown field, a wrong type or shape, a number that is not finite,
            a quaternion whose norm is off 1 by more than 1e-2, ...
    """
    if not isinstance(obj, dict):
        raise MessageError(f"message: expected a JSON object, got {_what(obj)}")
    kind = obj.get("type")
    if kind not in _FIELDS:
        got = "no field 'type'" if "type" not in obj else _what(kind)
        raise MessageError("message: field 'type': expected one of "
                           + ", ".join(MESSAGE_TYPES) + f", got {got}")
    c = _Checker(obj, kind)
    version = obj.get("v")
    if "v" not in obj:
        raise MessageError(f"{kind} message: field 'v' is missing (expected {SCHEMA_VERSION})")
    if isinstance(version, bool) or version != SCHEMA_VERSION:
        raise c.fail("'v'", f"{SCHEMA_VERSION} (the only schema version this reader knows)",
                     version)
    fields = _FIELDS[kind]
    missing = [f for f in fields if f not in obj]
    if missing:
        raise MessageError(f"{kind} message: field(s) {', '.join(map(repr, missing))} missing")
    unknown = [f for f in obj if f not in fields]
    if unknown:
        raise MessageError(f"{kind} message: unknown field(s) {', '.join(map(repr, unknown))}; "
                           f"a {kind} message has exactly: {', '.join(fields)}")
    _CHECKS[kind](c, obj, hello)
    return obj


def _check_imu(c: _Checker, m: Mapping[str, Any], hello: Any) -> None:
    c.string("'sensor'", m["sensor"], pattern=_NAME)
    c.number("'t_s'", m["t_s"])
    quat = c.vector("'quat_wxyz'", m["quat_wxyz"], 4)
    norm = math.sqrt(sum(x * x for x in quat))
    if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
        raise c.fail("'quat_wxyz'", f"a unit quaternion (norm within {QUAT_NORM_TOLERANCE:g} "
                     f"of 1), norm {norm:.6g} of", m["quat_wxyz"])
    if m["acc_m_s2"] is not None:
        c.vector("'acc_m_s2'", m["acc_m_s2"], 3)


def _check_keypoints(c: _Checker, m: Mapping[str, Any], hello: Any) -> None:
    c.string("'camera'", m["camera"], pattern=_NAME)
    c.number("'t_s'", m["t_s"])
    sizes = _layout_sizes()
    layout = c.string("'layout'", m["layout"], choices=tuple(sizes))
    k = sizes[layout]
    uv, conf = m["uv_px"], m["conf"]
    if not isinstance(uv, list | tuple) or len(uv) != k:
        raise c.fail("'uv_px'", f"a list of {k} [u, v] or null (layout {layout})", uv)
    if not isinstance(conf, list | tuple) or len(conf) != k:
        raise c.fail("'conf'", f"a list of {k} numbers (layout {layout})", conf)
    for i, (point, weight) in enumerate(zip(uv, conf, strict=True)):
        w = c.number(f"'conf'[{i}]", weight, minimum=0.0, maximum=1.0)
        if point is None:
            if w != 0.0:
                raise c.fail(f"'conf'[{i}]", "0 where uv_px is null", weight)
        else:
            c.vector(f"'uv_px'[{i}]", point, 2)


def _check_hello(c: _Checker, m: Mapping[str, Any], hello: Any) -> None:
    c.names("'joint_names'", m["joint_names"])
    c.names("'dof_names'", m["dof_names"])
    c.string("'method'", m["method"])
    c.number("'rate_hz'", m["rate_hz"], positive=True)


def _check_pose(c: _Checker, m: Mapping[str, Any], hello: Mapping[str, Any] | None) -> None:
    c.string("'kind'", m["kind"], choices=POSE_KINDS)
    frame = m["frame"]
    if isinstance(frame, bool) or not isinstance(frame, numbers.Integral) or frame < 0:
        raise c.fail("'frame'", "an integer >= 0", frame)
    c.number("'t_s'", m["t_s"])
    T = c.matrix("'T_world_pelvis'", m["T_world_pelvis"], 4, 4)
    if np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max() > 1e-9:
        raise c.fail("'T_world_pelvis'[3]", "[0, 0, 0, 1]", m["T_world_pelvis"][3])
    R = T[:3, :3]
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    if error > ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
        raise MessageError(f"pose message: field 'T_world_pelvis': expected a rotation in the "
                           f"top-left 3x3 (|R^T R - I| <= {ROTATION_TOLERANCE:g}, det > 0), got "
                           f"|R^T R - I| = {error:.3g}, det = {np.linalg.det(R):.3g}")
    q = c.vector("'q_rad'", m["q_rad"], None)
    joints = c.matrix("'joints_world_m'", m["joints_world_m"], None, 3)
    if not q:
        raise c.fail("'q_rad'", "a non-empty list of numbers", m["q_rad"])
    if not len(joints):
        raise c.fail("'joints_world_m'", "a non-empty list of [x, y, z]", m["joints_world_m"])
    c.names("'flags'", m["flags"], pattern=_FLAG, empty=True)
    if m["latency_ms"] is not None:
        c.number("'latency_ms'", m["latency_ms"])
    if hello is not None:
        n_dof, n_joints = len(hello["dof_names"]), len(hello["joint_names"])
        if len(q) != n_dof:
            raise c.fail("'q_rad'", f"{n_dof} angles (the hello's dof_names)", m["q_rad"])
        if len(joints) != n_joints:
            raise c.fail("'joints_world_m'", f"{n_joints} joints (the hello's joint_names)",
                         m["joints_world_m"])


def _check_status(c: _Checker, m: Mapping[str, Any], hello: Any) -> None:
    c.string("'state'", m["state"], choices=STATUS_STATES)
    c.string("'message'", m["message"], empty=True)


_CHECKS: dict[str, Callable[[_Checker, Mapping[str, Any], Any], None]] = {
    "imu": _check_imu, "keypoints": _check_keypoints, "hello": _check_hello,
    "pose": _check_pose, "status": _check_status,
}


# ------------------------------------------------------------------------------------------
# datagrams


def encode(obj: Mapping[str, Any]) -> bytes:
    """One validated message as a datagram: compact JSON, UTF-8, ending in ``"\\n"``.

    Raises:
        MessageError: the message is invalid or longer than a UDP datagram can be.
    """
    validate_message(obj)
    data = (json.dumps(obj, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
            + "\n").encode("utf-8")
    if len(data) > MAX_DATAGRAM_BYTES:
        raise MessageError(f"{obj['type']} message: {len(data)} bytes is more than a UDP "
                           f"datagram holds ({MAX_DATAGRAM_BYTES})")
    return data


def _no_repeats(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise MessageError(f"datagram: field {key!r} appears twice")
        out[key] = value
    return out


def decode(data: bytes, *, hello: Mapping[str, Any] | None = None) -> dict:
    """The validated message in one datagram (one JSON object, UTF-8; the final ``"\\n"``
    that senders write may be missing). ``hello``: as in :func:`validate_message`.

    Raises:
        MessageError: not UTF-8, not one JSON object, a repeated key, or an invalid message.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise MessageError(f"datagram: expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if not data.strip():
        raise MessageError("datagram: empty")
    if len(data) > MAX_DATAGRAM_BYTES:
        raise MessageError(f"datagram: {len(data)} bytes, more than {MAX_DATAGRAM_BYTES}")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise MessageError(f"datagram: not UTF-8 ({err.reason} at byte {err.start})") from None
    try:
        obj = json.loads(text, object_pairs_hook=_no_repeats)
    except json.JSONDecodeError as err:
        raise MessageError(f"datagram: not one JSON object ({err.msg} at line {err.lineno} "
                           f"column {err.colno})") from None
    except MessageError:  # a repeated key
        raise
    except (ValueError, RecursionError) as err:  # an integer of > 4300 digits, deep nesting
        raise MessageError(f"datagram: not readable JSON ({type(err).__name__}: "
                           f"{_show(str(err))})") from None
    return validate_message(obj, hello=hello)


def _address(host: str, port: int, passive: bool) -> tuple[int, Any]:
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise FgposerError(f"UDP port: expected an integer in 0..65535, got {port!r}")
    try:
        infos = socket.getaddrinfo(host or None, port, type=socket.SOCK_DGRAM,
                                   flags=socket.AI_PASSIVE if passive else 0)
    except socket.gaierror as err:
        raise FgposerError(f"UDP host {host!r}: cannot resolve it ({err.strerror})") from None
    family, _, _, _, sockaddr = infos[0]
    return family, sockaddr


# ------------------------------------------------------------------------------------------
# sender and receiver


class UdpSender:
    """Sends validated messages, one per datagram, to host:port.

    The socket is not connected, so sending works whether or not anyone listens (nothing is
    reported back). Given a ``hello``, the sender sends it at once, and again before the
    next message whenever ``hello_every_s`` have passed since the last one (``None``: once),
    so that a listener that starts late learns the names.

    Args:
        host, port: where to send (a name, an IPv4 or IPv6 address).
        hello: a hello message (:func:`hello_message`), or None.
        hello_every_s: seconds between hellos; default 5.
        clock: monotonic seconds (for tests).
    """

    def __init__(self, host: str, port: int, *, hello: Mapping[str, Any] | None = None,
                 hello_every_s: float | None = DEFAULT_HELLO_EVERY_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if hello_every_s is not None and not (isinstance(hello_every_s, numbers.Real)
                                              and math.isfinite(hello_every_s)
                                              and hello_every_s > 0):
            raise FgposerError(f"hello_every_s: expected a number of seconds > 0 or None, got "
                               f"{hello_every_s!r}")
        family, self._sockaddr = _address(host, port, passive=False)
        self._hello_bytes = None
        if hello is not None:
            if not isinstance(hello, dict) or hello.get("type") != "hello":
                raise MessageError(f"UdpSender hello: expected a hello message, got "
                                   f"{_show(hello)}")
            self._hello_bytes = encode(hello)
        self.hello_every_s = hello_every_s
        self._clock = clock
        self._last_hello: float | None = None
        self.sent = 0  # datagrams sent, hellos included
        self._sock: socket.socket | None = socket.socket(family, socket.SOCK_DGRAM)
        if self._hello_bytes is not None:
            self.send_hello_if_due()

    @property
    def destination(self) -> tuple[str, int]:
        return self._sockaddr[0], self._sockaddr[1]

    def _send_bytes(self, data: bytes) -> None:
        if self._sock is None:
            raise FgposerError("UdpSender: send after close")
        self._sock.sendto(data, self._sockaddr)
        self.sent += 1

    def send_hello_if_due(self) -> bool:
        """Send the hello if none was sent yet or ``hello_every_s`` have passed; True if
        sent. (:meth:`send` calls it; call it yourself when there is nothing else to send.)"""
        if self._hello_bytes is None:
            return False
        now = self._clock()
        if self._last_hello is not None and (self.hello_every_s is None
                                             or now - self._last_hello < self.hello_every_s):
            return False
        self._send_bytes(self._hello_bytes)
        self._last_hello = now
        return True

    def send(self, obj: Mapping[str, Any]) -> int:
        """Validate and send one message (after the hello, when one is due); its byte count.

        Raises:
            MessageError: the message is invalid; nothing is sent.
        """
        data = encode(obj)
        if obj["type"] == "hello":
            self._send_bytes(data)
            if self._hello_bytes is not None:
                self._hello_bytes, self._last_hello = data, self._clock()
            return len(data)
        self.send_hello_if_due()
        self._send_bytes(data)
        return len(data)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> UdpSender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class UdpReceiver:
    """Listens on host:port for messages; never raises for a bad datagram.

    Args:
        host: the address to listen on ("127.0.0.1"; "" or "0.0.0.0" for every interface).
        port: the UDP port; 0 picks a free one (see :attr:`address`).
        timeout_s: how long :meth:`poll` waits for the first datagram (0: not at all).
        types: accept only these message types (e.g. ``INPUT_TYPES``); others are rejected.
        rcvbuf_bytes: the socket receive buffer asked for (``SO_RCVBUF``); a large one keeps a
            burst that arrives between two polls. :attr:`rcvbuf_bytes` is what the kernel gave.

    Attributes:
        received: valid messages returned so far.
        rejected: datagrams rejected so far (not JSON, invalid, of a type not accepted, ...).
        last_error: why the last rejected datagram was rejected (sender address first).
        hello: the last hello received; poses are checked against it.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, timeout_s: float = 0.0, *,
                 types: Iterable[str] | None = None,
                 rcvbuf_bytes: int = DEFAULT_RCVBUF_BYTES) -> None:
        if not (isinstance(timeout_s, numbers.Real) and math.isfinite(timeout_s)
                and timeout_s >= 0):
            raise FgposerError(f"timeout_s: expected seconds >= 0, got {timeout_s!r}")
        self.types = None if types is None else tuple(types)
        for kind in self.types or ():
            if kind not in MESSAGE_TYPES:
                raise FgposerError(f"types: unknown message type {kind!r}; expected some of "
                                   + ", ".join(MESSAGE_TYPES))
        self.timeout_s = float(timeout_s)
        family, sockaddr = _address(host, port, passive=True)
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(rcvbuf_bytes))
            sock.bind(sockaddr)
        except OSError as err:
            sock.close()
            raise FgposerError(f"cannot listen for UDP on {host}:{port}: {err}") from None
        sock.setblocking(False)
        self._sock: socket.socket | None = sock
        self.received = 0
        self.rejected = 0
        self.last_error: str | None = None
        self.hello: dict | None = None

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the socket is bound to: the port picked when asked for port 0."""
        name = self._socket().getsockname()
        return name[0], name[1]

    @property
    def rcvbuf_bytes(self) -> int:
        """The receive buffer the kernel granted (Linux doubles the request, capped by
        ``net.core.rmem_max``, and counts each datagram's overhead in it)."""
        return self._socket().getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)

    def _socket(self) -> socket.socket:
        if self._sock is None:
            raise FgposerError("UdpReceiver: used after close")
        return self._sock

    def fileno(self) -> int:
        """The socket's descriptor, to wait on it with :func:`select.select` elsewhere."""
        return self._socket().fileno()

    def poll(self, max_messages: int | None = None, *, timeout_s: float | None = None
             ) -> list[dict]:
        """The valid messages queued, in arrival order.

        Waits up to ``timeout_s`` (default: the receiver's) for the first datagram, then
        reads what is queued without waiting: at most ``max_messages`` datagrams (valid or
        not) if given, else all of them (at most 100000 per call, so that a flood cannot keep
        the caller). A malformed datagram is counted in :attr:`rejected`, not raised.
        """
        sock = self._socket()
        if max_messages is not None and (isinstance(max_messages, bool)
                                         or not isinstance(max_messages, int)
                                         or max_messages < 0):
            raise FgposerError(f"max_messages: expected an integer >= 0 or None, got "
                               f"{max_messages!r}")
        limit = _DRAIN_LIMIT if max_messages is None else max_messages
        if limit == 0:
            return []
        wait = self.timeout_s if timeout_s is None else max(0.0, float(timeout_s))
        ready, _, _ = select.select([sock], [], [], wait)
        if not ready:
            return []
        out: list[dict] = []
        for _ in range(limit):
            try:
                data, sender = sock.recvfrom(MAX_DATAGRAM_BYTES + 1)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionResetError:  # Windows: an ICMP "port unreachable" for an old send
                continue
            try:
                msg = decode(data, hello=self.hello)
                if self.types is not None and msg["type"] not in self.types:
                    raise MessageError(f"{msg['type']} message: not accepted here (accepted: "
                                       + ", ".join(self.types) + ")")
            except MessageError as err:
                self.rejected += 1
                self.last_error = f"from {sender[0]}:{sender[1]}: {err}"
                continue
            if msg["type"] == "hello":
                self.hello = msg
            self.received += 1
            out.append(msg)
        return out

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> UdpReceiver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------------------------
# building messages


def _floats(value: Any, shape: tuple[int | None, ...], what: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim != len(shape) or any(n is not None and s != n
                                       for s, n in zip(array.shape, shape, strict=True)):
        want = "(" + ", ".join("N" if n is None else str(n) for n in shape) + (
            ",)" if len(shape) == 1 else ")")
        raise MessageError(f"{what}: expected shape {want}, got {array.shape}")
    return array


def imu_message(sensor: str, t_s: float, quat_wxyz: Any, acc_m_s2: Any = None) -> dict:
    """An imu message: ``quat_wxyz`` (4,) of R_imuworld_sensor, ``acc_m_s2`` (3,) the
    specific force in the sensor frame (gravity included) or None; ``t_s`` the sensor clock."""
    acc = None if acc_m_s2 is None else _floats(acc_m_s2, (3,), "imu acc_m_s2").tolist()
    return validate_message({
        "v": SCHEMA_VERSION, "type": "imu", "sensor": sensor, "t_s": float(t_s),
        "quat_wxyz": _floats(quat_wxyz, (4,), "imu quat_wxyz").tolist(), "acc_m_s2": acc})


def keypoints_message(camera: str, t_s: float, uv_px: Any, conf: Any,
                      layout: str = "coco17") -> dict:
    """A keypoints message from ``uv_px`` (K, 2), pixels, NaN where undetected, and ``conf``
    (K,) in [0, 1]. A point with a NaN is sent as null; its conf must be 0."""
    uv = _floats(uv_px, (None, 2), "keypoints uv_px")
    weights = _floats(conf, (len(uv),), "keypoints conf")
    missing = ~np.isfinite(uv).all(axis=1)
    if (weights[missing] != 0).any():
        i = int(np.flatnonzero(missing & (weights != 0))[0])
        raise MessageError(f"keypoints uv_px[{i}] is not finite but conf[{i}] = "
                           f"{weights[i]:g}; expected conf 0 there")
    points = [None if gone else row for row, gone in zip(uv.tolist(), missing, strict=True)]
    return validate_message({
        "v": SCHEMA_VERSION, "type": "keypoints", "camera": camera, "t_s": float(t_s),
        "layout": layout, "uv_px": points, "conf": weights.tolist()})


def hello_message(joint_names: Sequence[str], dof_names: Sequence[str], method: str,
                  rate_hz: float) -> dict:
    """A hello message: the names of the joints and angles that the poses list, in order."""
    return validate_message({
        "v": SCHEMA_VERSION, "type": "hello", "joint_names": list(joint_names),
        "dof_names": list(dof_names), "method": method, "rate_hz": float(rate_hz)})


def flag_list(flags: int | Iterable[str], names: Mapping[int, str] = FLAG_NAMES) -> list[str]:
    """Flag names from a bit field (``names``: {bit: name}, by default the estimator's
    :data:`~fgposer.flags.FLAG_NAMES`), in bit order; a list of names is kept."""
    if isinstance(flags, numbers.Integral) and not isinstance(flags, bool):
        bits = int(flags)
        if bits < 0:
            raise MessageError(f"pose flags: expected a bit field >= 0, got {bits}")
        out = [name for bit, name in sorted(names.items()) if bits & bit]
        known = 0
        for bit in names:
            known |= bit
        unknown = bits & ~known
        if unknown:
            raise MessageError(f"pose flags: bit(s) {unknown:#x} have no name; known: "
                               + ", ".join(f"{bit}={name}" for bit, name in sorted(names.items())))
        return out
    if isinstance(flags, str):
        raise MessageError(f"pose flags: expected a bit field or a list of names, got "
                           f"{flags!r}")
    return list(flags)


def pose_message(kind: str, frame: int, t_s: float, T_world_pelvis: Any, q_rad: Any,
                 joints_world_m: Any, flags: int | Iterable[str] = 0,
                 flag_names: Mapping[int, str] = FLAG_NAMES,
                 latency_ms: float | None = None) -> dict:
    """A pose message: ``T_world_pelvis`` (4, 4), ``q_rad`` (D,), ``joints_world_m`` (J, 3),
    ``flags`` a bit field (named by ``flag_names``) or a list of names, ``latency_ms`` or
    None. ``kind``: "online" (the estimate when the frame came in) or "smoothed"."""
    T = _floats(T_world_pelvis, (4, 4), "pose T_world_pelvis")
    q = _floats(q_rad, (None,), "pose q_rad")
    joints = _floats(joints_world_m, (None, 3), "pose joints_world_m")
    if isinstance(frame, bool) or not isinstance(frame, numbers.Integral):
        raise MessageError(f"pose frame: expected an integer, got {frame!r}")
    return validate_message({
        "v": SCHEMA_VERSION, "type": "pose", "kind": kind, "frame": int(frame),
        "t_s": float(t_s), "T_world_pelvis": T.tolist(), "q_rad": q.tolist(),
        "joints_world_m": joints.tolist(), "flags": flag_list(flags, flag_names),
        "latency_ms": None if latency_ms is None else float(latency_ms)})


def status_message(state: str, message: str = "") -> dict:
    """A status message: the calibration state (``STATUS_STATES``) and a line for people."""
    return validate_message({"v": SCHEMA_VERSION, "type": "status", "state": state,
                             "message": message})


__all__ = [
    "DEFAULT_HELLO_EVERY_S", "INPUT_TYPES", "MAX_DATAGRAM_BYTES", "MESSAGE_TYPES",
    "OUTPUT_TYPES", "POSE_KINDS", "SCHEMA_VERSION", "STATUS_STATES", "MessageError",
    "UdpReceiver", "UdpSender", "decode", "encode", "flag_list", "hello_message",
    "imu_message", "keypoints_message", "pose_message", "status_message", "validate_message",
]
