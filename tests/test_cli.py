"""Smoke tests of the real command line, run as a user runs it."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import fgposer_in_process


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fgposer", *args], capture_output=True,
                          text=True, timeout=120)


def test_info_prints_versions_and_body_model():
    out = run("info")
    assert out.returncode == 0, out.stderr
    assert "gtsam" in out.stdout and "22 joints, 47 joint DoF + 6 root DoF" in out.stdout
    assert "l_knee" in out.stdout and "flexion [-5, 140]" in out.stdout


def test_info_json():
    out = run("info", "--json", "--height", "1.6")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["body"]["dof"] == 47 and doc["body"]["height_m"] == 1.6
    assert doc["body"]["sensor_layouts"] == {"totalcapture13": 13, "sparse6": 6}


def test_bad_argument_is_one_clear_line():
    out = run("info", "--height", "9")
    assert out.returncode == 2
    assert out.stderr.strip() == ("fgposer info: error: height_m: expected a standing height "
                                  "in metres (0.5-2.5), got 9.0")


def test_console_script_is_installed():
    script = shutil.which("fgposer", path=str(Path(sys.executable).parent))
    assert script is not None, "pip install . should install the fgposer console script"
    out = subprocess.run([script, "--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.startswith("fgposer ")


def test_simulate_then_inspect(tmp_path):
    out = tmp_path / "rec"
    done = run("simulate", "--duration", "7", "--cameras", "2", "--noise", "harsh",
               "--sensors", "sparse6", "--seed", "4", "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert "6 IMUs (sparse6), 2 camera(s), noise harsh, seed 4" in done.stdout
    shown = run("inspect", str(out))
    assert shown.returncode == 0, shown.stderr
    assert "IMUs (6):" in shown.stdout and "cam1" in shown.stdout
    assert "detection rate" in shown.stdout and "outliers" in shown.stdout
    again = run("simulate", "--duration", "7", "-o", str(out))
    assert again.returncode == 2 and "already there" in again.stderr


def test_inspect_names_a_broken_recording(tmp_path):
    (tmp_path / "recording.toml").write_text("format_version = 1\nname = 'x'\n[subject\n")
    shown = run("inspect", str(tmp_path))
    assert shown.returncode == 2
    assert "recording.toml" in shown.stderr and "Traceback" not in shown.stderr


def test_run_writes_poses_flags_and_metrics(tmp_path):
    rec = tmp_path / "rec"
    assert run("simulate", "--duration", "7", "--seed", "2", "-o", str(rec)).returncode == 0
    out = tmp_path / "out"
    # --no-rrd: the timeline is test_run_writes_a_timeline_unless_asked_not_to's
    done = run("run", str(rec), "--method", "full", "--no-rrd", "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert "global MPJPE cm" in done.stdout and "calibrated: hold" in done.stderr
    assert "frame/s" in done.stderr  # the progress bar
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["method"] == "full" and "smoothed" not in doc
    assert doc["online"]["jitter_true_m_s3"] > 0  # the motion's own jitter, beside ours
    # the contact state against the truth's contacts
    assert 0.5 < doc["contact"]["precision"] <= 1 and 0.3 < doc["contact"]["recall"] <= 1
    assert set(doc["contact"]["paper"]) == {"precision", "recall", "true_rate", "est_rate"}
    for name in ("poses.npz", "poses_online.csv", "frames.csv", "calibration.json"):
        assert (out / name).is_file()
    # the refusals below run in this process (fgposer_in_process: the same main, its exit
    # code and stderr, without a new interpreter's ~5 s); the runs above and below are real
    bad = fgposer_in_process("run", str(rec), "--method", "nonsense", "-o", str(out))
    assert bad.returncode == 2 and "unknown method 'nonsense'" in bad.stderr
    # a second run into it is refused before any work, unless --overwrite: then it replaces
    # the first whole (fixed-lag's smoothed poses, then none again)
    again = fgposer_in_process("run", str(rec), "--method", "fixed-lag", "--no-rrd", "-o",
                               str(out))
    assert again.returncode == 2 and "pass --overwrite to replace it" in again.stderr
    assert "calibrated" not in again.stderr
    done = run("run", str(rec), "--method", "fixed-lag", "--no-rrd", "-o", str(out),
               "--overwrite", "--uncertainty")
    assert done.returncode == 0, done.stderr
    assert (out / "poses_smoothed.csv").is_file()
    # --uncertainty: the root's covariance and its sigma, and what it cost
    assert "root position sigma (smoothed" in done.stdout
    assert "root_sigma_cm" in (out / "frames.csv").read_text().splitlines()[0].split(",")
    assert "uncertainty_ms_median" in json.loads((out / "metrics.json").read_text())["speed"]
    # a per-frame method again (imu-only, the cheapest): no smoothed poses, no sigma
    assert run("run", str(rec), "--method", "imu-only", "--no-rrd", "-o", str(out),
               "--overwrite").returncode == 0
    assert not (out / "poses_smoothed.csv").exists()
    assert "root_sigma_cm" not in (out / "frames.csv").read_text().splitlines()[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "rec"]  # no staging left
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    refused = fgposer_in_process("run", str(rec), "--method", "full", "-o", str(mine))
    assert refused.returncode == 2 and "is not an fgposer run output" in refused.stderr
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]


def test_demo_runs_three_methods(tmp_path):
    # 6 s: the shortest walk (its hold, the stamp and the first steps)
    done = run("demo", "--duration", "6", "-o", str(tmp_path / "demo"))
    assert done.returncode == 0, done.stderr
    for method in ("imu-only", "full", "fixed-lag"):
        assert method in done.stdout
        assert (tmp_path / "demo" / method / "metrics.json").is_file()
    assert (tmp_path / "demo" / "recording" / "recording.toml").is_file()


def test_run_writes_a_timeline_unless_asked_not_to(tmp_path):
    rec = tmp_path / "rec"
    assert run("simulate", "--duration", "6", "--seed", "3", "-o", str(rec)).returncode == 0
    # imu-only (the cheapest method) where the test is about the timeline, not the method
    with_rrd = run("run", str(rec), "--method", "imu-only", "-o", str(tmp_path / "a"))
    assert with_rrd.returncode == 0, with_rrd.stderr
    assert (tmp_path / "a" / "timeline.rrd").is_file() and "rerun " in with_rrd.stdout
    without = run("run", str(rec), "--method", "imu-only", "--no-rrd", "-o",
                  str(tmp_path / "b"))
    assert without.returncode == 0 and not (tmp_path / "b" / "timeline.rrd").exists()
    both = run("compare", str(rec), "--methods", "imu-only,fixed-lag", "-o",
               str(tmp_path / "c"))
    assert both.returncode == 0, both.stderr
    assert "fixed-lag" in both.stdout and (tmp_path / "c" / "timeline.rrd").is_file()
    missing = fgposer_in_process("view", str(tmp_path / "b"))
    assert missing.returncode == 2 and "no timeline here" in missing.stderr


def test_user_mistakes_bugs_and_interrupts_are_told_apart(monkeypatch, capsys):
    """FgposerError: one line, exit 2; any other exception is a bug: its traceback and a
    request for a report, exit 1; Ctrl-C: one line, exit 130; a closed pipe: quiet."""
    from fgposer import cli
    from fgposer.cli import info
    from fgposer.errors import FgposerError

    def failing(exc):
        def command(args):
            raise exc
        return command

    cases = [(FgposerError("rec/recording.toml: field 'x': expected y"), 2, "error: rec/"),
             (FileNotFoundError("nowhere.toml"), 2, "error: nowhere.toml"),
             (ZeroDivisionError("a bug"), 1, "this is a bug in fgposer"),
             (KeyboardInterrupt(), 130, "interrupted")]
    for exc, code, needle in cases:
        monkeypatch.setattr(info, "run", failing(exc))
        assert cli.main(["info"]) == code
        err = capsys.readouterr().err
        assert needle in err, err
        assert ("Traceback" in err) == (code == 1), err
        if code in (2, 130):
            assert len(err.strip().splitlines()) == 1


def test_info_piped_to_head_is_not_an_error():
    done = subprocess.run(f"{sys.executable} -m fgposer info | head -1", shell=True,
                          capture_output=True, text=True, timeout=120)
    assert done.stdout.startswith("fgposer ") and "Traceback" not in done.stderr


def test_fgposer_warnings_are_one_line_and_others_are_left_alone(capsys):
    import warnings

    from fgposer import viz
    from fgposer.cli.common import one_line_warning

    calls = []
    show = one_line_warning("run", lambda *a: calls.append(a))
    show(RuntimeWarning("camera cam0: its video x.mp4 is not there"), RuntimeWarning,
         viz.__file__, 1)
    assert capsys.readouterr().err == ("fgposer run: warning: camera cam0: its video x.mp4 is "
                                       "not there\n")
    show(UserWarning("numpy's"), UserWarning, warnings.__file__, 1)
    assert len(calls) == 1  # Python's own display, as it was
