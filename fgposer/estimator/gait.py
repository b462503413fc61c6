"""Gait from the IMUs alone: stance phases, strides and which way the subject walks.

Used by the calibration to find the subject's heading in the IMU world when no sensor is
strapped with known axes (:func:`walking_heading`), to tell a T-pose from an N-pose by the
arms' swing, and by the docs' gait-cycle plots (:func:`foot_strikes`).

- **Stance** (:func:`stance`): a foot is flat on the floor where its IMU turns slower than
  ``STANCE_RATE_DEG_S`` and its |specific force| is within ``STANCE_ACC_M_S2`` of gravity,
  both averaged over ``STANCE_SMOOTH_S``.
- **Strides** (:func:`foot_strides`): between two stance phases of one foot the free
  acceleration is integrated twice, the velocity pinned to zero at both ends (a zero-velocity
  update, ZUPT, as in foot-mounted pedestrian dead reckoning: Foxlin 2005, IEEE CG&A
  25(6):38-46), which gives each stride's displacement to a few cm.
- **Swings** (:func:`swing_directions`): without foot IMUs, a shank or thigh swings about the
  mediolateral axis; the fastest turns are the forward swings, so the principal axis of its
  world angular velocity and the sign of its peaks give the walking direction.

Either way a direction of travel d_k (horizontal, IMU world) comes with its time. The heading
follows by assuming the subject walks forward: the reference sensor, mean orientation
R_ref,hold during the hold, moves the pelvis's forward axis as x(t) = A(t) Rz(psi) e_x with
A(t) = R_ref(t) R_ref,hold^T, and psi maximises sum_k d_k . x(t_k) (a turn between the hold
and the walk is thereby accounted for).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter, uniform_filter1d

from fgposer.constants import GRAVITY_M_S2
from fgposer.geometry import angle_between, log_so3, quat_wxyz_to_matrix
from fgposer.recording import ImuStream
from fgposer.timing import sample_period

STANCE_RATE_DEG_S = 40.0  # a foot flat on the floor turns slower than this ...
STANCE_ACC_M_S2 = 1.0  # ... and its |f| is this close to gravity ...
STANCE_SMOOTH_S = 0.05  # ... averaged over this window
MIN_STANCE_S = 0.04
# a stride: a foot's swing between two stances, this long (s) and this far (m, horizontal)
STRIDE_DURATION_S = (0.2, 2.0)
STRIDE_LENGTH_M = (0.4, 3.0)
MAX_STRIDE_RISE_M = 0.3  # a stride that climbs more than this is not level walking
# swings of a shank or thigh: peaks of the angular velocity along the mediolateral axis
SWING_PEAK_DEG_S = 150.0
SWING_WINDOW_S = 4.0  # the principal axis is taken over this window around each peak
MIN_STEPS = 3  # fewer strides or swings: no walking heading
MAX_STEPS = 12  # the first this many after the hold
OUTLIER_DEG = 45.0  # per-step headings this far from the median are dropped


@dataclass(frozen=True)
class Stride:
    """One swing of one foot, IMU clock: from ``t0_s`` (end of a stance) to ``t1_s`` (start
    of the next), its displacement (3,) m in the IMU world."""

    sensor: str
    t0_s: float
    t1_s: float
    displacement_m: np.ndarray


@dataclass(frozen=True)
class WalkingHeading:
    """The subject's heading in the IMU world during the hold, from walking.

    Attributes:
        psi_rad: angle about z of the pelvis's forward axis in the IMU world, rad.
        steps: how many strides (or swings) it rests on; spread_deg: the circular standard
            deviation of their single-step estimates; method: "foot strides" or "limb swings";
        window_s: (first, last) step time, IMU clock; sensors: the IMUs used.
    """

    psi_rad: float
    steps: int
    spread_deg: float
    method: str
    window_s: tuple[float, float]
    sensors: tuple[str, ...]
    forward_share: float | None = None


# forward or backward: the knee flexes one way only, so at a leg's largest flexion in a step
# the shank's lower end (relative to the thigh's) points to the subject's back: against the
# direction of travel when walking forward, along it when walking backward (which the
# strides and swings alone cannot tell apart: backward walking is close to forward walking
# played backward). Looked for this long around each step (s); a flexion smaller than
# MIN_FLEXION_DEG says nothing.
FLEXION_MARGIN_S = 0.3
MIN_FLEXION_DEG = 15.0
_DOWN = np.array([0.0, 0.0, -1.0])


def _bone_down(imu: ImuStream, R_hold: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """(N, 3): the bone's axis that pointed down in the hold (legs straight, upright), in
    the IMU world at the times t_s: R(t) R_hold^T (0, 0, -1), linearly interpolated."""
    v = _rotations(imu) @ (R_hold.T @ _DOWN)
    return np.stack([np.interp(t_s, imu.t_s, v[:, i]) for i in range(3)], -1)


def forward_share(imus: dict[str, ImuStream], R_imuworld_hold: dict[str, np.ndarray],
                  steps: list[tuple[float, float, np.ndarray, str]]) -> float | None:
    """The share of ``steps`` (t0, t1 IMU clock s, horizontal direction of travel (3,), the
    side "l" or "r") in which the leg's knee flexes against the direction of travel (above);
    None when no step has a shank IMU to tell (with a thigh IMU too the flexion is the
    shank's axis less the thigh's, else the shank's tilt from vertical)."""
    votes = []
    for t0, t1, d, side in steps:
        shank = next((s for s, i in imus.items()
                      if i.segment == f"{side}_knee" and s in R_imuworld_hold), None)
        if shank is None:
            continue
        thigh = next((s for s, i in imus.items()
                      if i.segment == f"{side}_hip" and s in R_imuworld_hold), None)
        imu = imus[shank]
        rows = (imu.t_s >= t0 - FLEXION_MARGIN_S) & (imu.t_s <= t1 + FLEXION_MARGIN_S)
        if rows.sum() < 3:
            continue
        t = imu.t_s[rows]
        flex = _bone_down(imu, R_imuworld_hold[shank], t)
        flex -= _bone_down(imus[thigh], R_imuworld_hold[thigh], t) if thigh else _DOWN
        flex[:, 2] = 0.0
        size = np.linalg.norm(flex, axis=1)
        k = int(np.argmax(size))
        if size[k] < 2.0 * np.sin(0.5 * np.deg2rad(MIN_FLEXION_DEG)):
            continue
        votes.append(float(flex[k] @ d) < 0.0)
    return float(np.mean(votes)) if votes else None


def _rotations(imu: ImuStream) -> np.ndarray:
    return quat_wxyz_to_matrix(imu.quat_wxyz)


def _period(imu: ImuStream) -> float:
    return sample_period(imu.t_s, fallback=1.0)


def rate_of_turn(imu: ImuStream, baseline_s: float = STANCE_SMOOTH_S) -> np.ndarray:
    """(N,) rad/s: the angle between the orientations ``baseline_s`` apart centred on each
    sample, over their time apart (a baseline of a few samples, because the orientation
    noise of an AHRS differentiated sample to sample reads tens of deg/s)."""
    R = _rotations(imu)
    n = len(R)
    h = max(1, int(round(0.5 * baseline_s / _period(imu))))
    if n < 2 * h + 1:
        return np.zeros(n)
    rate = angle_between(R[:-2 * h], R[2 * h:]) / (imu.t_s[2 * h:] - imu.t_s[:-2 * h])
    return np.r_[np.full(h, rate[0]), rate, np.full(h, rate[-1])]


def angular_velocity_world(imu: ImuStream) -> np.ndarray:
    """(N, 3) rad/s in the IMU world: Log(R(k+1) R(k)^T) / dt (the last repeats)."""
    R = _rotations(imu)
    if len(R) < 2:
        return np.zeros((len(R), 3))
    w = log_so3(R[1:] @ np.swapaxes(R[:-1], 1, 2)) / np.diff(imu.t_s)[:, None]
    return np.vstack([w, w[-1:]])


def free_acceleration(imu: ImuStream) -> np.ndarray:
    """(N, 3) m/s² in the IMU world, gravity removed: R f - (0, 0, g); NaN without an
    accelerometer."""
    if imu.acc_m_s2 is None:
        return np.full((len(imu.t_s), 3), np.nan)
    return np.einsum("nij,nj->ni", _rotations(imu), imu.acc_m_s2) - [0.0, 0.0, GRAVITY_M_S2]


def stance(imu: ImuStream) -> np.ndarray:
    """(N,) bool: the sensor's foot is flat on the floor (module docstring); all False
    without an accelerometer."""
    if imu.acc_m_s2 is None or len(imu.t_s) < 3:
        return np.zeros(len(imu.t_s), dtype=bool)
    w = max(1, int(round(STANCE_SMOOTH_S / _period(imu))))
    rate = np.rad2deg(rate_of_turn(imu, 2.0 * STANCE_SMOOTH_S))
    acc = uniform_filter1d(np.abs(np.linalg.norm(imu.acc_m_s2, axis=1) - GRAVITY_M_S2), w,
                           mode="nearest")
    still = (rate < STANCE_RATE_DEG_S) & (acc < STANCE_ACC_M_S2)
    # drop stances shorter than MIN_STANCE_S (a sample or two of a fast foot turning back)
    edges = np.diff(np.r_[0, still.astype(np.int8), 0])
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        if imu.t_s[b - 1] - imu.t_s[a] < MIN_STANCE_S:
            still[a:b] = False
    return still


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of ``mask``."""
    edges = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def foot_strides(sensor: str, imu: ImuStream, after_s: float = -np.inf) -> list[Stride]:
    """The strides of a foot IMU after ``after_s`` (IMU clock), by ZUPT (module docstring).

    Kept: swings of ``STRIDE_DURATION_S`` that moved ``STRIDE_LENGTH_M`` horizontally and
    rose less than ``MAX_STRIDE_RISE_M``.
    """
    still = stance(imu)
    if not still.any():
        return []
    t = imu.t_s
    acc = free_acceleration(imu)
    out = []
    runs = _runs(still)
    for (_, end), (start, _) in zip(runs[:-1], runs[1:], strict=True):
        a, b = end - 1, start  # last still sample before the swing, first one after
        if t[a] < after_s:
            continue
        duration = t[b] - t[a]
        if not STRIDE_DURATION_S[0] <= duration <= STRIDE_DURATION_S[1]:
            continue
        if np.any(np.diff(t[a:b + 1]) > 2.5 * _period(imu)):
            continue  # a packet gap inside the swing: the integral would be wrong
        dt = np.diff(t[a:b + 1])[:, None]
        v = np.vstack([np.zeros((1, 3)), np.cumsum(0.5 * (acc[a:b] + acc[a + 1:b + 1]) * dt,
                                                   axis=0)])
        v -= ((t[a:b + 1] - t[a]) / duration)[:, None] * v[-1]  # v = 0 at both stances
        d = np.sum(0.5 * (v[:-1] + v[1:]) * dt, axis=0)
        length = float(np.hypot(d[0], d[1]))
        if STRIDE_LENGTH_M[0] <= length <= STRIDE_LENGTH_M[1] and abs(d[2]) < MAX_STRIDE_RISE_M:
            out.append(Stride(sensor, float(t[a]), float(t[b]), d))
    return out


def swing_directions(imu: ImuStream, after_s: float = -np.inf
                     ) -> list[tuple[float, np.ndarray]]:
    """(time, horizontal unit direction of travel (3,)) at each forward swing of a shank or
    thigh IMU after ``after_s`` (module docstring): the swing is a peak of the angular
    velocity along the mediolateral axis m (the principal horizontal axis of the angular
    velocity over ``SWING_WINDOW_S``), and a hanging bone whose foot end swings forward turns
    by w m with the direction of travel sign(w) (z x m)."""
    t = imu.t_s
    # a median over 5 samples: single-sample spikes (an AHRS correcting itself, a foot's
    # impact) would otherwise pass for the fastest swings
    w = median_filter(angular_velocity_world(imu), size=(5, 1), mode="nearest")
    w[:, 2] = 0.0  # turning about the vertical says nothing of the swing axis
    speed = np.linalg.norm(w, axis=1)
    n = len(t)
    peaks = np.flatnonzero((speed[1:-1] > np.deg2rad(SWING_PEAK_DEG_S))
                           & (speed[1:-1] >= speed[:-2]) & (speed[1:-1] > speed[2:])) + 1
    out: list[tuple[float, np.ndarray]] = []
    last = -np.inf
    for k in peaks:
        if t[k] < after_s or t[k] - last < 0.3:
            continue
        inside = np.abs(t - t[k]) <= 0.5 * SWING_WINDOW_S
        if inside.sum() < 0.5 * SWING_WINDOW_S / _period(imu) or k in (0, n - 1):
            continue
        # principal axis of the horizontal angular velocity around the peak
        _, _, Vt = np.linalg.svd(w[inside][:, :2], full_matrices=False)
        m = np.array([Vt[0, 0], Vt[0, 1], 0.0])
        # the forward swings are the fast ones: the side of m with the larger fast turns
        along = w[inside] @ m
        sign = 1.0 if np.percentile(along, 95) > -np.percentile(along, 5) else -1.0
        if w[k] @ m * sign <= 0:
            continue  # this peak is a backward turn
        d = sign * np.cross([0.0, 0.0, 1.0], m)
        out.append((float(t[k]), d / np.linalg.norm(d)))
        last = t[k]
    return out


def _circular(angles: np.ndarray, weights: np.ndarray) -> tuple[float, float]:
    """Weighted circular mean (rad) and circular standard deviation (deg)."""
    c = np.sum(weights * np.cos(angles)) / weights.sum()
    s = np.sum(weights * np.sin(angles)) / weights.sum()
    r = min(float(np.hypot(c, s)), 1.0)
    return float(np.arctan2(s, c)), float(np.rad2deg(np.sqrt(-2.0 * np.log(max(r, 1e-12)))))


def walking_heading(imus: dict[str, ImuStream], reference: str,
                    R_imuworld_ref_hold: np.ndarray, after_s: float,
                    R_imuworld_hold: dict[str, np.ndarray] | None = None
                    ) -> WalkingHeading | None:
    """The subject's heading psi in the IMU world during the hold, from the first steps of
    walking after ``after_s`` (IMU clock); None when fewer than ``MIN_STEPS`` are found.

    Args:
        imus: sensor -> stream (segments as canonical joint names).
        reference: the sensor on the pelvis (its orientation carries the heading from the
            hold to each step); R_imuworld_ref_hold: (3, 3) its mean orientation in the hold.
        after_s: the end of the hold, IMU clock.
        R_imuworld_hold: sensor -> (3, 3) every sensor's mean hold orientation, to tell
            forward from backward walking (:func:`forward_share`); None: not told.
    """
    # (t0, t1, direction, weight, side)
    steps: list[tuple[float, float, np.ndarray, float, str]] = []
    used: list[str] = []
    method = "foot strides"
    for sensor, imu in imus.items():
        if imu.segment in ("l_ankle", "r_ankle"):
            strides = foot_strides(sensor, imu, after_s)
            steps += [(s.t0_s, s.t1_s, s.displacement_m * [1, 1, 0],
                       float(np.hypot(*s.displacement_m[:2])), imu.segment[0])
                      for s in strides]
            used += [sensor] if strides else []
    if len(steps) < MIN_STEPS:
        steps, used, method = [], [], "limb swings"
        for sensor, imu in imus.items():
            if imu.segment in ("l_knee", "r_knee", "l_hip", "r_hip"):
                swings = swing_directions(imu, after_s)
                steps += [(t, t, d, 1.0, imu.segment[0]) for t, d in swings]
                used += [sensor] if swings else []
    if len(steps) < MIN_STEPS:
        return None
    steps = sorted(steps, key=lambda s: s[0])[:MAX_STEPS * max(1, len(used))]
    ref = imus[reference]
    R_ref = _rotations(ref)
    psi_k, weights = [], []
    for t0, t1, d, weight, _ in steps:
        inside = (ref.t_s >= t0) & (ref.t_s <= t1)
        if not inside.any():
            inside = np.abs(ref.t_s - 0.5 * (t0 + t1)) == np.abs(ref.t_s - 0.5 * (t0 + t1)).min()
        # A = R_ref(t) R_ref,hold^T, averaged over the step (the pelvis sways +-5 deg)
        A = np.mean(R_ref[inside], axis=0) @ R_imuworld_ref_hold.T
        v = A.T @ (d / np.linalg.norm(d))
        psi_k.append(np.arctan2(v[1], v[0]))
        weights.append(weight)
    psi_k, weights = np.array(psi_k), np.array(weights)
    centre, _ = _circular(psi_k, weights)
    keep = np.abs(np.angle(np.exp(1j * (psi_k - centre)))) <= np.deg2rad(OUTLIER_DEG)
    if keep.sum() < MIN_STEPS:
        return None
    psi, spread = _circular(psi_k[keep], weights[keep])
    times = [s[0] for s, k in zip(steps, keep, strict=True) if k]
    share = None if R_imuworld_hold is None else forward_share(
        imus, R_imuworld_hold, [(t0, t1, d / np.linalg.norm(d), side)
                                for (t0, t1, d, _, side), k in zip(steps, keep, strict=True)
                                if k])
    return WalkingHeading(psi, int(keep.sum()), spread, method, (min(times), max(times)),
                          tuple(sorted(used)), share)


HEEL_STRIKE_SEARCH_S = 0.4  # a heel strike is looked for this long before the foot is flat
SWING_RATE_RAD_S = 2.0  # the foot turns faster than this in swing and just after the strike


def foot_strikes(imu: ImuStream, after_s: float = -np.inf) -> np.ndarray:
    """Times (s, IMU clock) of the foot's heel strikes.

    In swing the foot turns toes-up; when the heel lands it turns back toes-down to the
    floor. The rate of turn therefore dips to a sharp minimum at the strike and rises again
    (above ``SWING_RATE_RAD_S``) before the foot is flat. The strike is that minimum, within
    ``HEEL_STRIKE_SEARCH_S`` before each stance (:func:`stance`) starts; a stance without one
    (a foot set down flat, a shuffle) gives no strike. On the OpenSense Xsens walk the
    minimum falls on the knee's full extension at the end of swing, to a sample or two, and
    0.1-0.2 s before the foot is flat (which a stance start or the largest impact would
    give instead). Empty without an accelerometer (no stance detection)."""
    if imu.acc_m_s2 is None or len(imu.t_s) < 3:
        return np.zeros(0)
    t = imu.t_s
    rate = np.linalg.norm(angular_velocity_world(imu), axis=1)
    out = []
    for a, _ in _runs(stance(imu)):
        if t[a] < after_s:
            continue
        idx = np.flatnonzero((t >= t[a] - HEEL_STRIKE_SEARCH_S) & (t <= t[a]))
        best = None
        for j in range(1, len(idx) - 1):
            k = idx[j]
            if rate[k] <= rate[k - 1] and rate[k] <= rate[k + 1] \
                    and rate[k + 1:a + 1].max(initial=0.0) > SWING_RATE_RAD_S \
                    and rate[idx[0]:k].max(initial=0.0) > SWING_RATE_RAD_S \
                    and (best is None or rate[k] < rate[best]):
                best = k
        if best is not None:
            out.append(t[best])
    return np.array(out)
