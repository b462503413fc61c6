"""A cost term as one object: its name, its weights, and how it builds a frame's factors.

Each ``fgposer/factors/<term>.py`` ends with a ``TERM = Term(...)``;
:mod:`fgposer.factors.registry` lists them in order, and everything that enumerates terms (the
estimator's cost bookkeeping, ``frames.csv``'s columns, the timeline's plots, the weights
files) reads that list. A term's ``build`` gets the frame's :class:`FrameContext` and returns
its factors (none when it is switched off or does not apply to this frame); when it applies
(which frames it reaches back to, which sensors it uses) is decided there, with the term.
``docs/extending.md`` shows how to add one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:  # for the annotations only
    from fgposer.body import Pose
    from fgposer.camera import Camera
    from fgposer.factors.frame import FrameCache


class FrameMeasurements(Protocol):
    """What the terms read of the recording's per-frame measurements (F frames, N IMUs;
    ``fgposer.estimator.measurements.Measurements`` is one, and its docstring says what each
    holds). A protocol, so that the factors do not import the estimator."""

    @property
    def imu_segments(self) -> np.ndarray: ...  # (N,) joint index of each IMU's bone
    @property
    def imu_offsets(self) -> np.ndarray: ...  # (N, 3) m
    @property
    def segment_names(self) -> tuple[str, ...]: ...  # (N,)
    @property
    def R_world_bone(self) -> np.ndarray: ...  # (F, N, 3, 3), NaN where missing
    @property
    def acc_world(self) -> np.ndarray: ...  # (F, N, 3) m/s^2, gravity removed
    @property
    def keypoints(self) -> dict[str, tuple[np.ndarray, np.ndarray]]: ...  # camera -> uv, conf
    @property
    def layout(self) -> dict[str, str]: ...  # camera -> keypoint layout name
    @property
    def R_world_bone_hold(self) -> np.ndarray | None: ...  # (N, 3, 3) or None


class FrameMethod(Protocol):
    """What the terms read of the method (``fgposer.estimator.methods.MethodConfig`` is one):
    its weights (``weights.<term>``, a ``fgposer.factors.weights.FactorWeights``), whether it
    has a window, the window's length and the IMU world's heading correction."""

    @property
    def weights(self) -> Any: ...
    @property
    def temporal(self) -> bool: ...
    @property
    def lag(self) -> int: ...  # frames
    @property
    def imu_world_yaw_sigma_deg(self) -> float: ...


@dataclass(frozen=True, eq=False)
class Previous:
    """What the last estimate (frame f-1) tells frame f."""

    pose: Pose
    uv_px: dict[str, np.ndarray]  # camera -> (K, 2) the layout's points projected
    lowest_z: dict[str, float]  # side -> lowest sole point height, m
    lowest_point: dict[str, tuple[int, np.ndarray, np.ndarray]]  # side -> (segment,
    # offset (3,), world position (3,)) of the foot's lowest sole point
    q: np.ndarray | None = None  # (D,) frame f-1's joint angles

    def down_points(self, feet: dict[str, float]):
        """(segments (n,), offsets (n, 3) m, confidences (n,)) of the lowest sole points of
        the feet that are down (side -> how still)."""
        return (np.array([self.lowest_point[s][0] for s in feet]),
                np.array([self.lowest_point[s][1] for s in feet]),
                np.array(list(feet.values())))


@dataclass(eq=False)
class FrameContext:
    """Everything a term may build frame ``f``'s factors from.

    Attributes:
        f: the frame; cache: the forward-kinematics cache the factors share.
        meas: the recording's per-frame measurements; method: the method (weights, backend).
        cameras: name -> calibrated camera; prev: what frame f-1's estimate says.
        window_start: the oldest frame whose variables exist (a term reaching back to f-k
            needs ``f - k >= window_start``: :meth:`reaches`).
        dt_s: the frame period.
        contact_confidence: side -> c_g, the paper's contact confidence of each foot.
        lower_foot: side -> delta_g, 1 for the lower foot.
        biweights: camera -> (K,) the adaptive biweights of its detections (Eq. 7).
        feet_down: side -> how still the feet that are down are, in (0, 1] (absent: not down).
        flags: the frame's flags so far (``fgposer.flags.Flag``); terms add theirs.
        diagnostics: what the timeline shows of the frame (None when nobody asked).
    """

    f: int
    cache: FrameCache
    meas: FrameMeasurements
    method: FrameMethod
    cameras: dict[str, Camera]
    prev: Previous
    window_start: int
    dt_s: float
    contact_confidence: dict[str, float] = field(default_factory=dict)
    lower_foot: dict[str, float] = field(default_factory=dict)
    biweights: dict[str, np.ndarray] = field(default_factory=dict)
    feet_down: dict[str, float] = field(default_factory=dict)
    flags: int = 0
    diagnostics: dict | None = None

    @property
    def weights(self):
        return self.method.weights

    @property
    def temporal(self) -> bool:
        """Whether the method has a window (temporal terms exist only there)."""
        return self.method.temporal

    def reaches(self, back: int) -> bool:
        """Whether frame f - ``back`` is still in the window."""
        return self.f - back >= self.window_start


@dataclass(frozen=True)
class Tuned:
    """One weight that ``fgposer tune`` searches, log-uniformly in [low, high]
    (``fgposer.tune.search_space``)."""

    key: str  # a field of the term's weights dataclass
    low: float
    high: float
    window: bool = False  # searched only for a method with a window


@dataclass(frozen=True)
class Term:
    """One cost term.

    Attributes:
        name: its name everywhere: the ``[name]`` table of the weights files, the cost's
            ``frames.csv`` column ``cost_<name>``, the timeline's plot.
        weights: its weights dataclass (fields with defaults; ``enabled`` switches it).
        build: ``build(ctx) -> list`` of GTSAM factors for frame ``ctx.f`` (empty when off).
        summary: one line for the docs and ``fgposer info``.
        tuned: the weights ``fgposer tune`` searches (none: the term is not tuned).
    """

    name: str
    weights: type
    build: Callable[[FrameContext], list[Any]]
    summary: str = ""
    tuned: tuple[Tuned, ...] = ()

    def __post_init__(self) -> None:
        keys = {f.name for f in fields(self.weights)}
        for t in self.tuned:
            if t.key not in keys:
                raise ValueError(f"term {self.name}: tuned key {t.key!r} is no field of "
                                 f"{self.weights.__name__} ({', '.join(sorted(keys))})")
            if not 0 < t.low < t.high:
                raise ValueError(f"term {self.name}: tuned {t.key} range [{t.low}, {t.high}] "
                                 f"must have 0 < low < high (it is searched log-uniformly)")


def one(factor) -> list:
    """[factor], or [] for None: what a builder that returns one factor or None gives."""
    return [] if factor is None else [factor]
