"""A user's mistake is one line on stderr and exit code 2, found before any work where it can
be, never a traceback; outputs are never mixed with an earlier one's."""

import subprocess
import sys

import numpy as np
import pytest
from conftest import fgposer_in_process as fgposer

from fgposer.recording import ImuStream, Recording, Subject, save_recording


def one_line_error(done, *needles):
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    out = tmp_path_factory.mktemp("mistakes") / "rec"
    assert fgposer("simulate", "--duration", "7", "-o", str(out)).returncode == 0
    return out


@pytest.mark.parametrize("args, needle", [
    (("--duration", "inf"), "duration_s: expected a positive number, got inf"),
    (("--duration", "1e7"), "expected at most 3600 s"),
    (("--duration", "nan"), "expected a positive number"),
    (("--cameras", "-1"), "--cameras -1: expected a number of cameras"),
    (("--cameras", "1000"), "expected a number of cameras, 0-16"),
])
def test_simulate_bounds_are_checked_before_allocating(args, needle, tmp_path):
    one_line_error(fgposer("simulate", *args, "-o", str(tmp_path / "x")), needle)
    assert not (tmp_path / "x").exists()


def test_simulate_into_a_recording_names_the_flag(rec):
    one_line_error(fgposer("simulate", "--duration", "7", "-o", str(rec)),
                   "pass --overwrite to replace it")


def test_a_nan_clock_offset(rec, tmp_path):
    one_line_error(fgposer("run", str(rec), "--clock-offset-ms", "nan", "-o",
                           str(tmp_path / "o")), "--clock-offset-ms nan: expected")


def test_outputs_are_checked_before_the_estimate(rec, tmp_path):
    (tmp_path / "file").write_text("x")
    done = fgposer("run", str(rec), "-o", str(tmp_path / "file" / "out"))
    one_line_error(done, "is a file, not a folder")
    assert "calibrated" not in done.stderr  # refused before any work
    one_line_error(fgposer("run", str(rec), "-o", str(tmp_path / "file")),
                   "exists and is not an fgposer run output")
    one_line_error(fgposer("compare", str(rec), "--methods", ",", "-o", str(tmp_path / "c")),
                   "--methods ','")


def test_export_needs_overwrite_for_an_existing_file(rec, tmp_path):
    run_dir = tmp_path / "run"
    # imu-only, the cheapest method: the test is about the export, not the estimate
    assert fgposer("run", str(rec), "--method", "imu-only", "--no-rrd", "-o",
                   str(run_dir)).returncode == 0
    target = tmp_path / "walk.bvh"
    assert fgposer("export", str(run_dir), "--format", "bvh", "-o", str(target)).returncode == 0
    before = target.read_bytes()
    one_line_error(fgposer("export", str(run_dir), "--format", "bvh", "-o", str(target)),
                   "pass --overwrite")
    assert target.read_bytes() == before
    assert fgposer("export", str(run_dir), "--format", "bvh", "-o", str(target),
                   "--overwrite").returncode == 0


def test_inspect_a_one_sample_recording(tmp_path):
    imu = ImuStream("pelvis", np.array([0.0]), np.array([[1.0, 0, 0, 0]]),
                    np.array([[0.0, 0.0, 9.81]]))
    save_recording(Recording("one", Subject(1.75), {"pelvis": imu}), tmp_path / "one")
    done = fgposer("inspect", str(tmp_path / "one"))
    assert done.returncode == 0 and "one sample: no rate" in done.stdout, done.stderr
    one_line_error(fgposer("run", str(tmp_path / "one"), "-o", str(tmp_path / "o")),
                   "no still hold")


def test_a_closed_pipe_is_not_an_error(rec):
    for command in (f"{sys.executable} -m fgposer info", f"{sys.executable} -m fgposer inspect "
                    f"{rec}"):
        done = subprocess.run(f"{command} | head -n 1", shell=True, capture_output=True,
                              text=True)
        assert done.returncode == 0 and done.stderr == "", done.stderr


def test_view_without_a_display_says_so(rec, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_SOCKET", raising=False)
    (tmp_path / "t.rrd").write_bytes(b"")
    one_line_error(fgposer("view", str(tmp_path / "t.rrd")), "no display")


def test_camera_names_a_recording_refuses_are_renamed(tmp_path):
    toml = tmp_path / "Calib.toml"
    toml.write_text('[cam_a]\nname = "cam 01"\nsize = [1920.0, 1080.0]\n'
                    'matrix = [[1000.0, 0.0, 960.0], [0.0, 1000.0, 540.0], [0.0, 0.0, 1.0]]\n'
                    'distortions = [0.0, 0.0, 0.0, 0.0]\nrotation = [1.2, -1.2, 1.2]\n'
                    'translation = [0.0, 1.0, 4.0]\nfisheye = false\n')
    done = fgposer("simulate", "--duration", "7", "--cameras", str(toml), "-o",
                   str(tmp_path / "sim"))
    assert done.returncode == 0, done.stderr
    from fgposer.recording import load_recording

    (name,) = load_recording(tmp_path / "sim").cameras
    assert name.replace("_", "").isalnum()
