"""How fast real sensor errors change: the figures behind the noise profiles' spectra.

A profile's RMS figures (configs/noise/realistic.toml) come from datasheets and papers; they
do not say how the error is spread over time, and that decides how much the estimate shakes
(its jitter, a third derivative) and how much of the error a window can average away. Two
real recordings in ``../shared/data`` show it (docs/simulation.md, "Noise spectra"):

- :func:`orientation_white_deg`: the sample-to-sample white part of an AHRS's orientation
  output. White noise of sigma per axis makes the second difference of the orientation's
  increments (the third difference of the orientation) have a standard deviation of
  sqrt(20) sigma, while a smooth error or motion contributes (angular jerk) dt³, which is
  small at 100 Hz. A robust spread (1.4826 MAD) of that third difference over sqrt(20) is an
  upper bound on the white part, taken over a still stretch or a whole take.
- :func:`detector_error_autocorrelation`: the autocorrelation over frames of a 2D detector's
  error, detections minus the reprojection of a multi-view triangulation (its constant bias
  per keypoint removed), and :func:`detector_white_px`, the third-difference bound of the
  detections' white part.

Plain numpy; the readers are fgposer's own (``fgposer.io``).
"""

from __future__ import annotations

import warnings

import numpy as np

from fgposer.geometry import log_so3, quat_wxyz_to_matrix

_MAD_TO_SIGMA = 1.4826  # sigma of a normal distribution per median absolute deviation
_THIRD_DIFFERENCE_GAIN = np.sqrt(20.0)  # std of the 3rd difference of unit white noise


def _robust_sigma(x: np.ndarray, axis: int = 0) -> np.ndarray:
    with warnings.catch_warnings():  # a keypoint never detected has no spread: NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return _MAD_TO_SIGMA * np.nanmedian(np.abs(x - np.nanmedian(x, axis=axis)), axis=axis)


def orientation_white_deg(quat_wxyz: np.ndarray) -> float:
    """Upper bound (deg, 1 sigma per axis) on the white part of an orientation stream (N, 4),
    from the third difference of its rotation (the second difference of its body-frame
    increments); the mean over the three axes."""
    R = quat_wxyz_to_matrix(np.asarray(quat_wxyz, dtype=float))
    increments = log_so3(np.swapaxes(R[:-1], -1, -2) @ R[1:])  # (N-1, 3) rad
    third = np.diff(increments, n=2, axis=0)
    return float(np.rad2deg(_robust_sigma(third).mean() / _THIRD_DIFFERENCE_GAIN))


def detector_white_px(uv_px: np.ndarray) -> np.ndarray:
    """Upper bound (px, 1 sigma per axis) on the white part of each keypoint's detections,
    uv (F, K, 2) with NaN where undetected: the third-difference spread per keypoint, the mean
    of the two axes, (K,)."""
    third = np.diff(np.asarray(uv_px, dtype=float), n=3, axis=0)
    return _robust_sigma(third).mean(axis=-1) / _THIRD_DIFFERENCE_GAIN


def detector_error_autocorrelation(error_px: np.ndarray, lags: tuple[int, ...]) -> np.ndarray:
    """Mean autocorrelation of a detector's error (F, K, 2) px (NaN where undetected) at
    each lag (frames), over the pairs of frames both detected; each keypoint axis' own mean
    (the constant bias) and spread are removed first."""
    x = np.asarray(error_px, dtype=float).reshape(len(error_px), -1)
    with np.errstate(all="ignore"):
        x = (x - np.nanmean(x, axis=0)) / np.nanstd(x, axis=0)
    if len(x) <= max(lags) or not np.isfinite(x).any():
        raise ValueError(f"detector_error_autocorrelation: expected a detected track longer "
                         f"than {max(lags)} frames, got {len(x)} frames")
    return np.array([np.nanmean(x[:-lag] * x[lag:]) for lag in lags])


def ar1_fit(lags: tuple[int, ...], autocorrelation: np.ndarray) -> tuple[float, float]:
    """Fit c rho^L to an autocorrelation (least squares in log): (rho per frame, c), where
    1 - c is the white share of the variance. Lags with a non-positive value are left out."""
    lags_a = np.asarray(lags, dtype=float)
    keep = autocorrelation > 0
    slope, intercept = np.polyfit(lags_a[keep], np.log(autocorrelation[keep]), 1)
    return float(np.exp(slope)), float(np.exp(intercept))
