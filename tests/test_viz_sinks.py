"""The rerun timeline's live sinks: a viewer connected (or spawned) while the .rrd is written
gets every frame the file gets. The "viewer" is rerun's own gRPC server (``rerun
--serve-grpc``, no window) on 127.0.0.1, saving what it receives to an .rrd that the test
reads back with rerun's reader; every wait is bounded."""

import socket
import subprocess
import sys
import time
import warnings
from collections import defaultdict
from pathlib import Path

import pytest
import rerun as rr
from rerun.chunk import RrdReader

from fgposer import viz
from fgposer.errors import FgposerError

START_S = 30.0  # the server must listen within this
RECEIVE_S = 30.0  # ... and have everything within this once the sender is done
HOST = "127.0.0.1"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def _wait(condition, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.1)
    return bool(condition())


def _stop(proc: subprocess.Popen) -> None:
    """End a server this test started (what it saved has been read by then)."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def _server_command(port: int, received: Path) -> list[str]:
    return [*viz._viewer_command(), "--serve-grpc", "--bind", HOST, "--port", str(port),
            "--save", str(received)]


@pytest.fixture
def grpc_server(tmp_path):
    """A rerun gRPC server on 127.0.0.1 (no viewer window) that saves what it receives:
    yields its URL and the path of that .rrd."""
    port, received = _free_port(), tmp_path / "received.rrd"
    cmd = _server_command(port, received)
    with (tmp_path / "server.log").open("w") as log:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT)
        try:
            up = _wait(lambda: proc.poll() is not None or viz._listening(HOST, port, 0.2),
                       START_S)
            if not up or proc.poll() is not None:
                pytest.skip(f"the installed rerun ({rr.__version__}) cannot serve gRPC "
                            f"headlessly here: {' '.join(cmd)} did not listen on "
                            f"{HOST}:{port} within {START_S:g} s: "
                            f"{(tmp_path / 'server.log').read_text()[-300:]}")
            yield f"rerun+http://{HOST}:{port}/proxy", received
        finally:
            _stop(proc)


def _read(path: Path):
    """(rows per temporal entity, static entities) of an .rrd; None while it cannot be read
    yet (absent, or a message half written)."""
    rows, static = defaultdict(int), set()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the server's file has no footer while it runs
            for chunk in RrdReader(path).stream():
                if chunk.is_static:
                    static.add(chunk.entity_path)
                else:
                    rows[chunk.entity_path] += chunk.num_rows
    except Exception:  # noqa: BLE001 - not readable yet
        return None
    return dict(rows), static


def _received(received: Path, expected) -> tuple:
    """What the server has saved, once it is ``expected`` or after RECEIVE_S."""
    _wait(lambda: _read(received) == expected, RECEIVE_S)
    return _read(received)


def _same_data(a: Path, b: Path, unordered: bool = False) -> subprocess.CompletedProcess:
    """rerun's own comparison of two recordings' data, chunk by chunk in order (the file and
    the viewer get one stream), or order aside (two streams: rerun batches asynchronously)."""
    return subprocess.run([*viz._viewer_command(), "rrd", "compare", str(a), str(b),
                           *(["--unordered"] if unordered else [])],
                          capture_output=True, text=True, timeout=120)


def test_write_timeline_streams_every_frame_to_a_live_viewer(estimates, grpc_server,
                                                             tmp_path):
    rec, (full, fixed) = estimates
    url, received = grpc_server
    path = viz.write_timeline(tmp_path / "timeline.rrd", rec, [full, fixed], connect=url)
    rows, static = _read(path)
    F = len(fixed.t_s)
    for method in ("full", "fixed-lag"):
        assert rows[f"/world/{method}/skeleton"] == F
        assert rows[f"/world/cam0/{method}/detections"] == F
        assert rows[f"/plots/solve_ms/{method}"] == F
    assert rows["/world/fixed-lag/smoothed"] == rows["/world/truth/skeleton"] == F
    assert {"/world", "/world/floor", "/world/cam0"} <= static
    # the viewer got every entity's every frame, as the file did
    assert _received(received, (rows, static)) == (rows, static)
    compared = _same_data(path, received)
    assert compared.returncode == 0, compared.stderr[-2000:]
    # ... and the file is what it is without a viewer
    alone = viz.write_timeline(tmp_path / "alone.rrd", rec, [full, fixed])
    compared = _same_data(alone, path, unordered=True)
    assert compared.returncode == 0, compared.stderr[-2000:]


def test_timeline_stream_sends_each_frame_as_it_comes(estimates, grpc_server, tmp_path):
    rec, (_, est) = estimates
    url, received = grpc_server
    F, name = len(est.t_s), est.method
    skeleton_path = f"/world/{name}/skeleton"
    half = F // 2

    def arrived() -> int:
        got = _read(received)
        return got[0].get(skeleton_path, 0) if got else 0

    with viz.TimelineStream(tmp_path / "live.rrd", rec.cameras, est.skeleton, name,
                            connect=url) as timeline:
        for f in range(F):
            timeline.log_frame(f, est.t_s[f], est.T_online[f], est.q_online[f],
                               int(est.flags[f]),
                               costs={t: c[f] for t, c in est.costs.items()},
                               solve_ms=est.solve_ms[f],
                               diagnostics={k: v[f] for k, v in est.diagnostics.items()})
            timeline.log_smoothed(f, est.T_smoothed[f], est.q_smoothed[f])
            if f == half - 1:  # live: the first half is there before the stream ends
                assert _wait(lambda: arrived() >= half, RECEIVE_S), arrived()
    assert timeline.frames == F
    rows, static = _read(tmp_path / "live.rrd")
    assert rows[skeleton_path] == rows[f"/world/{name}/smoothed"] == F
    assert {"/world", "/world/floor", "/world/cam0"} <= static
    # the same entities, frame for frame, as the whole take's timeline
    whole, _ = _read(viz.write_timeline(tmp_path / "whole.rrd", rec, [est]))
    lanes = [e for e in whole if e.startswith(f"/plots/flags/{name}/")]
    assert lanes  # the take has flags
    for entity in (skeleton_path, f"/world/{name}/smoothed", f"/world/{name}/joints",
                   f"/world/{name}/pelvis", f"/plots/solve_ms/{name}",
                   f"/plots/contact/{name}/left", f"/plots/contact/{name}/lower_foot",
                   *lanes):
        assert rows[entity] == whole[entity], entity
    # live: a row when a flag comes on, and the episode's row when it goes off
    assert rows[f"/log/{name}"] == 2 * whole[f"/log/{name}"]
    assert _received(received, (rows, static)) == (rows, static)
    compared = _same_data(tmp_path / "live.rrd", received)
    assert compared.returncode == 0, compared.stderr[-2000:]
    with pytest.raises(FgposerError, match="closed"):
        timeline.log_smoothed(0, est.T_smoothed[0], est.q_smoothed[0])


def test_spawn_sets_the_viewer_before_the_first_log_call(estimates, tmp_path, monkeypatch):
    """``spawn``: the viewer (here rerun's headless server standing in for it, run as the
    spawned viewer is: found without PATH) gets everything, not the 129 bytes left after
    the file was written."""
    rec, (full, _) = estimates
    port, received = _free_port(), tmp_path / "received.rrd"
    started: list[subprocess.Popen] = []
    real_popen = subprocess.Popen

    def popen(*args, **kwargs):
        proc = real_popen(*args, **kwargs)
        started.append(proc)
        return proc

    stand_in = [*viz._viewer_command(), "--serve-grpc", "--save", str(received)]
    monkeypatch.setattr(viz, "_viewer_command", lambda: stand_in)
    monkeypatch.setattr(viz, "VIEWER_PORT", port)
    monkeypatch.setattr(viz.subprocess, "Popen", popen)
    monkeypatch.setenv("DISPLAY", ":0")  # the stand-in needs none
    monkeypatch.setenv("PATH", "")  # as from .venv/bin/fgposer, the venv not activated
    try:
        path = viz.write_timeline(tmp_path / "timeline.rrd", rec, [full], spawn=True)
        assert len(started) == 1 and started[0].poll() is None
        assert started[0].args[-5:] == ["--port", str(port), "--bind", HOST,
                                        "--expect-data-soon"]
        rows, static = _read(path)
        assert rows["/world/full/skeleton"] == len(full.t_s)
        assert _received(received, (rows, static)) == (rows, static)
    finally:
        monkeypatch.undo()
        for proc in started:
            _stop(proc)


def test_a_viewer_that_cannot_start_is_one_line(estimates, tmp_path, monkeypatch):
    rec, (full, _) = estimates
    monkeypatch.setattr(viz, "VIEWER_PORT", _free_port())
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(viz, "_viewer_command",
                        lambda: [sys.executable, "-c", "import sys; sys.exit(3)"])
    with pytest.raises(FgposerError, match=r"exited \(code 3\)") as err:
        viz.write_timeline(tmp_path / "timeline.rrd", rec, [full], spawn=True)
    assert "\n" not in str(err.value)
    assert not (tmp_path / "timeline.rrd").exists()  # refused before anything was written
    monkeypatch.setattr(viz, "_viewer_command", lambda: [str(tmp_path / "no-such-rerun")])
    with pytest.raises(FgposerError, match="cannot spawn the rerun viewer"):
        viz.viewer_url(spawn=True)
    if sys.platform.startswith("linux"):
        for name in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
            monkeypatch.delenv(name, raising=False)
        with pytest.raises(FgposerError, match="no display"):
            viz.viewer_url(spawn=True)


def test_connect_checks_the_url_first():
    port = _free_port()
    with pytest.raises(FgposerError, match=f"nothing listens on {HOST}:{port}"):
        viz.viewer_url(connect=str(port))
    with pytest.raises(FgposerError, match="scheme"):
        viz.viewer_url(connect=f"http://{HOST}:{port}/proxy")
    with pytest.raises(FgposerError, match="not both"):
        viz.viewer_url(spawn=True, connect=str(port))
    assert viz.viewer_url() is None


def test_the_viewer_is_found_without_path(monkeypatch):
    monkeypatch.setenv("PATH", "")
    cmd = viz._viewer_command()
    assert Path(cmd[0]).is_absolute()
    done = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and rr.__version__ in done.stdout
