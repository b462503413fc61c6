"""A motion of the body model: root pose and joint angles over time, with named events."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from fgposer.body import Pose, Skeleton, forward_kinematics
from fgposer.errors import FgposerError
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
            raise FgposerError("Motion.t_s: expected at least 2 strictly increasing times")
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


def smootherstep(x: np.ndarray) -> np.ndarray:
    """0 -> 1 with zero first and second derivatives at both ends (C2 blends between
    motions); x is clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)
