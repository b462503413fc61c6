"""The noise spectra: the estimators on known processes, and the realistic profile against
the real Xsens and OpenPose recordings (../shared/data; skipped without it)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA

from fgposer.geometry import exp_so3, matrix_to_quat_wxyz
from fgposer.sim.noise import ar1_unit_noise, lowpass_unit_noise
from fgposer.sim.noise_spectrum import (
    ar1_fit,
    detector_error_autocorrelation,
    detector_white_px,
    orientation_white_deg,
)

ROOT = Path(__file__).resolve().parents[1]
LAGS = (1, 2, 3, 5, 10)


def test_orientation_white_part_of_a_turning_sensor():
    """White rotation noise on a smooth turn: the bound finds the noise, not the turn."""
    rng = np.random.default_rng(0)
    t = np.arange(3000) / 100.0
    smooth = np.stack([0.8 * np.sin(1.3 * t), 0.3 * np.cos(0.7 * t), 0.5 * t], -1)
    sigma_deg = 0.05
    R = exp_so3(smooth) @ exp_so3(np.deg2rad(sigma_deg) * rng.standard_normal((len(t), 3)))
    assert orientation_white_deg(matrix_to_quat_wxyz(R)) == pytest.approx(sigma_deg, rel=0.1)
    assert orientation_white_deg(matrix_to_quat_wxyz(exp_so3(smooth))) < 1e-3


def test_ar1_process_is_recovered():
    rng = np.random.default_rng(1)
    white = rng.standard_normal((20000, 4, 2))
    share, tau = 0.25, 5.0
    x = np.sqrt(1 - share) * ar1_unit_noise(white, tau, 0) + np.sqrt(share) * rng.standard_normal(
        white.shape)
    x[rng.random(x.shape[:2]) < 0.05] = np.nan  # missed detections
    ac = detector_error_autocorrelation(x + 7.0, LAGS)  # a constant bias is removed
    rho, c = ar1_fit(LAGS, ac)
    assert rho == pytest.approx(np.exp(-1 / tau), abs=0.01)
    assert 1 - c == pytest.approx(share, abs=0.03)
    np.testing.assert_allclose(np.nanstd(x, axis=0), 1.0, atol=0.05)


def test_lowpass_noise_has_unit_variance_and_a_gaussian_autocorrelation():
    x = lowpass_unit_noise(np.random.default_rng(2).standard_normal((8, 30000)), 6.0, 1)
    assert np.std(x) == pytest.approx(1.0, rel=0.03)
    for lag in (1, 6, 12):
        assert np.mean(x[:, :-lag] * x[:, lag:]) == pytest.approx(np.exp(-lag**2 / 144), abs=0.03)
    white = np.ones(5)
    assert lowpass_unit_noise(white, 0.2, 0) is white  # below half a sample: white


def test_detector_white_px_ignores_smooth_motion():
    t = np.arange(600)[:, None, None] / 60.0
    uv = 300 + 100 * np.sin(2 * t) + np.random.default_rng(3).normal(0, 2.0, (600, 3, 2))
    np.testing.assert_allclose(detector_white_px(uv), 2.0, rtol=0.12)


def test_too_short_a_track_is_refused():
    with pytest.raises(ValueError, match="longer than 10 frames"):
        detector_error_autocorrelation(np.zeros((8, 2, 2)), LAGS)


@pytest.mark.skipif(not (SHARED_DATA / "opensense").is_dir()
                    or not (SHARED_DATA / "pose2sim").is_dir(),
                    reason=f"real Xsens / OpenPose recordings not found under {SHARED_DATA}")
def test_realistic_profile_matches_the_real_spectra():
    """tools/noise_report.py: the simulated walk's error autocorrelation follows OpenPose's
    on real footage, and its IMUs are as smooth sample to sample as a real MTw walking."""
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "noise_report.py"),
                          "--data", str(SHARED_DATA)], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout
    real_take = [float(line.split("whole take ")[1]) for line in out.splitlines()
                 if "whole take" in line]
    assert len(real_take) == 8 and max(real_take) < 0.01
    real_ac = np.mean([[float(v) for v in line.split(": ")[-1].split()]
                       for line in out.splitlines() if "error autocorrelation at lags" in line],
                      axis=0)
    sim = out.splitlines()[-1]
    sim_ac = np.array([float(v) for v in
                       sim.split("error autocorrelation ")[1].split(";")[0].split()])
    np.testing.assert_allclose(sim_ac[:5], real_ac[:5], atol=0.08)
    sim_imu = float(sim.split("IMU white <= ")[1].split(" deg")[0])
    assert sim_imu < 2 * max(real_take)
