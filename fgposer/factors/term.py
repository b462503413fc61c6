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
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the estimator's types, for reading only: factors do not import it
    from fgposer.camera import Camera
    from fgposer.estimator.measurements import Measurements
    from fgposer.estimator.methods import MethodConfig
    from fgposer.estimator.problem import Previous
    from fgposer.factors.frame import FrameCache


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
        flags: the frame's flags so far (``fgposer.estimator.flags.Flag``); terms add theirs.
        diagnostics: what the timeline shows of the frame (None when nobody asked).
    """

    f: int
    cache: FrameCache
    meas: Measurements
    method: MethodConfig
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
class Term:
    """One cost term.

    Attributes:
        name: its name everywhere: the ``[name]`` table of the weights files, the cost's
            ``frames.csv`` column ``cost_<name>``, the timeline's plot.
        weights: its weights dataclass (fields with defaults; ``enabled`` switches it).
        build: ``build(ctx) -> list`` of GTSAM factors for frame ``ctx.f`` (empty when off).
        summary: one line for the docs and ``fgposer info``.
    """

    name: str
    weights: type
    build: Callable[[FrameContext], list[Any]]
    summary: str = ""


def one(factor) -> list:
    """[factor], or [] for None: what a builder that returns one factor or None gives."""
    return [] if factor is None else [factor]
