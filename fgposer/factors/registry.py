"""The cost terms, in order: the one list everything that enumerates terms reads.

The order is the order of the factors in each frame's graph, of the cost columns in
``frames.csv``, of the plots in the timeline (and their colours) and of the weights
``fgposer tune`` searches. To add a term, write its module, with its weights dataclass and a
``TERM`` (``fgposer.factors.term``), and add it here (``docs/extending.md``). Read the terms
through :func:`terms` and :func:`names` (at call time: a plug-in may extend ``TERMS``).
"""

from __future__ import annotations

from fgposer.factors import (
    anchor,
    contact,
    floor,
    imu_acceleration,
    imu_orientation,
    joint_limits,
    keypoints,
    pose_prior,
    smoothness,
    stationary_contact,
)
from fgposer.factors.term import Term

TERMS: tuple[Term, ...] = (
    imu_orientation.TERM,
    joint_limits.TERM,
    keypoints.TERM,
    contact.TERM,
    pose_prior.TERM,
    smoothness.TERM,
    imu_acceleration.TERM,
    stationary_contact.TERM,
    floor.TERM,
    anchor.TERM,
)


def terms() -> tuple[Term, ...]:
    """The terms, in order (read at call time: a plug-in may extend ``TERMS``)."""
    return TERMS


def names() -> tuple[str, ...]:
    """The terms' names, in order."""
    return tuple(t.name for t in TERMS)


def term(name: str) -> Term:
    """The term called ``name``; KeyError listing the terms otherwise."""
    for t in TERMS:
        if t.name == name:
            return t
    raise KeyError(f"no cost term {name!r}; the terms are {', '.join(names())}")
