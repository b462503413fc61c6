"""Shared per-frame state: one forward kinematics per linearisation point, and the builder
that turns a pure residual function into a shape-checked ``gtsam.CustomFactor``."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence

import gtsam
import numpy as np

from fgposer.body import Pose, Skeleton, forward_kinematics
from fgposer.errors import FgposerError
from fgposer.factors import Q, X

POSE_DIM = 6


class FrameCache:
    """Forward kinematics and point Jacobians per (frame, linearisation point).

    Every factor of frame t (and every temporal factor touching t) asks the cache for the
    Pose at the values it is evaluated at; the first asks computes it, the others reuse it.
    Keyed by the exact bytes of X(t) and Q(t), so a new linearisation point is a miss.
    """

    def __init__(self, skeleton: Skeleton, maxsize: int = 256):
        self.skeleton = skeleton
        self.maxsize = maxsize
        self._poses: OrderedDict[tuple, Pose] = OrderedDict()
        self._points: OrderedDict[tuple, tuple] = OrderedDict()
        self._sets: dict[int, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
        self._unions: dict[int, tuple] = {}
        self.hits = 0
        self.misses = 0

    def _key(self, values: gtsam.Values, t: int) -> tuple:
        T = values.atPose3(X(t)).matrix()
        q = values.atVector(Q(t))
        return (t, T.tobytes(), q.tobytes()), T, q

    def pose(self, values: gtsam.Values, t: int) -> Pose:
        return self._pose(*self._key(values, t))

    def _pose(self, key: tuple, T: np.ndarray, q: np.ndarray) -> Pose:
        pose = self._poses.get(key)
        if pose is None:
            self.misses += 1
            pose = forward_kinematics(self.skeleton, T, q)
            self._poses[key] = pose
            if len(self._poses) > self.maxsize:
                self._poses.popitem(last=False)
        else:
            self.hits += 1
        return pose

    def register(self, t: int, name: str, segments: np.ndarray, offsets: np.ndarray) -> None:
        """Declare a point set that factors of frame t will ask for: all of a frame's sets
        are then computed in one batched Jacobian evaluation per linearisation point."""
        sets = self._sets.setdefault(t, {})
        if name not in sets:
            sets[name] = (np.asarray(segments, dtype=int), np.asarray(offsets, dtype=float))
            self._unions.pop(t, None)

    def _union(self, t: int):
        union = self._unions.get(t)
        if union is None:
            sets = self._sets[t]
            slices, start = {}, 0
            for name, (segments, _) in sets.items():
                slices[name] = slice(start, start + len(segments))
                start += len(segments)
            union = (np.concatenate([s for s, _ in sets.values()]),
                     np.concatenate([o for _, o in sets.values()]).reshape(-1, 3), slices)
            self._unions[t] = union
        return union

    def points(self, values: gtsam.Values, t: int, name: str, segments: np.ndarray,
               offsets: np.ndarray, jacobians: bool = True):
        """Pose and the world points ``name`` with their Jacobians (p, p_D_root, p_D_q);
        without ``jacobians`` the two Jacobians are None (an error evaluation).

        ``name`` identifies the point set (its segments and offsets must not change).
        """
        if name not in self._sets.get(t, {}):
            self.register(t, name, segments, offsets)
        key, T, q = self._key(values, t)
        pose = self._pose(key, T, q)
        segments_all, offsets_all, slices = self._union(t)
        if not jacobians:
            cached = self._points.get(key)
            if cached is not None and name in cached[3]:
                return pose, cached[0][slices[name]], None, None
            return pose, pose.points_world(segments, offsets), None, None
        cached = self._points.get(key)
        if cached is None or name not in cached[3]:
            cached = (*pose.point_jacobians(segments_all, offsets_all), slices)
            self._points[key] = cached
            if len(self._points) > self.maxsize:
                self._points.popitem(last=False)
        sl = cached[3][name]
        return pose, cached[0][sl], cached[1][sl], cached[2][sl]

    def clear(self) -> None:
        """Forget every cached evaluation (the registered point sets stay)."""
        self._poses.clear()
        self._points.clear()

    def forget(self, t: int) -> None:
        """Drop frame t's registered point sets (it left the window)."""
        self._sets.pop(t, None)
        self._unions.pop(t, None)


Evaluate = Callable[[gtsam.Values, bool], tuple[np.ndarray, list[np.ndarray] | None]]


def custom_factor(keys: Sequence[int], dims: Sequence[int], rows: int,
                  evaluate: Evaluate, name: str) -> gtsam.CustomFactor:
    """Wrap ``evaluate(values, linearize) -> (residual (rows,), [J_i (rows, dims[i])])`` into
    a CustomFactor with a unit noise model (``evaluate`` whitens and reweights itself).

    Every Jacobian's shape is checked before it reaches GTSAM, which would accept a wrong
    shape silently and crash on a missing one; a mismatch raises ValueError naming the term.
    """
    keys = list(keys)
    dims = tuple(int(d) for d in dims)

    def error_function(this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        linearize = H is not None
        r, jacobians = evaluate(values, linearize)
        if r.shape != (rows,):
            raise FgposerError(f"{name} factor: residual of shape {r.shape}, expected ({rows},)")
        if linearize:
            if jacobians is None or len(jacobians) != len(keys):
                raise FgposerError(f"{name} factor: expected {len(keys)} Jacobians, got "
                                 f"{0 if jacobians is None else len(jacobians)}")
            for i, (J, dim) in enumerate(zip(jacobians, dims, strict=True)):
                if J.shape != (rows, dim):
                    raise FgposerError(f"{name} factor: Jacobian {i} of shape {J.shape}, "
                                     f"expected ({rows}, {dim})")
                H[i] = J
        return r

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(rows), keys, error_function)


def root_and_q(J_root: np.ndarray, J_q: np.ndarray) -> list[np.ndarray]:
    """(M, d, 6) and (M, d, D) stacked Jacobians -> [(M*d, 6), (M*d, D)]."""
    m, d = J_root.shape[:2]
    return [J_root.reshape(m * d, POSE_DIM), J_q.reshape(m * d, J_q.shape[2])]


def confident_points(cache: FrameCache, frames: Sequence[int], segments: np.ndarray,
                     offsets: np.ndarray, confidence: np.ndarray, sigma: float,
                     keep: np.ndarray | None = None):
    """The points of a contact-type term that have a positive, finite confidence.

    Returns None when none is left, else (segments (n,), offsets (n, 3), whitening scale
    (n, 1) = sqrt(confidence) / sigma, the point set's cache name), with the set registered
    for every frame in ``frames``.
    """
    c = np.asarray(confidence, dtype=float)
    keep = np.isfinite(c) & (c > 0) & (True if keep is None else keep)
    if not keep.any():
        return None
    segments = np.asarray(segments, dtype=int)[keep]
    offsets = np.asarray(offsets, dtype=float).reshape(-1, 3)[keep]
    name = "soles:" + ",".join(map(str, segments)) + ":" + offsets.tobytes().hex()
    for f in frames:
        cache.register(f, name, segments, offsets)
    return segments, offsets, (np.sqrt(c[keep]) / sigma)[:, None], name
