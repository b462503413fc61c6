"""UDP JSON lines (fgposer.live.udp): the schema, and round trips on 127.0.0.1.

Every socket is bound to 127.0.0.1 on an ephemeral port; every wait is a select with a
deadline, so each test ends in well under 2 s (the autouse fixture checks it).
"""

import ast
import copy
import json
import math
import re
import select
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fgposer.body import Skeleton
from fgposer.errors import FgposerError
from fgposer.flags import FLAG_NAMES, Flag
from fgposer.live import udp

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "live.md"
LOCALHOST = "127.0.0.1"
SKELETON = Skeleton.from_height(1.75)
J, D = SKELETON.n_joints, SKELETON.n_dof
TEST_BUDGET_S = 2.0


@pytest.fixture(autouse=True)
def _bounded_time():
    start = time.monotonic()
    yield
    elapsed = time.monotonic() - start
    assert elapsed < TEST_BUDGET_S, f"the test took {elapsed:.2f} s"


def _reject_constant(name):
    raise ValueError(f"{name} is not JSON")


class SchemaListener:
    """A plain UDP socket on 127.0.0.1, independent of UdpReceiver, that checks every
    datagram against the schema: one "\\n" at the very end, UTF-8, one strict JSON object
    (no NaN / Infinity), validate_message, and poses against the last hello."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind((LOCALHOST, 0))
        self.sock.setblocking(False)
        self.messages: list[dict] = []
        self.errors: list[str] = []
        self.hello = None

    @property
    def address(self):
        return self.sock.getsockname()

    def check(self, data: bytes) -> None:
        try:
            if not data.endswith(b"\n") or data.count(b"\n") != 1:
                raise ValueError(f"not one line ending in a newline: {data[-20:]!r}")
            obj = json.loads(data.decode("utf-8"), parse_constant=_reject_constant)
            udp.validate_message(obj, hello=self.hello)
        except ValueError as err:  # FgposerError, JSONDecodeError and UnicodeDecodeError too
            self.errors.append(str(err))
            return
        if obj["type"] == "hello":
            self.hello = obj
        self.messages.append(obj)

    def collect(self, n: int, timeout_s: float = 1.0) -> list[dict]:
        """Read until n datagrams came (valid or not) or timeout_s passed."""
        deadline = time.monotonic() + timeout_s
        while len(self.messages) + len(self.errors) < n:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self.sock], [], [], left)[0]:
                break
            while True:
                try:
                    data, _ = self.sock.recvfrom(udp.MAX_DATAGRAM_BYTES + 1)
                except BlockingIOError:
                    break
                self.check(data)
        return self.messages

    def close(self):
        self.sock.close()


@pytest.fixture
def listener():
    lis = SchemaListener()
    yield lis
    lis.close()


def receive(rx: udp.UdpReceiver, n: int, timeout_s: float = 1.0) -> list[dict]:
    """Poll until n valid messages came, or timeout_s passed."""
    out: list[dict] = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        out += rx.poll(timeout_s=min(0.05, max(0.0, deadline - time.monotonic())))
    return out


def _rotation_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_hello():
    return udp.hello_message(SKELETON.joint_names, SKELETON.dof_names, "fixed-lag", 60.0)


def make_pose(frame=3, kind="online", flags=int(Flag.NO_CONTACT | Flag.SENSOR_MISSING),
              seed=0):
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = _rotation_z(0.3)
    T[:3, 3] = (1.0, -0.5, 0.95)
    return udp.pose_message(kind, frame, frame / 60.0, T, rng.normal(0, 0.3, D),
                            rng.normal(0, 1, (J, 3)), flags=flags, latency_ms=12.5)


def make_imu(t_s=12.345, acc=True, sensor="l_thigh"):
    q = np.array([0.9, 0.1, -0.3, 0.2])
    return udp.imu_message(sensor, t_s, q / np.linalg.norm(q), [0.1, -0.2, 9.81] if acc else None)


def make_keypoints(t_s=12.3):
    rng = np.random.default_rng(1)
    uv = rng.uniform(0, 1280, (17, 2))
    conf = rng.uniform(0.2, 1.0, 17)
    uv[3:5] = np.nan
    conf[3:5] = 0.0
    return udp.keypoints_message("cam0", t_s, uv, conf, layout="coco17")


def every_message_type():
    return [make_hello(), *(udp.status_message(s, f"now {s}") for s in udp.STATUS_STATES),
            make_imu(), make_imu(acc=False), make_keypoints(), make_pose(kind="online"),
            make_pose(kind="smoothed", flags=0)]


# ------------------------------------------------------------------------------------------
# the documented schema


def _doc_examples():
    text = DOCS.read_text()
    section = text.split("## UDP JSON lines", 1)[1]
    section = re.split(r"\n## ", section, maxsplit=1)[0]
    return [json.loads(block, parse_constant=_reject_constant)
            for block in re.findall(r"```json\n(.*?)```", section, flags=re.S)]


def test_every_documented_example_is_valid():
    examples = _doc_examples()
    assert sorted(m["type"] for m in examples) == sorted(udp.MESSAGE_TYPES)
    by_type = {m["type"]: m for m in examples}
    for message in examples:
        udp.validate_message(message)
    udp.validate_message(by_type["pose"], hello=by_type["hello"])  # the two agree
    assert udp.decode(udp.encode(by_type["pose"])) == by_type["pose"]


# ------------------------------------------------------------------------------------------
# round trips on 127.0.0.1


def test_every_message_type_reaches_a_schema_checking_listener(listener):
    sent = every_message_type()
    with udp.UdpSender(*listener.address) as tx:
        for message in sent:
            assert tx.send(message) == len(udp.encode(message))
        assert tx.sent == len(sent)
    got = listener.collect(len(sent))
    assert listener.errors == []
    assert got == sent  # in order, and bit-exact floats (JSON writes repr)
    assert listener.hello == sent[0]


def test_every_message_type_through_udp_receiver():
    sent = every_message_type()
    with udp.UdpReceiver(LOCALHOST, 0, 0.05) as rx:
        host, port = rx.address
        assert host == LOCALHOST and port > 0
        with udp.UdpSender(host, port) as tx:
            for message in sent:
                tx.send(message)
        got = receive(rx, len(sent))
        assert got == sent
        assert (rx.received, rx.rejected, rx.last_error) == (len(sent), 0, None)
        assert rx.hello == sent[0]
        for message in got:
            udp.validate_message(message, hello=rx.hello)


def test_receiver_accepts_only_the_types_asked_for():
    with udp.UdpReceiver(LOCALHOST, 0, 0.05, types=udp.INPUT_TYPES) as rx, \
            udp.UdpSender(*rx.address) as tx:
        for message in (make_imu(), make_pose(), make_keypoints(), udp.status_message("running")):
            tx.send(message)
        got = receive(rx, 2)
        assert [m["type"] for m in got] == ["imu", "keypoints"]
        receive(rx, 1, timeout_s=0.1)  # nothing more comes
        assert rx.rejected == 2
        assert "status message: not accepted here" in rx.last_error
    with pytest.raises(FgposerError, match="unknown message type 'poses'"):
        udp.UdpReceiver(LOCALHOST, 0, types=["poses"])


# ------------------------------------------------------------------------------------------
# malformed datagrams


def _raw(obj) -> bytes:
    return (json.dumps(obj) + "\n").encode()


def _malformed() -> dict[str, bytes]:
    imu, pose, kp = make_imu(), make_pose(), make_keypoints()
    nan_quat = dict(imu, quat_wxyz=[float("nan"), 0.0, 0.0, 1.0])
    return {
        "not JSON": b"hello world\n",
        "truncated JSON": udp.encode(imu)[:-10],
        "not UTF-8": b'{"v": 1, "type": "status", "state": "\xff"}\n',
        "empty": b"",
        "a list": b"[1, 2, 3]\n",
        "two objects": udp.encode(imu) + udp.encode(imu),
        "wrong version": _raw(dict(imu, v=2)),
        "version missing": _raw({k: v for k, v in imu.items() if k != "v"}),
        "NaN": _raw(nan_quat),
        "Infinity": _raw(dict(imu, t_s=float("inf"))),
        "quaternion shape": _raw(dict(imu, quat_wxyz=[1.0, 0.0, 0.0])),
        "pose q shape": _raw(dict(pose, q_rad=[[0.0]] * D)),
        "joints shape": _raw(dict(pose, joints_world_m=[[0.0, 0.0]] * J)),
        "keypoints count": _raw(dict(kp, uv_px=kp["uv_px"][:16], conf=kp["conf"][:16])),
        "unknown type": _raw(dict(imu, type="gyro")),
        "type missing": _raw({k: v for k, v in imu.items() if k != "type"}),
        "repeated key": b'{"v":1,"v":1,"type":"status","state":"running","message":""}\n',
        "extra field": _raw(dict(imu, gyro_rad_s=[0.0, 0.0, 0.0])),
        "65507 bytes of noise": b"x" * udp.MAX_DATAGRAM_BYTES,
        "deep nesting": b"[" * 50_000,
    }


def test_malformed_datagrams_are_rejected_and_counted_never_raised():
    bad = _malformed()
    good = [udp.status_message("running", f"{i}") for i in range(len(bad) + 1)]
    with udp.UdpReceiver(LOCALHOST, 0, 0.05) as rx, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        for message, (_, data) in zip(good, bad.items(), strict=False):
            raw.sendto(udp.encode(message), rx.address)
            raw.sendto(data, rx.address)
        raw.sendto(udp.encode(good[-1]), rx.address)
        got = receive(rx, len(good))
        deadline = time.monotonic() + 1.0
        while rx.rejected < len(bad) and time.monotonic() < deadline:
            got += rx.poll(timeout_s=0.02)
        assert got == good  # the good ones, in order, none lost among the bad
        assert rx.rejected == len(bad)
        assert rx.received == len(good)
        assert rx.last_error.startswith("from 127.0.0.1:")
        assert "datagram: not readable JSON (RecursionError" in rx.last_error


@pytest.mark.parametrize("case", list(_malformed()))
def test_decode_rejects_each_malformed_datagram(case):
    with pytest.raises(udp.MessageError) as err:
        udp.decode(_malformed()[case])
    assert isinstance(err.value, FgposerError)


def _mutate(message, path, value):
    out = copy.deepcopy(message)
    target = out
    for key in path[:-1]:
        target = target[key]
    if value is _DELETE:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return out


_DELETE = object()

INVALID = [
    # (message maker, path, new value, the error names)
    (make_imu, ("v",), 2, "imu message: field 'v': expected 1"),
    (make_imu, ("v",), True, "field 'v': expected 1"),
    (make_imu, ("v",), _DELETE, "field 'v' is missing"),
    (make_imu, ("type",), "IMU", "field 'type': expected one of imu, keypoints, hello, pose"),
    (make_imu, ("quat_wxyz",), [1.1, 0.0, 0.0, 0.0], "field 'quat_wxyz': expected a unit quat"),
    (make_imu, ("quat_wxyz", 2), float("nan"), "field 'quat_wxyz'[2]: expected a finite number"),
    (make_imu, ("quat_wxyz", 0), "1", "field 'quat_wxyz'[0]: expected a number"),
    (make_imu, ("quat_wxyz",), np.array([1.0, 0, 0, 0]), "a numpy array"),
    (make_imu, ("acc_m_s2",), [0.0, 9.81], "field 'acc_m_s2': expected a list of 3 numbers"),
    (make_imu, ("acc_m_s2", 1), False, "field 'acc_m_s2'[1]: expected a number"),
    (make_imu, ("acc_m_s2",), _DELETE, "field(s) 'acc_m_s2' missing"),
    (make_imu, ("sensor",), "left thigh", "field 'sensor': expected a string matching"),
    (make_imu, ("t_s",), None, "field 't_s': expected a number, got null"),
    (make_imu, ("t_s",), 10**400, "field 't_s': expected a finite number"),
    (make_keypoints, ("layout",), "coco18", "field 'layout': expected one of"),
    (make_keypoints, ("uv_px", 0), [1.0, 2.0, 3.0], "field 'uv_px'[0]: expected a list of 2"),
    (make_keypoints, ("conf", 0), 1.5, "field 'conf'[0]: expected a number <= 1"),
    (make_keypoints, ("conf", 3), 0.5, "field 'conf'[3]: expected 0 where uv_px is null"),
    (make_keypoints, ("conf",), [0.5] * 18, "field 'conf': expected a list of 17 numbers"),
    (make_hello, ("rate_hz",), 0.0, "field 'rate_hz': expected a number > 0"),
    (make_hello, ("joint_names", 2), "pelvis", "field 'joint_names'[2]: expected names "
                                               "without repeats"),
    (make_hello, ("dof_names",), [], "field 'dof_names': expected a non-empty list"),
    (make_hello, ("method",), "", "field 'method': expected a non-empty string"),
    (make_pose, ("kind",), "final", "field 'kind': expected one of online, smoothed"),
    (make_pose, ("frame",), -1, "field 'frame': expected an integer >= 0"),
    (make_pose, ("frame",), 3.0, "field 'frame': expected an integer >= 0"),
    (make_pose, ("T_world_pelvis", 3), [0.0, 0.0, 0.1, 1.0], "field 'T_world_pelvis'[3]"),
    (make_pose, ("T_world_pelvis", 0, 0), 2.0, "expected a rotation in the top-left 3x3"),
    (make_pose, ("T_world_pelvis",), [[1.0] * 4] * 3, "field 'T_world_pelvis': expected a "
                                                      "list of 4 rows"),
    (make_pose, ("q_rad",), [], "field 'q_rad': expected a non-empty list"),
    (make_pose, ("joints_world_m", 5, 2), float("-inf"),
     "field 'joints_world_m'[5][2]: expected a finite number"),
    (make_pose, ("flags",), "no_contact", "field 'flags': expected a list of strings"),
    (make_pose, ("flags",), ["No Contact"], "field 'flags'[0]: expected a string matching"),
    (make_pose, ("latency_ms",), float("nan"), "field 'latency_ms': expected a finite number"),
    (make_pose, ("extra",), 1, "pose message: unknown field(s) 'extra'"),
    (lambda: udp.status_message("running"), ("state",), "calibrating",
     "field 'state': expected one of waiting_for_hold, hold_found"),
    (lambda: udp.status_message("running"), ("message",), None, "field 'message': expected a "
                                                                "string"),
]


@pytest.mark.parametrize(("make", "path", "value", "names"), INVALID,
                         ids=[f"{m[0]().get('type')}-{'.'.join(map(str, m[1]))}"
                              for m in INVALID])
def test_validate_names_the_field_and_what_was_expected(make, path, value, names):
    message = make()
    udp.validate_message(message)
    bad = _mutate(message, path, value)
    with pytest.raises(udp.MessageError, match=re.escape(names)):
        udp.validate_message(bad)
    with pytest.raises(udp.MessageError):
        udp.encode(bad)


def test_the_status_states_are_the_online_estimators():
    # read from the source: importing fgposer.estimator.startup loads gtsam, most of a second
    tree = ast.parse((ROOT / "fgposer" / "estimator" / "startup.py").read_text())
    live_state = next(node for node in tree.body
                      if isinstance(node, ast.ClassDef) and node.name == "LiveState")
    states = tuple(node.value.value for node in live_state.body
                   if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant))
    assert udp.STATUS_STATES == states


def test_validate_rejects_non_objects():
    for obj in ([], "imu", None, 1):
        with pytest.raises(udp.MessageError, match="expected a JSON object"):
            udp.validate_message(obj)


def test_poses_are_checked_against_the_hello():
    hello, pose = make_hello(), make_pose()
    udp.validate_message(pose, hello=hello)
    with pytest.raises(udp.MessageError, match=f"'q_rad': expected {D} angles"):
        udp.validate_message(dict(pose, q_rad=pose["q_rad"][:-1]), hello=hello)
    with pytest.raises(udp.MessageError, match=f"'joints_world_m': expected {J} joints"):
        udp.validate_message(dict(pose, joints_world_m=pose["joints_world_m"][1:]), hello=hello)
    short = dict(pose, q_rad=pose["q_rad"][:-1])
    with udp.UdpReceiver(LOCALHOST, 0, 0.05) as rx, udp.UdpSender(*rx.address) as tx:
        tx.send(short)  # no hello yet: nothing to check it against
        tx.send(hello)
        tx.send(short)
        tx.send(pose)
        got = receive(rx, 3)
        assert [m["type"] for m in got] == ["pose", "hello", "pose"]
        assert got[2] == pose
        assert rx.rejected == 1 and f"expected {D} angles" in rx.last_error


# ------------------------------------------------------------------------------------------
# encode / decode


def test_encode_is_compact_utf8_json_lines():
    message = udp.status_message("waiting_for_hold", "stand still — T-pose")
    data = udp.encode(message)
    assert data.endswith(b"\n") and data.count(b"\n") == 1 and b" " not in data[:20]
    assert "—".encode() in data
    assert udp.decode(data) == message
    assert udp.decode(data.rstrip(b"\n")) == message  # the newline may be missing
    assert udp.decode(bytearray(data)) == message


def test_encode_refuses_a_message_longer_than_a_datagram():
    huge = udp.status_message("running", "x" * udp.MAX_DATAGRAM_BYTES)
    with pytest.raises(udp.MessageError, match="more than a UDP datagram holds"):
        udp.encode(huge)
    with udp.UdpSender(LOCALHOST, 9) as tx, pytest.raises(udp.MessageError):
        tx.send(huge)
    assert tx.sent == 0


# ------------------------------------------------------------------------------------------
# the builders


def test_builders_take_numpy_arrays():
    kp = make_keypoints()
    assert kp["uv_px"][3] is None and kp["uv_px"][4] is None and kp["conf"][3] == 0.0
    assert all(isinstance(p, list) for i, p in enumerate(kp["uv_px"]) if i not in (3, 4))
    pose = make_pose(flags=int(Flag.NO_CONTACT | Flag.NO_KEYPOINTS))
    assert pose["flags"] == ["no_keypoints", "no_contact"]  # in bit order
    assert make_pose(flags=np.int64(0))["flags"] == []
    assert make_pose(flags=["restarted"])["flags"] == ["restarted"]
    assert udp.flag_list(3, {1: "a", 2: "b"}) == ["a", "b"]
    T = np.array(pose["T_world_pelvis"])
    assert T.shape == (4, 4) and np.allclose(T[:3, :3], _rotation_z(0.3))
    assert len(pose["q_rad"]) == D and np.shape(pose["joints_world_m"]) == (J, 3)
    assert make_imu(acc=False)["acc_m_s2"] is None
    hello = make_hello()
    assert hello["joint_names"] == list(SKELETON.joint_names)


def test_builders_refuse_what_the_schema_does_not_hold():
    unnamed = 1 << max(FLAG_NAMES).bit_length()  # the bit above every named flag
    with pytest.raises(udp.MessageError, match=rf"bit\(s\) {unnamed:#x} have no name"):
        make_pose(flags=unnamed | int(Flag.NO_CONTACT))
    with pytest.raises(udp.MessageError, match="expected a bit field or a list of names"):
        make_pose(flags="no_contact")
    with pytest.raises(udp.MessageError, match=r"pose T_world_pelvis: expected shape \(4, 4\)"):
        udp.pose_message("online", 0, 0.0, np.eye(3), np.zeros(D), np.zeros((J, 3)))
    with pytest.raises(udp.MessageError, match=r"expected shape \(N, 3\)"):
        udp.pose_message("online", 0, 0.0, np.eye(4), np.zeros(D), np.zeros((J, 2)))
    with pytest.raises(udp.MessageError, match="pose frame: expected an integer"):
        udp.pose_message("online", 1.5, 0.0, np.eye(4), np.zeros(D), np.zeros((J, 3)))
    with pytest.raises(udp.MessageError, match=r"expected shape \(4,\)"):
        udp.imu_message("s", 0.0, [1.0, 0.0, 0.0])
    with pytest.raises(udp.MessageError, match="expected a unit quaternion"):
        udp.imu_message("s", 0.0, [2.0, 0.0, 0.0, 0.0])
    uv, conf = np.zeros((17, 2)), np.full(17, 0.5)
    uv[2] = np.nan
    with pytest.raises(udp.MessageError, match=r"uv_px\[2\] is not finite but conf\[2\] = 0.5"):
        udp.keypoints_message("cam0", 0.0, uv, conf)
    with pytest.raises(udp.MessageError, match="expected a list of 25"):
        udp.keypoints_message("cam0", 0.0, np.zeros((17, 2)), np.zeros(17), layout="body25")
    with pytest.raises(udp.MessageError, match="field 'state'"):
        udp.status_message("done")


# ------------------------------------------------------------------------------------------
# the hello, again and again


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_hello_at_the_start_and_every_n_seconds(listener):
    clock, hello = FakeClock(), make_hello()
    status = udp.status_message("waiting_for_hold")
    with udp.UdpSender(*listener.address, hello=hello, hello_every_s=5.0, clock=clock) as tx:
        for t in (0.0, 1.0, 4.99, 5.0, 5.1, 9.99, 10.5):
            clock.now = 100.0 + t
            tx.send(status)
        assert tx.send_hello_if_due() is False
        clock.now = 116.0
        assert tx.send_hello_if_due() is True
    got = [m["type"] for m in listener.collect(11)]
    assert listener.errors == []
    # at start (t=0), at t=5.0 and t=10.5 before the status, and at t=16 when asked
    assert got == ["hello", "status", "status", "status", "hello", "status", "status",
                   "status", "hello", "status", "hello"]


def test_hello_once_and_a_new_hello_replaces_it(listener):
    clock = FakeClock()
    status = udp.status_message("running")
    with udp.UdpSender(*listener.address, hello=make_hello(), hello_every_s=None,
                       clock=clock) as tx:
        clock.now += 60.0
        tx.send(status)
        assert tx.send_hello_if_due() is False
    with udp.UdpSender(*listener.address, hello=make_hello(), clock=clock) as tx:
        new = udp.hello_message(["pelvis"], ["x"], "per-frame", 30.0)
        tx.send(new)
        clock.now += 5.0
        tx.send(status)
    got = listener.collect(6)
    assert listener.errors == []
    assert [m["type"] for m in got] == ["hello", "status", "hello", "hello", "hello", "status"]
    assert got[4] == new  # the new hello is the one repeated
    with pytest.raises(FgposerError, match="hello_every_s"):
        udp.UdpSender(LOCALHOST, 9, hello=make_hello(), hello_every_s=0.0)
    with pytest.raises(udp.MessageError, match="expected a hello message"):
        udp.UdpSender(LOCALHOST, 9, hello=status)


# ------------------------------------------------------------------------------------------
# bursts, order and loss


def test_a_burst_of_500_imu_messages_arrives_in_order_without_loss():
    """500 IMU messages sent back to back before the receiver reads one: all must fit in the
    socket buffer. On loopback a small datagram costs about 830 bytes of it (Linux), so the
    burst needs about 420 kB; UdpReceiver asks for 4 MiB."""
    n = 500
    with udp.UdpReceiver(LOCALHOST, 0, 0.05) as rx, udp.UdpSender(*rx.address) as tx:
        if rx.rcvbuf_bytes < n * 2048:
            pytest.skip(f"the kernel granted only {rx.rcvbuf_bytes} bytes of SO_RCVBUF "
                        f"(net.core.rmem_max); a burst of {n} needs about {n * 2048}")
        start = time.monotonic()
        for i in range(n):
            tx.send(make_imu(t_s=i * 0.01, sensor=f"s{i % 17}"))
        got = receive(rx, n)
        elapsed = time.monotonic() - start
        assert len(got) == n, f"lost {n - len(got)} of {n}"
        assert [m["t_s"] for m in got] == [i * 0.01 for i in range(n)]
        assert rx.rejected == 0
        assert elapsed < 1.0


def test_500_poses_to_a_receiver_reading_as_they_come():
    """The live use: the receiver drains in its own thread while the sender streams poses
    (2.5 kB each, about 4.4 kB of socket buffer each) as fast as it can build them."""
    n = 500
    got: list[dict] = []
    with udp.UdpReceiver(LOCALHOST, 0, 0.02) as rx:
        stop = threading.Event()

        def drain():
            deadline = time.monotonic() + 1.5
            while not stop.is_set() and len(got) < n + 1 and time.monotonic() < deadline:
                got.extend(rx.poll())

        reader = threading.Thread(target=drain)
        reader.start()
        try:
            with udp.UdpSender(*rx.address, hello=make_hello()) as tx:
                poses = [make_pose(frame=i, seed=i) for i in range(n)]
                for pose in poses:
                    tx.send(pose)
            reader.join(timeout=1.5)
        finally:
            stop.set()
            reader.join()
        assert [m["type"] for m in got[:1]] == ["hello"]
        frames = [m["frame"] for m in got[1:]]
        assert len(frames) == n, f"lost {n - len(frames)} of {n}"
        assert frames == list(range(n))
        assert got[1:] == poses
        assert rx.rejected == 0


def test_max_messages_bounds_one_poll():
    with udp.UdpReceiver(LOCALHOST, 0, 0.05) as rx, udp.UdpSender(*rx.address) as tx:
        for i in range(10):
            tx.send(make_imu(t_s=float(i)))
        first = rx.poll(max_messages=3)
        assert [m["t_s"] for m in first] == [0.0, 1.0, 2.0]
        assert rx.poll(max_messages=0) == []
        rest = receive(rx, 7)
        assert [m["t_s"] for m in rest] == [float(i) for i in range(3, 10)]
        with pytest.raises(FgposerError, match="max_messages"):
            rx.poll(max_messages=-1)


# ------------------------------------------------------------------------------------------
# sockets


def test_poll_waits_at_most_its_timeout():
    with udp.UdpReceiver(LOCALHOST, 0, 0.05) as rx:
        start = time.monotonic()
        assert rx.poll() == []
        waited = time.monotonic() - start
        assert 0.04 <= waited < 0.5
        start = time.monotonic()
        assert rx.poll(timeout_s=0) == []
        assert time.monotonic() - start < 0.05


def test_sending_to_nobody_is_not_an_error():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind((LOCALHOST, 0))
        port = probe.getsockname()[1]
    with udp.UdpSender(LOCALHOST, port) as tx:  # nobody listens on port any more
        for _ in range(3):
            tx.send(udp.status_message("running"))
        assert tx.sent == 3
        assert tx.destination == (LOCALHOST, port)


def test_close_and_a_port_in_use():
    rx = udp.UdpReceiver(LOCALHOST, 0)
    port = rx.address[1]
    with pytest.raises(FgposerError, match=f"cannot listen for UDP on 127.0.0.1:{port}"):
        udp.UdpReceiver(LOCALHOST, port)
    rx.close()
    rx.close()  # twice is fine
    with pytest.raises(FgposerError, match="after close"):
        rx.poll()
    with udp.UdpReceiver(LOCALHOST, port) as again:  # the port is free again
        assert again.address == (LOCALHOST, port)
    tx = udp.UdpSender(LOCALHOST, port)
    tx.close()
    with pytest.raises(FgposerError, match="after close"):
        tx.send(udp.status_message("running"))
    with pytest.raises(FgposerError, match="UDP port"):
        udp.UdpSender(LOCALHOST, 70000)
