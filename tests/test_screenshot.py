"""tools/screenshot.py: a timeline rendered headless by the real viewer (Xvfb, Mesa's lavapipe).
Skipped, with the reason, where those system packages are not installed."""

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from fgposer import viz

TOOLS = Path(__file__).resolve().parents[1] / "tools"
sys.path.insert(0, str(TOOLS))
from screenshot import missing_packages  # noqa: E402

MISSING = missing_packages()


@pytest.mark.skipif(MISSING is not None, reason=f"no headless viewer here: {MISSING}")
def test_a_timeline_renders_to_a_png_with_the_methods_colours(estimates, tmp_path):
    rec, (full, fixed) = estimates
    rrd = viz.write_timeline(tmp_path / "timeline.rrd", rec, [full, fixed])
    out = tmp_path / "shot.png"
    done = subprocess.run([sys.executable, str(TOOLS / "screenshot.py"), str(rrd), "-o",
                           str(out), "--time", "3.0", "--view", "3D"],
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-2000:]
    image = cv2.imread(str(out))
    assert image is not None and image.shape[0] > 200 and image.shape[1] > 300
    # the 3D view draws both methods: pixels near each method's colour are there
    rgb = image[..., ::-1].reshape(-1, 3).astype(int)
    for method in ("full", "fixed-lag"):
        near = np.abs(rgb - np.array(viz.COLORS[method])).sum(axis=1) < 60
        assert near.sum() > 50, method


def test_a_missing_file_is_one_line_and_exit_2(tmp_path):
    done = subprocess.run([sys.executable, str(TOOLS / "screenshot.py"),
                           str(tmp_path / "none.rrd"), "-o", str(tmp_path / "x.png")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "screenshot:" in done.stderr


@pytest.mark.skipif(MISSING is not None, reason=f"no headless viewer here: {MISSING}")
def test_a_file_that_is_not_a_timeline_is_exit_2_and_no_picture(tmp_path):
    bad = tmp_path / "notes.rrd"
    bad.write_text("not a recording")
    done = subprocess.run([sys.executable, str(TOOLS / "screenshot.py"), str(bad), "-o",
                           str(tmp_path / "x.png")], capture_output=True, text=True,
                          timeout=180)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "screenshot: " in done.stderr and "no recording in it" in done.stderr
    assert not (tmp_path / "x.png").exists()
