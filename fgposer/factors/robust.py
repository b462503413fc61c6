"""Cauchy robust loss per measurement inside a stacked factor, exactly as GTSAM does it.

GTSAM's ``noiseModel.Robust(Cauchy(k), base)`` on whitened residual e (one measurement):

- error: rho(|e|) = (k^2 / 2) log(1 + |e|^2 / k^2)
- linearisation: rows and Jacobian scaled by sqrt(w(|e|)), w = 1 / (1 + |e|^2 / k^2)

A stacked factor holds many measurements, each with its own weight, so the reweighting is
done here: when Jacobians are wanted the factor returns sqrt(w) e and sqrt(w) J, so the
linear system GTSAM builds is the one its Robust model would build; otherwise it returns a
residual whose half squared norm is rho(|e|), so that ``factor.error`` is the robust cost.

The paper's term lambda * log(1 + a |r|^2) maps onto this with k = sqrt(2 lambda) and
sigma = 1 / (k sqrt(a)) (docs/design.md §4): :func:`cauchy_sigma`.
"""

from __future__ import annotations

import numpy as np


def cauchy_k(lam: float) -> float:
    """Cauchy scale k for a term lambda * log(1 + a |r|^2)."""
    return float(np.sqrt(2.0 * lam))


def cauchy_sigma(lam: float, a: np.ndarray) -> np.ndarray:
    """Per-measurement sigma (in r's unit) for lambda * log(1 + a |r|^2); a > 0."""
    return 1.0 / (cauchy_k(lam) * np.sqrt(np.asarray(a, dtype=float)))


def cauchy_rows(e: np.ndarray, k: float, jacobians: list[np.ndarray] | None = None):
    """Apply a Cauchy(k) kernel per measurement to whitened residuals.

    Args:
        e: (M, d) whitened residual of M measurements.
        k: Cauchy scale (whitened units).
        jacobians: None when only the error is wanted; else a list of (M, d, n_i) whitened
            Jacobians, one per variable.
    Returns:
        (rows (M, d), jacobians or None): for linearisation sqrt(w) e and sqrt(w) J; for the
        error a residual with |row|^2 / 2 = rho(|e|) (same direction as e).
    """
    sq = (e * e).sum(axis=1)
    if jacobians is not None:
        sqrt_w = 1.0 / np.sqrt(1.0 + sq / (k * k))
        return e * sqrt_w[:, None], [J * sqrt_w[:, None, None] for J in jacobians]
    rho = 0.5 * k * k * np.log1p(sq / (k * k))
    norm = np.sqrt(sq)
    safe = np.where(norm > 0.0, norm, 1.0)
    scale = np.where(norm > 0.0, np.sqrt(2.0 * rho) / safe, 1.0)
    return e * scale[:, None], None


def robust_rows(r: np.ndarray, jacobians: list[np.ndarray] | None, inv_sigma, k: float):
    """Whiten, apply Cauchy(k) per measurement and flatten: the tail of every robust factor.

    Args:
        r: (M, d) residuals of M measurements, in their unit.
        jacobians: None for an error evaluation; else (M, d, n_i) per variable.
        inv_sigma: 1 / sigma, a scalar or (M, 1) per measurement (whitened e = r inv_sigma).
        k: Cauchy scale (whitened units).
    Returns:
        rows (M * d,) and [(M * d, n_i)] (None without jacobians), as ``custom_factor``'s
        evaluate returns them.
    """
    scale = np.asarray(inv_sigma, dtype=float)
    J = None if jacobians is None else [
        j * (scale[..., None] if scale.ndim else scale) for j in jacobians]
    rows, J = cauchy_rows(r * scale, k, J)
    return rows.ravel(), (None if J is None else [j.reshape(-1, j.shape[-1]) for j in J])
