"""E_ROM, the paper's Eqs. 4-5: joint angles outside their normal range of motion.

Residual per DoF d: the violation v_d = min(0, q_d - lo_d) + max(0, q_d - hi_d) (rad), with
lambda log(1 + (v / scale)^2) per DoF (Cauchy). Inside the range the residual and its
derivative are 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from fgposer.factors import Q
from fgposer.factors.frame import custom_factor
from fgposer.factors.robust import cauchy_k, cauchy_rows
from fgposer.factors.term import FrameContext, Term, Tuned, one


@dataclass(frozen=True)
class RomWeights:
    """E_ROM (Eqs. 4-5): lambda * sum_dof log(1 + (violation / scale)^2)."""

    enabled: bool = True
    lam: float = 0.01
    scale_deg: float = 1.0


def rom_residual(q: np.ndarray, rom_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Violations v (D,) rad of joint angles q (D,) against [lo, hi] (D, 2), and dv/dq (D,)
    (the diagonal of the Jacobian: 1 outside the range, 0 inside)."""
    below = q < rom_rad[:, 0]
    above = q > rom_rad[:, 1]
    v = np.where(below, q - rom_rad[:, 0], 0.0) + np.where(above, q - rom_rad[:, 1], 0.0)
    return v, (below | above).astype(float)


def rom_factor(t: int, rom_rad: np.ndarray, weights: RomWeights) -> gtsam.CustomFactor | None:
    """One factor on Q(t) for all DoF with a range of motion; None when switched off."""
    if not weights.enabled or weights.lam <= 0:
        return None
    rom = np.asarray(rom_rad, dtype=float)
    D = len(rom)
    k = cauchy_k(weights.lam)
    # lambda log(1 + a v^2), a = 1 / scale^2: whitened e = v / sigma, sigma = 1 / (k sqrt(a))
    inv_sigma = k / np.deg2rad(weights.scale_deg)

    def evaluate(values: gtsam.Values, linearize: bool):
        v, dv = rom_residual(values.atVector(Q(t)), rom)
        e = (inv_sigma * v)[:, None]
        if not linearize:
            return cauchy_rows(e, k)[0].ravel(), None
        # one scalar measurement per DoF: cauchy_rows' sqrt(w) scaling of a diagonal Jacobian
        sqrt_w = 1.0 / np.sqrt(1.0 + (e[:, 0] / k) ** 2)
        return e[:, 0] * sqrt_w, [np.diag(inv_sigma * dv * sqrt_w)]

    return custom_factor([Q(t)], [D], D, evaluate, "range of motion")


def _build(ctx: FrameContext) -> list:
    return one(rom_factor(ctx.f, ctx.cache.skeleton.rom_rad, ctx.weights.rom))


TERM = Term("rom", RomWeights, _build, "E_ROM: joint angles within their range of motion "
            "(Eqs. 4-5)",
            # tuned around the paper's lambda_ROM = 0.01 (its Sec. 4.2), a decade either side
            tuned=(Tuned("lam", 1e-3, 1e-1),))
