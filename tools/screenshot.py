"""Render a timeline in the real rerun viewer, headless, to a PNG: the whole window or one view.

    .venv/bin/python tools/screenshot.py OUT/timeline.rrd -o shot.png [--time 20.5]
        [--view "camera cam0"] [--timeline time]

The viewer (the one installed with rerun-sdk) runs on a virtual X screen (Xvfb) and renders
with Mesa's software Vulkan driver (lavapipe), so it needs no GPU and no display. Debian /
Ubuntu packages: ``xvfb`` and ``mesa-vulkan-drivers`` (``libvulkan1`` comes with them), and
``ffmpeg``, which rerun's viewer uses to decode H.264 and H.265 videos (AV1 it decodes
itself); ``xdotool``, if present, moves the pointer off the views so that no hover tooltip is
in the picture. The viewer is driven through rerun's ``ViewerClient`` (experimental in rerun 0.41):
it opens the file, moves the time cursor to ``--time`` seconds on ``--timeline`` (a duration
timeline; ``--frame N`` for the ``frame`` sequence instead), waits for the data, and saves the
window or the view whose name contains ``--view``. The window is the viewer's default,
1280x720 points (2560x1440 px at its scale of 2).

Exit codes: 0 written; 2 a missing system package, a missing file, a view not found, or a
viewer that does not start (one line each).
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

VULKAN_ICDS = ("/usr/share/vulkan/icd.d/lvp_icd.*.json", "/usr/share/vulkan/icd.d/lvp_icd.json")
PACKAGES = "xvfb mesa-vulkan-drivers (and ffmpeg for H.264 videos)"
LOAD_TIMEOUT_S = 120.0
SETTLE_S = 3.0  # after the time cursor moves: the views redraw, a video frame decodes
# the viewer's start-up notices (its gRPC port, software rendering, a container) float over
# the views for some seconds: the screenshot waits for them to go
NOTICES_S = 14.0


class ScreenshotError(Exception):
    """A one-line reason to exit 2."""


def missing_packages() -> str | None:
    """Why the tool cannot run here (a missing system package), or None."""
    if shutil.which("Xvfb") is None:
        return f"Xvfb is not installed; install the system packages {PACKAGES}"
    if not any(glob.glob(pattern) for pattern in VULKAN_ICDS):
        return (f"Mesa's software Vulkan driver (lavapipe) is not installed; install the "
                f"system packages {PACKAGES}")
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_xvfb(workdir: Path) -> tuple[subprocess.Popen, str]:
    """An Xvfb server on a free display number; (its process, ':N')."""
    read, write = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "1600x1000x24",
                             "-nolisten", "tcp"], pass_fds=(write,), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, cwd=workdir)
    os.close(write)
    with os.fdopen(read) as fh:
        number = fh.readline().strip()
    if not number:
        proc.kill()
        raise ScreenshotError("Xvfb did not start (no display number)")
    return proc, f":{number}"


def _view_id(client, name: str) -> str:
    views = client.get_state().views
    matches = [v for v in views if name.lower() in (v.name or "").lower()]
    if not matches:
        raise ScreenshotError(f"no view named like {name!r}; the views are: "
                              f"{', '.join(repr(v.name) for v in views)}")
    return str(matches[0].view_id)


def screenshot(rrd: Path, out: Path, *, time_s: float | None = None, frame: int | None = None,
               timeline: str = "time", view: str | None = None) -> Path:
    """Render ``rrd`` at ``time_s`` (or ``frame``) into ``out`` (PNG); see the module doc."""
    reason = missing_packages()
    if reason:
        raise ScreenshotError(reason)
    rrd = Path(rrd).resolve()
    if not rrd.is_file():
        raise ScreenshotError(f"{rrd}: no such timeline")
    from rerun.experimental import ViewerClient

    from fgposer.viz import _viewer_command

    viewer = _viewer_command()
    if len(viewer) != 1:
        raise ScreenshotError("the rerun viewer executable was not found beside rerun-sdk")
    out = Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fgposer-shot-") as tmp:
        work = Path(tmp)
        xvfb, display = _start_xvfb(work)
        env_before = dict(os.environ)
        # a clean viewer: its own display, no saved window state or settings of the user's
        os.environ.update(DISPLAY=display, XDG_RUNTIME_DIR=str(work), HOME=str(work),
                          XDG_DATA_HOME=str(work / "data"), XDG_CONFIG_HOME=str(work / "cfg"))
        os.environ.pop("WAYLAND_DISPLAY", None)
        client = None
        try:
            try:
                client = ViewerClient.spawn(port=_free_port(), hide_welcome_screen=True,
                                            executable_path=viewer[0], detach_process=False)
            except Exception as err:  # noqa: BLE001 - rerun's own errors, reported in one line
                raise ScreenshotError(f"the rerun viewer did not start: {err}") from None
            if shutil.which("xdotool"):  # the pointer off the views (no hover tooltips)
                subprocess.run(["xdotool", "mousemove", "1100", "12"], check=False,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            started = time.monotonic()
            client.open(str(rrd))
            deadline = time.monotonic() + LOAD_TIMEOUT_S
            while client.get_state().loading and time.monotonic() < deadline:
                time.sleep(0.2)
            if not client.get_state().recordings:
                raise ScreenshotError(f"{rrd}: the viewer found no recording in it (not a "
                                      f"rerun .rrd file?)")
            if frame is not None:
                client.set_time("frame", sequence=int(frame), play_state="paused")
            elif time_s is not None:
                client.set_time(timeline, duration=float(time_s), play_state="paused")
            time.sleep(max(SETTLE_S, NOTICES_S - (time.monotonic() - started)))
            view_id = _view_id(client, view) if view else None
            client.save_screenshot(str(out), view_id)
        finally:
            if client is not None:
                try:
                    client.quit(timeout=5.0)
                except Exception:  # noqa: BLE001 - it is going anyway
                    pass
            os.environ.clear()
            os.environ.update(env_before)
            xvfb.kill()
            xvfb.wait()
    if not out.is_file():
        raise ScreenshotError(f"the viewer wrote no screenshot to {out}")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rrd", type=Path, help="a timeline (.rrd)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="the PNG to write")
    parser.add_argument("--time", type=float, default=None, help="seconds on --timeline")
    parser.add_argument("--frame", type=int, default=None, help="frame number instead")
    parser.add_argument("--timeline", default="time", help="a duration timeline (time)")
    parser.add_argument("--view", default=None,
                        help="only the view whose name contains this (e.g. '3D', 'camera')")
    args = parser.parse_args(argv)
    try:
        out = screenshot(args.rrd, args.output, time_s=args.time, frame=args.frame,
                         timeline=args.timeline, view=args.view)
    except ScreenshotError as err:
        print(f"screenshot: {err}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
