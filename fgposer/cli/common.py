"""What the ``fgposer`` commands share: the parent parsers of the options repeated across
commands (the calibration hints, the method and its lag, -o with --overwrite, the rerun
viewer), the error and exit-code handling (a user's mistake is one line and exit code 2)
and the printing helpers. Parsing and printing only; the library computes (docs/design.md,
"Code layout")."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import warnings
from pathlib import Path

import numpy as np

from fgposer.errors import FgposerError

# the calibration hints: each command names the ones it takes, in its order, with its help
POSE_CHOICES = ("auto", "tpose", "npose")
_HINTS = {
    "--clock-offset-ms": {"type": float, "metavar": "MS"},
    "--reference": {"metavar": "SENSOR"},
    "--pose": {"choices": POSE_CHOICES},
    "--heading-axis": {"metavar": "AXIS"},
}


def parent() -> argparse.ArgumentParser:
    """An empty parent parser (``parents=[...]`` of a command's parser)."""
    return argparse.ArgumentParser(add_help=False)


def calibration_hints(*options: tuple[str, str | None],
                      pose_choices: tuple[str, ...] = POSE_CHOICES) -> argparse.ArgumentParser:
    """The calibration hints (--clock-offset-ms, --reference, --pose, --heading-axis) as a
    parent parser: ``options`` are (flag, help) in the order the command shows them."""
    hints = parent()
    for flag, text in options:
        if flag not in _HINTS:
            raise ValueError(f"{flag}: not a calibration hint ({', '.join(_HINTS)})")
        spec = dict(_HINTS[flag], choices=pose_choices) if flag == "--pose" else _HINTS[flag]
        hints.add_argument(flag, help=text, **spec)
    return hints


def method_options(method_help: str | None = None, lag_help: str | None = None,
                   method: bool = True) -> argparse.ArgumentParser:
    """--method (default fixed-lag) and --lag L as a parent parser; ``method=False``: --lag
    alone (compare names its methods with --methods)."""
    options = parent()
    if method:
        options.add_argument("--method", default="fixed-lag", help=method_help)
    options.add_argument("--lag", type=int, metavar="L", help=lag_help)
    return options


def output_options(metavar: str, overwrite_help: str | None = None) -> argparse.ArgumentParser:
    """-o/--output (required) and --overwrite as a parent parser."""
    options = parent()
    options.add_argument("-o", "--output", required=True, metavar=metavar)
    options.add_argument("--overwrite", action="store_true", help=overwrite_help)
    return options


def config_option(metavar: str, text: str) -> argparse.ArgumentParser:
    """--config FILE, the weights TOML, as a parent parser."""
    options = parent()
    options.add_argument("--config", metavar=metavar, help=text)
    return options


def add_viewer(parser: argparse.ArgumentParser, spawn_help: str, connect_help: str) -> None:
    """--spawn or --connect URL: a rerun viewer to stream to (one or the other)."""
    viewer = parser.add_mutually_exclusive_group()
    viewer.add_argument("--spawn", action="store_true", help=spawn_help)
    viewer.add_argument("--connect", metavar="URL", help=connect_help)


def say(text: str) -> None:
    """A line for the user on stderr (stdout is for results)."""
    print(text, file=sys.stderr)


def hz(rate: float | None) -> str:
    """A rate for the user; a stream of one sample has none."""
    return "? Hz (one sample: no rate)" if rate is None else f"{rate:.1f} Hz"


def progress(label: str, unit: str = "frame"):
    from tqdm import tqdm

    bar = None

    def update(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=label, unit=unit, file=sys.stderr,
                       dynamic_ncols=True, leave=True)
        bar.update(done - bar.n)
        if done == total:
            bar.close()

    return update


def metrics_table(rows: list[dict]) -> str:
    lines = [f"{'method':12s} {'global MPJPE cm':>16s} {'smoothed':>9s} {'orient. deg':>12s} "
             f"{'ms/frame':>9s} {'p95':>6s}"]
    for r in rows:
        online = r.get("online", {})
        smoothed = r.get("smoothed", {})
        sm = f"{smoothed['global_mpjpe_cm']:9.1f}" if smoothed else f"{'-':>9s}"
        lines.append(
            f"{r['method']:12s} {online.get('global_mpjpe_cm', float('nan')):16.1f} "
            f"{sm} "
            f"{online.get('orientation_error_deg', float('nan')):12.2f} "
            f"{r['speed']['ms_per_frame_median']:9.2f} {r['speed']['ms_per_frame_p95']:6.2f}")
    return "\n".join(lines)


def print_calibration(calib) -> None:
    """What the calibration found, for the user to check (stderr: stdout is for results)."""
    r = calib.report
    say(f"calibrated: hold {calib.hold_window_s[0]:.2f}-{calib.hold_window_s[1]:.2f} s "
        f"({r.get('hold_source', '?')}); pose {calib.pose}: {r.get('pose_source', '?')}; "
        f"clock offset {1e3 * calib.clock_offset_s:.1f} ms: {r.get('sync_method', 'n/a')}")
    if "calibrated_on_s" in r:
        lo, hi = r["calibrated_on_s"]
        say(f"  calibrated on the take's start, {lo:.2f}-{hi:.2f} s, as live would be")
    heading = r.get("heading_source")
    if heading is not None:
        # the source that decided, why, and each other source's gap and why it was not used
        say(f"  heading: from {r.get('heading_reason', heading)}; {r.get('reference', '?')} "
            f"sensor tilted {r.get('reference_tilt_deg', float('nan')):.0f} deg from z up")
    if r.get("reprojection_rms_px") is not None:
        say(f"  root pose: fitted to camera {r.get('camera')}, reprojection RMS "
            f"{r['reprojection_rms_px']:.1f} px")
    if r.get("body_scales"):
        scales = ", ".join(f"{n} {v:.2f}" for n, v in r["body_scales"].items())
        say(f"  body: fitted to the hold, {r['body_stature_m']:.2f} m tall (given "
            f"{r['given_stature_m']:.2f} m); proportions of the height's: {scales}")
    _print_sensors(r.get("sensors", {}))
    quality = r.get("quality")
    if quality:
        fit = ("" if quality.get("reprojection_rms_px") is None else
               f", camera fit {quality['reprojection_rms_px']:.1f} px RMS "
               f"({100 * quality['reprojection_share']:.1f}% of the image height)")
        say(f"  quality: every IMU still in {100 * quality['hold_still_fraction']:.0f}% of the "
            f"hold, the most moving sensor {quality['hold_motion_deg_max']:.1f}° RMS{fit}: "
            f"{'good' if quality['verdict'] == 'good' else 'DOUBTFUL'}")
    for warning in r.get("warnings", []):
        say(f"warning: {warning}")


def _print_sensors(sensors: dict) -> None:
    """The calibration's table of sensors: segment, tilt, motion in the hold, mounting."""
    if sensors:
        say(f"  {'sensor':10s} {'segment':10s} {'tilt':>5s} {'moved':>6s}  mounting (sensor axes "
            f"on the bone, T-pose frame)")
    for name, v in sensors.items():
        say(f"  {name:10s} {v['segment']:10s} {v['tilt_deg']:4.0f}° {v['hold_motion_deg']:5.1f}°"
            f"  {v['mounting']} ({v['off_axis_deg']:.0f}° off those axes)")


MAX_CLOCK_OFFSET_MS = 3.6e6  # an hour: anything more is a wrong clock, not an offset


def clock_offset_s(args: argparse.Namespace) -> float | None:
    ms = args.clock_offset_ms
    if ms is None:
        return None
    if not (np.isfinite(ms) and abs(ms) <= MAX_CLOCK_OFFSET_MS):
        raise FgposerError(f"--clock-offset-ms {ms!r}: expected the IMU clock minus the camera "
                           f"clock in ms, a finite number within +-{MAX_CLOCK_OFFSET_MS:.0f}")
    return ms / 1e3


def print_health(docs: list[dict]) -> None:
    """Each run's health at the end (metrics doc "health"; docs/estimator.md, "Run health")."""
    from fgposer.estimator.health import health_lines

    for doc in docs:
        for line in health_lines(doc.get("health"), doc["method"] if len(docs) > 1 else None):
            print(line, file=sys.stderr)


def interrupted(estimates, output) -> str | None:
    """The line that says a run was interrupted and what was kept, or None."""
    cut = next((e for e in estimates if e.partial), None)
    if cut is None:
        return None
    return (f"interrupted at frame {len(cut.t_s)} of {cut.frames_total} ({cut.t_s[-1]:.1f} s, "
            f"method {cut.method}): wrote the frames done to {output}, marked partial "
            f"(metrics.json \"partial\": true; frames.csv column partial)")


def host_port(spec: str, option: str) -> tuple[str, int]:
    host, sep, port = spec.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise FgposerError(f"{option} {spec!r}: expected HOST:PORT, e.g. 127.0.0.1:9870")
    return host, int(port)


def recording_cameras(cameras: list) -> list:
    """The cameras with names a recording accepts (letters, digits, _ and -: they become
    TOML keys and file names), renamed where needed, each renaming said on stderr."""
    import re

    from fgposer.camera import Camera

    out = []
    for camera in cameras:
        name = re.sub(r"[^A-Za-z0-9_-]", "_", camera.name) or "camera"
        if name != camera.name:
            print(f"note: camera {camera.name!r} is named {name!r} (recordings name cameras "
                  f"with letters, digits, _ and - only)", file=sys.stderr)
            camera = Camera.from_dict({**camera.to_dict(), "name": name}, f"camera {name}")
        out.append(camera)
    names = [c.name for c in out]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise FgposerError(f"cameras: the names {', '.join(twice)} are given to two cameras; "
                           f"expected one name per camera")
    return out


# what a path the user gave can do wrong: their mistake, not a bug
PATH_ERRORS = (FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError,
               PermissionError)


def one_line_warning(command: str, default):
    """``warnings.showwarning`` for the CLI: fgposer's own warnings as one line each
    ("fgposer run: warning: ..."), other libraries' as Python shows them."""
    package = str(Path(__file__).resolve().parents[1])  # fgposer/, not fgposer/cli/

    def show(message, category, filename, lineno, file=None, line=None):
        if str(Path(filename).resolve()).startswith(package):
            print(f"fgposer {command}: warning: {message}", file=file or sys.stderr)
        else:
            default(message, category, filename, lineno, file, line)

    return show


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would be, so that both stop a run the same clean way."""


def _terminate(signum, frame) -> None:
    raise Terminated()


def run_command(args: argparse.Namespace) -> int:
    """Run the parsed command (``args.func``). A user's mistake (``FgposerError``, a path
    that is missing, taken or not writable) is one line on stderr and exit code 2; Ctrl-C
    (or SIGTERM) is one line and 130 (outputs are written whole at the end, so nothing
    half-written is left); anything else is a bug: its traceback, and a line asking for a
    report, exit code 1."""
    previous = signal.signal(signal.SIGTERM, _terminate)
    shown = warnings.showwarning
    warnings.showwarning = one_line_warning(args.command, shown)
    try:
        return args.func(args)
    except (FgposerError, *PATH_ERRORS) as err:
        print(f"fgposer {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fgposer {args.command}: interrupted; no output was written (an earlier "
              f"output there is as it was)", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (piped to head): not an error
        # what Python's docs advise: point stdout at devnull so the exit flush is quiet
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception:
        import traceback

        traceback.print_exc()
        print(f"fgposer {args.command}: this is a bug in fgposer, not a mistake in what you "
              f"gave it; please report it with the command and the traceback above",
              file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
        warnings.showwarning = shown


class Parents:
    """The shared parent parsers and option groups, handed to each command's
    ``add_parser(subparsers, parents)``: each command gives its own help texts."""

    hints = staticmethod(calibration_hints)
    method = staticmethod(method_options)
    output = staticmethod(output_options)
    config = staticmethod(config_option)
    parent = staticmethod(parent)
    viewer = staticmethod(add_viewer)
