"""The frame flags under their old address: they live in :mod:`fgposer.flags` (below both the
cost terms and the estimator). Kept for what imports them from here: ``tools/reliability.py``,
and ``fgposer.cli``, ``fgposer.live``, ``fgposer.bench``, ``fgposer.estimator.health`` and the
lazy ``fgposer.Flag`` until they import :mod:`fgposer.flags` themselves."""

from __future__ import annotations

from fgposer.flags import FLAG_NAMES, Flag

__all__ = ["FLAG_NAMES", "Flag"]
