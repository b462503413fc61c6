"""E_P, the paper's Eqs. 6-8: 2D keypoints against the model's projected attachment points.

Residual per keypoint k: uv_k(X, Q) - uv_meas_k (px), weighted lambda log(1 + a_k |r_k|^2)
with a_k = w_k c_k / scale^2: c_k the detector's confidence, w_k the adaptive biweight
(Eq. 7), Cauchy per keypoint, one factor per camera and frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from fgposer.camera import MIN_DEPTH, Camera
from fgposer.factors import Q, X
from fgposer.factors.frame import FrameCache, custom_factor
from fgposer.factors.robust import cauchy_k, robust_rows
from fgposer.factors.term import FrameContext, Term, Tuned, one
from fgposer.flags import Flag


@dataclass(frozen=True)
class KeypointWeights:
    """E_P (Eqs. 6-8): lambda * sum_k log(1 + w_k c_k |uv_meas - uv|^2 / scale^2), and the
    adaptive biweight w_k = exp(-d^2 / (2 s^2 kappa^2)) if d < beta s kappa else 0."""

    enabled: bool = True
    lam: float = 5e-4
    scale_px: float = 1.0
    adaptive: bool = True  # False: w_k = 1 (the paper's F(full, w_p = 1))
    biweight_s_px: float = 140.0
    biweight_beta: float = 2.0
    min_conf: float = 0.05  # detections below this confidence are dropped


def adaptive_biweight(uv_meas_px: np.ndarray, uv_prev_px: np.ndarray, kappa: np.ndarray,
                      s_px: float, beta: float) -> np.ndarray:
    """The paper's Eq. 7: w_k = exp(-d_k^2 / (2 s^2 kappa_k^2)) if d_k < beta s kappa_k, else 0.

    Args:
        uv_meas_px: (K, 2) detections; uv_prev_px: (K, 2) the same model points projected
            from the previous frame's solution; kappa: (K,) OKS constants (2 sigma_k).
    Returns:
        (K,) weights in [0, 1]; 0 where either position is not finite.
    """
    d = np.linalg.norm(np.asarray(uv_meas_px) - np.asarray(uv_prev_px), axis=-1)
    scale = s_px * np.asarray(kappa, dtype=float)
    with np.errstate(invalid="ignore"):
        w = np.where(d < beta * scale, np.exp(-(d * d) / (2.0 * scale * scale)), 0.0)
    return np.where(np.isfinite(d), w, 0.0)


def keypoint_residual(points, camera: Camera, uv_meas_px: np.ndarray):
    """Reprojection residuals of world points against detections.

    Args:
        points: (p (K, 3), p_D_root (K, 3, 6), p_D_q (K, 3, D)) model points and Jacobians.
        uv_meas_px: (K, 2) detections.
    Returns:
        r (K, 2) px, r_D_root (K, 2, 6), r_D_q (K, 2, D), in_front (K,) bool (rows of points
        at or behind the camera plane are zero: nothing there to compare).
    """
    p, p_D_root, p_D_q = points
    if p_D_root is None:  # an error evaluation: no Jacobians
        uv, depth = camera.project(p)
        in_front = depth > MIN_DEPTH
        return np.where(in_front[:, None], uv - uv_meas_px, 0.0), None, None, in_front
    uv, depth, uv_D_p = camera.project_with_jacobian(p)
    in_front = depth > MIN_DEPTH
    r = np.where(in_front[:, None], uv - uv_meas_px, 0.0)
    uv_D_p = uv_D_p * in_front[:, None, None]
    return r, uv_D_p @ p_D_root, uv_D_p @ p_D_q, in_front


def keypoint_factor(cache: FrameCache, t: int, camera: Camera, layout: str,
                    uv_meas_px: np.ndarray, conf: np.ndarray, biweight: np.ndarray,
                    weights: KeypointWeights) -> gtsam.CustomFactor | None:
    """One factor for one camera's detections in frame t; None if none is usable.

    Detections are dropped here when their confidence is below ``weights.min_conf``, their
    biweight is 0, their pixel is not finite or lies outside the image.
    """
    if not weights.enabled or weights.lam <= 0:
        return None
    segments, offsets = cache.skeleton.keypoints(layout)
    uv_meas = np.asarray(uv_meas_px, dtype=float)
    conf = np.asarray(conf, dtype=float)
    w = np.asarray(biweight, dtype=float) if weights.adaptive else np.ones(len(conf))
    with np.errstate(invalid="ignore"):
        inside = ((uv_meas[:, 0] >= 0) & (uv_meas[:, 0] < camera.width_px)
                  & (uv_meas[:, 1] >= 0) & (uv_meas[:, 1] < camera.height_px))
    keep = np.isfinite(uv_meas).all(axis=1) & inside & (conf >= weights.min_conf) & (w > 0)
    keep &= np.isfinite(conf) & np.isfinite(w)
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        return None
    k = cauchy_k(weights.lam)
    a = w[idx] * conf[idx] / weights.scale_px**2
    inv_sigma = (k * np.sqrt(a))[:, None]  # whitened e = r / sigma
    uv_target = uv_meas[idx]
    D = cache.skeleton.n_dof
    name = f"keypoints:{layout}"
    cache.register(t, name, segments, offsets)

    def evaluate(values: gtsam.Values, linearize: bool):
        _, p, p_D_root, p_D_q = cache.points(values, t, name, segments, offsets, linearize)
        points = (p[idx], p_D_root[idx], p_D_q[idx]) if linearize else (p[idx], None, None)
        r, r_D_root, r_D_q, _ = keypoint_residual(points, camera, uv_target)
        return robust_rows(r, [r_D_root, r_D_q] if linearize else None, inv_sigma, k)

    return custom_factor([X(t), Q(t)], [6, D], 2 * len(idx), evaluate,
                         f"keypoints {camera.name}")


def _build(ctx: FrameContext) -> list:
    W = ctx.weights.keypoints
    out = []
    for name, (uv, conf) in ctx.meas.keypoints.items():
        out += one(keypoint_factor(ctx.cache, ctx.f, ctx.cameras[name], ctx.meas.layout[name],
                                   uv[ctx.f], conf[ctx.f], ctx.biweights[name], W))
    if not out and W.enabled and ctx.meas.keypoints:
        ctx.flags |= Flag.NO_KEYPOINTS
    return out


TERM = Term("keypoints", KeypointWeights, _build,
            "E_P: 2D keypoints, Cauchy, adaptive biweights (Eqs. 6-8)",
            # tuned around the paper's lambda_P = 5e-4 (its Sec. 4.2), a decade either side,
            # and the biweight's s around its 140 px
            tuned=(Tuned("lam", 5e-5, 5e-3), Tuned("biweight_s_px", 40.0, 400.0)))
