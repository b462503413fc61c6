"""The calibration protocol at the start of a take: a still T-pose hold (IMU calibration),
then a right-foot stamp (camera-IMU synchronisation, as the paper does).

:func:`prepend_tpose` puts the protocol in front of any motion (a retargeted BVH clip, ...);
:func:`add_foot_stamp` adds the stamp to joint angles (the procedural walk,
``fgposer.sim.walk``, builds its own hold and stamp with it). The estimator's side of the
protocol: ``fgposer.estimator.calibration`` (the hold) and ``fgposer.estimator.sync`` (the
stamp). ``Motion.events`` gets "tpose_end" (the hold ends) and "stamp" (the impact).
"""

from __future__ import annotations

import numpy as np

from fgposer.body import Skeleton
from fgposer.geometry import exp_so3, slerp_so3
from fgposer.sim.motion import Motion, smootherstep

STAMP_LIFT_S, STAMP_DROP_S = 0.25, 0.15


def add_foot_stamp(skel: Skeleton, q: np.ndarray, t: np.ndarray, t_lift: float) -> float:
    """Add a right-foot stamp to joint angles q (F, D) at times t (F,): hip and knee flex with
    the foot kept level (toes neither lead nor drag) from t_lift, then a fast drop onto the
    flat foot. Returns the impact time (s)."""
    lift = (smootherstep((t - t_lift) / STAMP_LIFT_S)
            * (1.0 - smootherstep((t - t_lift - STAMP_LIFT_S) / STAMP_DROP_S)))
    q[:, skel.dof_index("r_hip_flexion")] += lift * np.deg2rad(35)
    q[:, skel.dof_index("r_knee_flexion")] += lift * np.deg2rad(60)
    q[:, skel.dof_index("r_ankle_dorsiflexion")] += lift * np.deg2rad(25)
    return t_lift + STAMP_LIFT_S + STAMP_DROP_S


def prepend_tpose(motion: Motion, hold_s: float = 2.0, blend_s: float = 1.0,
                  stamp: bool = True) -> Motion:
    """The motion with the calibration protocol in front: a T-pose hold (IMU calibration),
    then (``stamp``) a right-foot stamp (camera-IMU synchronisation, as the paper does), then
    a blend into the clip's first frame over ``blend_s``. The subject stands with soles on
    the floor at the first frame's position and heading.

    The blend interpolates joint angles (C2 smootherstep) and the root (position linearly,
    rotation by the same weight along the geodesic), so feet may slide during the blend;
    the hold itself is exact. Events shift with the clip; "tpose_end" is added.
    """
    rate = motion.rate_hz
    stamp_s = 0.9 if stamp else 0.0  # lift 0.25 s, drop 0.15 s, stand 0.5 s
    n_hold, n_blend = int(round((hold_s + stamp_s) * rate)), int(round(blend_s * rate))
    skel = motion.skeleton
    T0 = motion.T_world_pelvis[0]
    heading = np.arctan2(T0[1, 0], T0[0, 0])  # the pelvis x axis, projected on the floor
    T_stand = np.eye(4)
    T_stand[:3, :3] = exp_so3(np.array([0.0, 0.0, heading]))
    T_stand[:3, 3] = [T0[0, 3], T0[1, 3], skel.standing_root_height()]
    x = (np.arange(1, n_blend + 1) / (n_blend + 1))
    w = smootherstep(x)
    q_blend = w[:, None] * motion.q[0]
    T_blend = np.tile(np.eye(4), (n_blend, 1, 1))
    T_blend[:, :3, :3] = slerp_so3(T_stand[:3, :3], T0[:3, :3], w)
    T_blend[:, :3, 3] = (1 - w)[:, None] * T_stand[:3, 3] + w[:, None] * T0[:3, 3]
    n_pre = n_hold + n_blend
    T = np.concatenate([np.tile(T_stand, (n_hold, 1, 1)), T_blend, motion.T_world_pelvis])
    q = np.concatenate([np.zeros((n_hold, skel.n_dof)), q_blend, motion.q])
    impact = None
    if stamp:
        t_rel = np.arange(n_hold) / rate
        q_hold = q[:n_hold].copy()
        impact = add_foot_stamp(skel, q_hold, t_rel, hold_s)
        q[:n_hold] = q_hold
    t = motion.t_s[0] + (np.arange(len(q)) - n_pre) / rate
    t = t - t[0]
    shift = n_pre / rate - motion.t_s[0]
    events = {k: v + shift for k, v in motion.events.items()}
    events["tpose_end"] = float(t[int(round(hold_s * rate))])
    if impact is not None:
        events["stamp"] = float(impact)
    return Motion(skel, t, T, q, motion.name, events,
                  dict(motion.meta, tpose_prefix_s=n_pre / rate))
