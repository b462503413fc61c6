"""Sample times: the period and rate of a stream from its timestamps.

One rule for every stream (IMU samples, keypoint frames, estimator frames): the period is
the median spacing of consecutive timestamps, so that a few dropped samples or a jittery clock
do not change it. Fewer than two timestamps have no spacing; what then is the caller's to
say (``fallback``), and without one it is an error rather than a guess.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fgposer.errors import FgposerError

_RAISE: Any = object()  # no fallback given: fewer than two samples raise ValueError


def sample_period(t_s: np.ndarray, fallback: Any = _RAISE) -> Any:
    """The median spacing (s) of sample times ``t_s`` (N,) s, as a float.

    With fewer than two samples, ``fallback`` is returned as given (e.g. ``1.0``,
    ``math.inf``, ``math.nan``); without a fallback that raises ValueError.
    """
    t_s = np.asarray(t_s, dtype=float)
    if t_s.size < 2:
        if fallback is _RAISE:
            raise FgposerError(f"sample period: expected at least two sample times, got "
                             f"{t_s.size}")
        return fallback
    return float(np.median(np.diff(t_s)))


def sample_rate_hz(t_s: np.ndarray, fallback: Any = _RAISE) -> Any:
    """The sample rate (Hz), 1 / :func:`sample_period`, of sample times ``t_s`` (N,) s.

    With fewer than two samples, ``fallback`` is returned as given (a rate such as ``30.0``,
    or ``None``, ``0.0``); without a fallback that raises ValueError.
    """
    t_s = np.asarray(t_s, dtype=float)
    if t_s.size < 2 and fallback is not _RAISE:
        return fallback
    return 1.0 / sample_period(t_s)
