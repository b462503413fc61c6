"""E_G, the paper's Eq. 9: the ground-contact constraint.

For foot g, the 2D ankle keypoint's viewing ray is cut with the plane z = h through the
model's ankle (h = z of p_ankle(X, Q)); the residual is the ankle's horizontal offset from
that cut, r_g = p_ankle,xy - P_g,xy(h) (m), weighted lambda log(1 + a_g |r_g|^2) with
a_g = c_g w_g delta_g / scale^2: c_g the contact confidence from the foot IMU's gravity-free
acceleration, w_g the ankle keypoint's biweight, delta_g = 1 for the lower foot (from the
previous solution, so the factor stays smooth), Cauchy per foot.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from fgposer.body.keypoints import LAYOUTS
from fgposer.factors import Q, X
from fgposer.factors.frame import FrameCache, custom_factor
from fgposer.factors.robust import cauchy_k, robust_rows
from fgposer.factors.term import FrameContext, Term, Tuned, one


@dataclass(frozen=True)
class ContactWeights:
    """E_G (Eq. 9): lambda * sum_g log(1 + c_g w_g delta_g |p_ankle - P_g|^2 / scale^2), with
    c_g = min(1, beta_G / (|a_g| + eps)) from the foot IMU's gravity-free acceleration."""

    enabled: bool = True
    lam: float = 5e-3
    scale_m: float = 0.01
    beta_g_m_s2: float = 5.0
    epsilon_m_s2: float = 1e-6
    min_ray_angle_deg: float = 2.0  # rays closer to horizontal than this are dropped


def contact_confidence(acc_free_m_s2: np.ndarray, beta_g_m_s2: float,
                       epsilon_m_s2: float) -> np.ndarray:
    """c_g = min(1, beta_G / (|a_g| + eps)) for gravity-free accelerations (..., 3) m/s^2."""
    norm = np.linalg.norm(np.asarray(acc_free_m_s2, dtype=float), axis=-1)
    return np.minimum(1.0, beta_g_m_s2 / (norm + epsilon_m_s2))


def lower_foot(z: dict[str, float]) -> dict[str, float]:
    """delta_g: 1.0 for the foot whose lowest sole point is lower than the other's, else 0.

    Args:
        z: side -> lowest sole point height (m), as ``Pose.lowest_sole_z`` gives it.
    """
    return {"l": float(z["l"] < z["r"]), "r": float(z["r"] <= z["l"])}


def contact_residual(ankle, origin_world: np.ndarray, dir_world: np.ndarray,
                     min_abs_dir_z: float):
    """Horizontal offsets of ankles from their rays' cuts with the planes through them.

    Args:
        ankle: (p (G, 3), p_D_root (G, 3, 6), p_D_q (G, 3, D)) model ankles and Jacobians.
        origin_world: (3,) camera centre; dir_world: (G, 3) the ankle keypoints' rays.
        min_abs_dir_z: rays with |dir_z| / |dir| below this count as parallel to the floor.
    Returns:
        r (G, 2) m, r_D_root (G, 2, 6), r_D_q (G, 2, D), valid (G,) (rows where the ray
        runs nearly parallel to the floor or the cut lies behind the camera are zero).

    The cut is cut(h) = o + (h - o_z) / d_z d, so cut_xy moves with h along the constant
    slope d_xy / d_z: r = p_xy - cut_xy(p_z), dr/dx = dp_xy/dx - slope dp_z/dx.
    """
    p, p_D_root, p_D_q = ankle
    dir_world = np.asarray(dir_world, dtype=float)
    d_z = dir_world[:, 2]
    parallel = np.abs(d_z) < min_abs_dir_z * np.linalg.norm(dir_world, axis=1)
    safe_z = np.where(parallel, 1.0, d_z)
    slope = dir_world[:, :2] / safe_z[:, None]  # (G, 2)
    rise = p[:, 2] - origin_world[2]
    valid = ~parallel & (rise / safe_z > 0.0)  # the cut in front of the camera
    keep = valid[:, None].astype(float)
    r = (p[:, :2] - origin_world[:2] - rise[:, None] * slope) * keep
    if p_D_root is None:  # an error evaluation: no Jacobians
        return r, None, None, valid
    lever = slope[:, :, None] * keep[:, :, None]
    r_D_root = (p_D_root[:, :2] - lever * p_D_root[:, 2:3]) * keep[:, :, None]
    r_D_q = (p_D_q[:, :2] - lever * p_D_q[:, 2:3]) * keep[:, :, None]
    return r, r_D_root, r_D_q, valid


