"""A motion of the body model: root pose and joint angles over time, with named events."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from fgposer.body import Pose, Skeleton, forward_kinematics
from fgposer.geometry import check_finite, check_rotation_matrix, check_shape


@dataclass(frozen=True, eq=False)
class Motion:
    """Root pose and joint angles of a Skeleton sampled at times ``t_s``.

    Attributes:
        skeleton: the body model the angles belong to.
        t_s: (F,) s, strictly increasing, uniformly sampled.
        T_world_pelvis: (F, 4, 4) root pose per frame.
        q: (F, D) joint angles, rad, in ``skeleton.dof_names`` order.
        name: a label (clip name, "walk", ...).
        events: named times in s, e.g. ``{"tpose_end": 2.0, "stamp": 2.6}`` (the T-pose hold
            for IMU calibration ends, the foot stamp for camera-IMU synchronisation lands).
        meta: free-form provenance (source file, parameters), str/int/float/bool values.
    """

    skeleton: Skeleton
    t_s: np.ndarray
    T_world_pelvis: np.ndarray
    q: np.ndarray
    name: str = "motion"
    events: dict[str, float] = field(default_factory=dict)
    meta: dict[str, str | int | float | bool] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t_s = check_finite(check_shape(self.t_s, (None,), "Motion.t_s"), "Motion.t_s")
        F = len(t_s)
        if F < 2 or np.any(np.diff(t_s) <= 0):
            raise ValueError("Motion.t_s: expected at least 2 strictly increasing times")
        T = check_finite(check_shape(self.T_world_pelvis, (F, 4, 4), "Motion.T_world_pelvis"),
                         "Motion.T_world_pelvis")
        check_rotation_matrix(T[:, :3, :3], "Motion.T_world_pelvis rotation", tol=1e-6)
        q = check_finite(check_shape(self.q, (F, self.skeleton.n_dof), "Motion.q"), "Motion.q")
        object.__setattr__(self, "t_s", t_s)
        object.__setattr__(self, "T_world_pelvis", T)
        object.__setattr__(self, "q", q)

    @property
    def n_frames(self) -> int:
        return len(self.t_s)

    @property
    def rate_hz(self) -> float:
        return float((len(self.t_s) - 1) / (self.t_s[-1] - self.t_s[0]))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    @cached_property
    def pose(self) -> Pose:
        """Forward kinematics of every frame at once (batched :class:`Pose`)."""
        return forward_kinematics(self.skeleton, self.T_world_pelvis, self.q)

    def points_world(self, names: list[str] | tuple[str, ...]) -> np.ndarray:
        """(F, N, 3) m world positions of named landmarks over the motion."""
        return self.pose.points_world(*self.skeleton.points(names))

    def sole_points_world(self, side: str) -> np.ndarray:
        """(F, 3, 3) m heel, ball and toe sole points of foot ``side`` ("l" or "r")."""
        return self.pose.points_world(*self.skeleton.sole_points(side))

    def frames(self, start: int, stop: int) -> Motion:
        """Frames [start, stop) as a new Motion (events outside are dropped)."""
        t = self.t_s[start:stop]
        events = {k: v for k, v in self.events.items() if t[0] <= v <= t[-1]}
        return Motion(self.skeleton, t, self.T_world_pelvis[start:stop], self.q[start:stop],
                      self.name, events, dict(self.meta))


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
    from fgposer.geometry import exp_so3, log_so3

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
    w = x * x * x * (x * (6.0 * x - 15.0) + 10.0)
    q_blend = w[:, None] * motion.q[0]
    R_delta = log_so3(T_stand[:3, :3].T @ T0[:3, :3])
    T_blend = np.tile(np.eye(4), (n_blend, 1, 1))
    T_blend[:, :3, :3] = T_stand[:3, :3] @ exp_so3(w[:, None] * R_delta)
    T_blend[:, :3, 3] = (1 - w)[:, None] * T_stand[:3, 3] + w[:, None] * T0[:3, 3]
    n_pre = n_hold + n_blend
    T = np.concatenate([np.tile(T_stand, (n_hold, 1, 1)), T_blend, motion.T_world_pelvis])
    q = np.concatenate([np.zeros((n_hold, skel.n_dof)), q_blend, motion.q])
    impact = None
    if stamp:
        from fgposer.sim.walk import add_foot_stamp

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
