"""Noise profiles for the sensor simulator, loaded from ``configs/noise/*.toml``.

A profile has an ``[imu]`` and a ``[keypoints]`` table; every key has a default (the clean,
noiseless case), so a profile file only names what it changes. Units are in the key names.
Shipped profiles: ``clean`` (no noise), ``realistic`` (consumer IMUs and an OpenPose-class
detector, with the figures cited in configs/noise/realistic.toml) and ``harsh``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from scipy.ndimage import convolve1d

from fgposer.config import (
    ConfigTable,
    available_configs,
    dataclass_from_table,
    load_config,
    shipped_config,
)


@dataclass(frozen=True)
class ImuNoise:
    """IMU error model (per sensor unless said otherwise)."""

    rate_hz: float = 60.0
    # Orientation: noise about the sensor's tilt axes and about vertical (deg, 1 sigma).
    tilt_noise_deg: float = 0.0
    heading_noise_deg: float = 0.0
    # Its spectrum: 0 is white (independent per sample); else band-limited, white noise
    # smoothed by a Gaussian kernel of this standard deviation (s), as an AHRS filter's output
    # is (see :func:`lowpass_unit_noise`). The RMS stays the two figures above.
    orientation_noise_tau_s: float = 0.0
    # Sample-to-sample white noise on top of that, about each of the three axes (deg, 1 sigma).
    orientation_white_deg: float = 0.0
    # Slow heading drift: a random walk of the heading error (deg per sqrt(s)).
    heading_drift_deg_per_sqrt_s: float = 0.0
    # Magnetic disturbances: episodes (Poisson, per minute) during which the heading error
    # rises to +-magnitude and returns (a raised-cosine bump of the given duration).
    disturbance_rate_per_min: float = 0.0
    disturbance_duration_s: float = 4.0
    disturbance_magnitude_deg: float = 0.0
    # Shared heading offset between the IMU system's world and ours: uniform in +-max (deg).
    heading_offset_max_deg: float = 180.0
    # The layout's reference sensor is strapped along its bone's axes within this (deg, 1
    # sigma per axis); every other sensor's mounting is uniformly random.
    reference_mounting_jitter_deg: float = 0.0
    # Accelerometer: white noise (m/s^2, 1 sigma per axis per sample) and a constant bias per
    # sensor and axis (m/s^2, 1 sigma).
    acc_noise_m_s2: float = 0.0
    acc_bias_m_s2: float = 0.0
    # IMU clock minus camera clock (ms): the IMU streams' timestamps are shifted by this.
    clock_offset_ms: float = 0.0


@dataclass(frozen=True)
class KeypointNoise:
    """2D detector error model.

    Pixel noise per axis is ``noise_scale * kappa_k * s`` with kappa_k = 2 sigma_k the
    keypoint's OKS constant and s the square root of the person's projected box area (px),
    so that noise grows with the person's image size the way OKS measures it.
    """

    noise_scale: float = 0.0
    # Its spectrum: 0 is white (independent per frame); else the pixel error is the sum of an
    # AR(1) process of this correlation time (s) and a white part carrying noise_white_share
    # of the variance (see :func:`ar1_unit_noise`). The RMS stays noise_scale's.
    noise_tau_s: float = 0.0
    noise_white_share: float = 0.0
    # Self-occluded keypoints (behind another body part, seen from the camera).
    occluded_noise_factor: float = 1.0
    conf_visible_mean: float = 1.0
    conf_visible_std: float = 0.0
    conf_occluded_mean: float = 1.0
    conf_occluded_std: float = 0.0
    # Per keypoint and frame: a random jump of up to outlier_jump_scale * s px, confident.
    outlier_rate: float = 0.0
    outlier_jump_scale: float = 0.3
    # Per frame: the detector swaps the left and right side of the body (all pairs at once).
    swap_rate: float = 0.0
    # Per keypoint and frame: not detected (conf 0).
    miss_rate: float = 0.0
    # Per frame: no person detected at all.
    no_detection_rate: float = 0.0
    rate_hz: float = 60.0  # camera frame rate (TotalCapture's, as in the paper)


@dataclass(frozen=True)
class NoiseProfile:
    name: str
    imu: ImuNoise
    keypoints: KeypointNoise


def available_noise_profiles() -> list[str]:
    """Names of the shipped noise profiles (``configs/noise/*.toml``), sorted."""
    return available_configs("noise")


def _section(cls, table: ConfigTable):
    section = dataclass_from_table(cls, table)
    if section.rate_hz <= 0:
        table.fail("rate_hz", f"expected a positive rate, got {section.rate_hz}")
    for f in fields(cls):
        value = getattr(section, f.name)
        if f.name.endswith("_rate") and value > 1:
            table.fail(f.name, f"expected a probability in [0, 1], got {value}")
        if f.name.endswith("_tau_s") and not 0 <= value < math.inf:
            table.fail(f.name, f"expected a time >= 0 s (0 for white noise), got {value}")
        if f.name.endswith("_share") and not 0 <= value <= 1:
            table.fail(f.name, f"expected a share of the variance in [0, 1], got {value}")
    return section


def lowpass_unit_noise(white: np.ndarray, tau_samples: float, axis: int) -> np.ndarray:
    """Band-limited noise of unit variance from standard normal draws ``white``.

    The draws are convolved along ``axis`` (circularly, so that every sample has the same
    variance) with a Gaussian kernel of standard deviation ``tau_samples`` (samples), scaled
    so that the sum of its squares is 1. Its autocorrelation at lag L is exp(-L² / (4 tau²)):
    smooth at the sample scale, which an AR(1) process (white innovations) is not. ``tau``
    below half a sample returns the draws unchanged (white noise).
    """
    if tau_samples < 0.5:
        return white
    half = int(np.ceil(4.0 * tau_samples))
    lags = np.arange(-half, half + 1)
    kernel = np.exp(-0.5 * (lags / tau_samples) ** 2)
    kernel /= np.sqrt(np.sum(kernel**2))
    return convolve1d(white, kernel, axis=axis, mode="wrap")


def ar1_unit_noise(white: np.ndarray, tau_samples: float, axis: int) -> np.ndarray:
    """A stationary AR(1) process of unit variance from standard normal draws ``white``:
    x[0] = w[0], x[t] = rho x[t-1] + sqrt(1 - rho²) w[t] along ``axis``, rho = exp(-1/tau)
    (tau in samples; 0 returns the draws unchanged). Its autocorrelation is rho^L."""
    from scipy.signal import lfilter  # here: importing scipy.signal costs ~3.6 s
    if tau_samples <= 0:
        return white
    rho = np.exp(-1.0 / tau_samples)
    w = np.moveaxis(white, axis, 0)
    x = np.empty_like(w)
    x[0] = w[0]
    if len(w) > 1:
        x[1:], _ = lfilter([np.sqrt(1.0 - rho * rho)], [1.0, -rho], w[1:], axis=0,
                           zi=rho * w[0][None])
    return np.moveaxis(x, 0, axis)


def load_noise_profile(name_or_path: str | Path) -> NoiseProfile:
    """Load a shipped profile by name (see :func:`available_noise_profiles`) or a TOML file
    by path. ConfigError naming the file, the table and the key for an unknown key, a wrong
    kind or a value out of range."""
    path = shipped_config("noise", name_or_path, "noise profile")
    top = load_config(path)
    name = top.get("name", str, path.stem)
    top.expect("imu", "keypoints")
    top.finish()
    imu = _section(ImuNoise, top.table("imu", {}))
    keypoints = _section(KeypointNoise, top.table("keypoints", {}))
    return NoiseProfile(name=name, imu=imu, keypoints=keypoints)
