"""Joint-angle smoothness over the window (beyond the paper): a constant-velocity prior.

Residual: (q[t+1] - 2 q[t] + q[t-1]) / dt^2 (rad/s^2), Gaussian with sigma per DoF.
"""

from __future__ import annotations

import gtsam
import numpy as np

from fgposer.factors import Q
from fgposer.factors.frame import custom_factor
from fgposer.factors.weights import SmoothnessWeights


def smoothness_residual(q_prev: np.ndarray, q: np.ndarray, q_next: np.ndarray, dt_s: float):
    """Second difference (D,) rad/s^2 and its Jacobians' scalar factors (1, -2, 1) / dt^2."""
    inv = 1.0 / (dt_s * dt_s)
    return (q_next - 2.0 * q + q_prev) * inv, (inv, -2.0 * inv, inv)


def smoothness_factor(t: int, n_dof: int, dt_s: float,
                      weights: SmoothnessWeights) -> gtsam.CustomFactor | None:
    """A factor on Q(t-1), Q(t), Q(t+1); None when switched off."""
    if not weights.enabled or weights.sigma_rad_s2 <= 0:
        return None
    inv_sigma = 1.0 / weights.sigma_rad_s2
    eye = np.eye(n_dof)

    def evaluate(values: gtsam.Values, linearize: bool):
        r, scales = smoothness_residual(values.atVector(Q(t - 1)), values.atVector(Q(t)),
                                        values.atVector(Q(t + 1)), dt_s)
        J = [inv_sigma * s * eye for s in scales] if linearize else None
        return inv_sigma * r, J

    return custom_factor([Q(t - 1), Q(t), Q(t + 1)], [n_dof] * 3, n_dof, evaluate,
                         "smoothness")