def contact_factor(cache: FrameCache, t: int, origin_world: np.ndarray,
                   feet: dict[str, tuple[np.ndarray, float]],
                   weights: ContactWeights) -> gtsam.CustomFactor | None:
    """One factor for the feet seen by one camera in frame t; None if none is usable.

    Args:
        origin_world: (3,) the camera centre.
        feet: side ("l"/"r") -> (ray direction (3,) of the ankle keypoint in the world,
            weight c_g w_g delta_g). Feet with weight 0 or a non-finite ray are dropped.
    """
    if not weights.enabled or weights.lam <= 0:
        return None
    sides = [s for s, (d, w) in feet.items() if w > 0 and np.isfinite(d).all() and np.isfinite(w)]
    if not sides:
        return None
    ankles = np.array([cache.skeleton.joint_index(f"{s}_ankle") for s in sides])
    dirs = np.array([feet[s][0] for s in sides], dtype=float)
    a = np.array([feet[s][1] for s in sides]) / weights.scale_m**2
    k = cauchy_k(weights.lam)
    inv_sigma = (k * np.sqrt(a))[:, None]
    min_dir_z = float(np.sin(np.deg2rad(weights.min_ray_angle_deg)))
    origin = np.asarray(origin_world, dtype=float)
    D = cache.skeleton.n_dof
    name = "ankles:" + "".join(sides)
    offsets = np.zeros((len(sides), 3))
    cache.register(t, name, ankles, offsets)

    def evaluate(values: gtsam.Values, linearize: bool):
        _, p, p_D_root, p_D_q = cache.points(values, t, name, ankles, offsets, linearize)
        r, r_D_root, r_D_q, _ = contact_residual((p, p_D_root, p_D_q), origin, dirs, min_dir_z)
        return robust_rows(r, [r_D_root, r_D_q] if linearize else None, inv_sigma, k)

    return custom_factor([X(t), Q(t)], [6, D], 2 * len(sides), evaluate, "ground contact")


def _build(ctx: FrameContext) -> list:
    """Per camera, the ankles seen, weighted c_g w_g delta_g (Eq. 9)."""
    W = ctx.weights
    out = []
    for name, (uv_all, conf_all) in ctx.meas.keypoints.items():
        landmarks = LAYOUTS[ctx.meas.layout[name]].landmarks
        uv, conf, w = uv_all[ctx.f], conf_all[ctx.f], ctx.biweights[name]
        feet = {}
        for side in ("l", "r"):
            k = landmarks.index(f"{side}_ankle")
            if conf[k] < W.keypoints.min_conf or not np.isfinite(uv[k]).all():
                continue
            origin, direction = ctx.cameras[name].pixel_to_ray(uv[k][None])
            weight = ctx.contact_confidence[side] * w[k] * ctx.lower_foot[side]
            feet[side] = (direction[0], weight)
        if feet:
            out += one(contact_factor(ctx.cache, ctx.f, origin, feet, W.contact))
    return out


TERM = Term("contact", ContactWeights, _build,
            "E_G: the lower foot's ankle on its ray's cut with the floor (Eq. 9)",
            # tuned around the paper's lambda_G = 5e-3 (its Sec. 4.2), a decade either side
            tuned=(Tuned("lam", 5e-4, 5e-2),))
