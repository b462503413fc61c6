"""Clock steps in a camera's timestamps, found from the data and re-timed before the estimate.

A camera clock that jumps partway through a take (a network camera re-syncing, a receiver
restarting) leaves every later frame stamped off by the step: its keypoints show the body
``step`` seconds earlier than the IMUs read at its stamp. A step shows two ways, and both are
needed to tell it from dropped frames:

1. **In the stamps:** one frame interval that is not the camera's period (a step of +100 ms at
   60 fps makes one interval 117 ms; dropped frames make whole multiples of the period).
2. **In the motion:** the lag between the IMU and camera clocks, tracked over the take in
   windows of ``2 * WINDOW_HALF_S`` (:func:`lag_track`): each foot's image acceleration at the
   ankle keypoint is correlated with its foot IMU's world acceleration projected into the
   image, as ``sync.stamp_correlation`` does for the foot stamp, but at every step of a walk.
   On the bench's walk (realistic noise) the windows' lags scatter by about 5 ms, with
   correlations of 0.6-0.8.

A step is taken where a stamp anomaly sits between windows whose lags differ by more than
``MIN_STEP_S`` (before the first step, the calibrated offset stands in for windows too early
in the take to fit before it), consistently with the anomaly: the step is the anomaly's
excess over whole periods that best matches the lag change. The frames from there on are
re-timed by the step
(:func:`retime`), so that the calibrated clock offset holds again, and the estimator flags the
first of them ``CLOCK_STEP``. Without foot IMUs with accelerometers, or ankle keypoints, there
is no lag track and nothing is changed.

Not found: a step of a whole number of frame periods back in time (its stamps show no anomaly),
a step larger than ``MAX_LAG_S`` (outside the lags searched), slow drift (no anomaly), and steps
in a take that does not move its feet (no signal). See docs/reliability.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from fgposer.body import LAYOUTS
from fgposer.estimator import sync
from fgposer.estimator.calibration import Calibration
from fgposer.recording import Recording
from fgposer.timing import sample_period

WINDOW_HALF_S = 2.0  # each lag window spans 4 s (about four strides of a walk)
WINDOW_STEP_S = 1.0
LAG_GRID_S = 0.002  # the lags searched, then refined by a parabola through the best three
MAX_LAG_S = 0.3  # searched around the calibrated offset
MIN_CORRELATION = 0.5  # a window's peak correlation below this says nothing
MIN_STEP_S = 0.05  # a smaller change of lag is not told from the windows' scatter
MAX_MISMATCH_S = 0.04  # the stamps' step and the lags' change agree to within this
NEAR_WINDOWS = 3  # windows each side of a candidate that decide it
MIN_WINDOWS = 2  # ... of which at least this many must be good on each side
MAX_SPREAD_S = 0.03  # their lags' spread (max - min) on one side, else the track is unsure
ANOMALY_FRACTION = 0.5  # an interval off the period by this fraction of it is an anomaly


@dataclass(frozen=True)
class ClockStep:
    """A step in camera ``camera``'s clock: from the frame stamped ``at_s`` (as recorded) on,
    the stamps are ``step_s`` late (negative: early); ``lag_before_s`` and ``lag_after_s`` are
    the tracked IMU-minus-camera lags either side, ``correlation`` the worst of their windows'
    peaks."""

    camera: str
    at_s: float
    step_s: float
    lag_before_s: float
    lag_after_s: float
    correlation: float

    def describe(self) -> str:
        return (f"camera {self.camera}: its clock stepped {1e3 * self.step_s:+.0f} ms at "
                f"{self.at_s:.2f} s (the ankles' motion against the foot IMUs lags "
                f"{1e3 * self.lag_before_s:.0f} ms before, {1e3 * self.lag_after_s:.0f} ms "
                f"after); its frames from then on are re-timed by {-1e3 * self.step_s:+.0f} ms")


def _feet(rec: Recording, calibration: Calibration, camera: str):
    """Per foot with an accelerometer and an ankle keypoint: (IMU stream, its smoothed world
    acceleration (N, 3), the keypoint's image acceleration (F, 2) px/s², the projection of
    world accelerations into image accelerations at the keypoint (F, 2, 3))."""
    track, cam = rec.keypoints[camera], rec.cameras[camera]
    landmarks = LAYOUTS[track.layout].landmarks
    t = track.t_s
    dt = sample_period(t, fallback=math.nan)
    if not math.isfinite(dt) or len(t) < 10:
        return []
    feet = []
    for side in ("l", "r"):
        if f"{side}_ankle" not in landmarks:
            continue
        sensors = [n for n, imu in rec.imus.items()
                   if imu.segment == f"{side}_ankle" and imu.acc_m_s2 is not None
                   and len(imu.t_s) >= 10]
        if not sensors:
            continue
        k = landmarks.index(f"{side}_ankle")
        if (track.conf[:, k] > 0).mean() < 0.5:
            continue
        imu = rec.imus[sensors[0]]
        uv_smooth, acc_px = sync.keypoint_image_motion(track, np.ones(len(t), dtype=bool), k,
                                                       dt)
        feet.append((imu, sync.smoothed_free_acc(imu, calibration.R_world_imuworld), acc_px,
                     sync.world_to_image_acc(cam, uv_smooth)))
    return feet


def lag_track(rec: Recording, calibration: Calibration, camera: str,
              centres_s: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The IMU-minus-camera clock lag through the take, from the feet (module doc).

    Windows of ``2 * WINDOW_HALF_S`` centred at ``centres_s`` (default every
    ``WINDOW_STEP_S``); lags within ``MAX_LAG_S`` of the calibrated offset. Returns the
    centres (W,), the lags (W,) s (NaN where the window has too little, or its peak lies at
    the edge of the range searched) and the peak correlations (W,) (NaN likewise)."""
    track = rec.keypoints[camera]
    t = track.t_s
    if centres_s is None:
        centres_s = np.arange(t[0] + WINDOW_HALF_S, t[-1] - WINDOW_HALF_S + 1e-9, WINDOW_STEP_S)
    centres_s = np.asarray(centres_s, float)
    lags_out = np.full(len(centres_s), np.nan)
    corr_out = np.full(len(centres_s), np.nan)
    feet = _feet(rec, calibration, camera)
    if not feet:
        return centres_s, lags_out, corr_out
    n = int(round(2 * MAX_LAG_S / LAG_GRID_S))
    lags = calibration.clock_offset_s - MAX_LAG_S + LAG_GRID_S * np.arange(n + 1)
    for w, c in enumerate(centres_s):
        inside = (t >= c - WINDOW_HALF_S) & (t <= c + WINDOW_HALF_S)
        if inside.sum() < 10:
            continue
        tw = t[inside]
        num, den_c, den_p = np.zeros(len(lags)), 0.0, np.zeros(len(lags))
        for imu, acc, acc_px, P in feet:
            a = sync._interp_rows(tw[None, :] + lags[:, None], imu.t_s, acc)  # (L, T, 3)
            pred = np.einsum("tij,ltj->lti", P[inside], a)  # (L, T, 2)
            cc = acc_px[inside] - acc_px[inside].mean(axis=0)
            p = pred - pred.mean(axis=1, keepdims=True)
            num += np.einsum("ti,lti->l", cc, p)
            den_c += float((cc ** 2).sum())
            den_p += (p ** 2).reshape(len(lags), -1).sum(axis=-1)
        corr = num / np.sqrt(np.maximum(den_c * den_p, 1e-300))
        i = int(np.argmax(corr))
        if 0 < i < len(lags) - 1:
            lags_out[w] = lags[i] + LAG_GRID_S * sync._parabolic_peak(corr, i)
            corr_out[w] = corr[i]
    return centres_s, lags_out, corr_out


def _anomalies(t_s: np.ndarray) -> tuple[np.ndarray, float]:
    """Indices i of the frames whose interval from frame i - 1 is off the period by more than
    ``ANOMALY_FRACTION`` of it, and the period."""
    dt = sample_period(t_s, fallback=math.nan)
    if not math.isfinite(dt) or len(t_s) < 3:
        return np.zeros(0, dtype=int), dt
    gaps = np.diff(t_s)
    return np.flatnonzero(np.abs(gaps - dt) > ANOMALY_FRACTION * dt) + 1, dt


def find_clock_steps(rec: Recording, calibration: Calibration) -> list[ClockStep]:
    """The clock steps of every camera with keypoints (module doc), in time order."""
    steps = []
    # the calibrated offset was measured (at the foot stamp), not assumed
    calibrated = calibration.report.get("sync_method") not in (None, "none")
    for camera, track in rec.keypoints.items():
        if camera not in rec.cameras:
            continue
        t = track.t_s
        candidates, dt = _anomalies(t)
        if not len(candidates):
            continue
        # the lag track only in the windows either side of each candidate: a long take with
        # few anomalies costs little; many anomalies (a camera dropping frames all along)
        # share the track every WINDOW_STEP_S
        if len(candidates) * 2 * NEAR_WINDOWS * WINDOW_STEP_S < t[-1] - t[0]:
            m = np.arange(NEAR_WINDOWS) * WINDOW_STEP_S + WINDOW_HALF_S + 1e-3
            wanted = np.concatenate([np.r_[t[i - 1] - m, t[i] + m] for i in candidates])
            wanted = np.unique(wanted[(wanted >= t[0] + WINDOW_HALF_S)
                                      & (wanted <= t[-1] - WINDOW_HALF_S)])
        else:
            wanted = None
        centres, lags, corr = lag_track(rec, calibration, camera, wanted)
        good = np.isfinite(lags) & (corr >= MIN_CORRELATION)
        last_step = -np.inf  # windows before a candidate must not straddle an earlier step
        for i in candidates:
            tau_lo, tau_hi = t[i - 1], t[i]
            before = good & (centres + WINDOW_HALF_S <= tau_lo) & (
                centres - WINDOW_HALF_S >= last_step)
            after = good & (centres - WINDOW_HALF_S >= tau_hi)
            lb, la = lags[before][-NEAR_WINDOWS:], lags[after][:NEAR_WINDOWS]
            cb = corr[before][-NEAR_WINDOWS:]
            if len(lb) < MIN_WINDOWS and calibrated and last_step == -np.inf:
                # too early in the take for windows before it (the hold and the stamp are
                # still): the calibrated offset, measured at the stamp before it, stands in
                lb, cb = np.array([calibration.clock_offset_s]), np.array([np.inf])
            if not len(lb) or len(la) < MIN_WINDOWS:
                continue
            if np.ptp(lb) > MAX_SPREAD_S or np.ptp(la) > MAX_SPREAD_S:
                continue
            change = float(np.median(la) - np.median(lb))  # the lag after minus before
            if abs(change) < MIN_STEP_S:
                continue
            # the stamps' step, up to whole periods (frames dropped with it): the fewest
            # periods that make it agree with the lags' change
            excess = float(tau_hi - tau_lo - dt)
            ks = sorted(range(-int(2 * MAX_LAG_S / dt) - 1, int(2 * MAX_LAG_S / dt) + 2),
                        key=abs)
            fits = [excess - k * dt for k in ks if abs(excess - k * dt + change)
                    <= MAX_MISMATCH_S and abs(excess - k * dt) >= MIN_STEP_S]
            if not fits:
                continue
            step = fits[0]
            worst = float(min(cb.min(), corr[after][:NEAR_WINDOWS].min()))
            steps.append(ClockStep(camera, float(tau_hi), step, float(np.median(lb)),
                                   float(np.median(la)), worst))
            last_step = float(tau_hi)
    return sorted(steps, key=lambda s: (s.at_s, s.camera))


def retime(rec: Recording, steps: list[ClockStep]) -> Recording:
    """``rec`` with each camera's frames from each step on re-timed by minus the step (the
    steps before a frame add up). The times stay strictly increasing: a frame that would not
    come after the one before it is dropped."""
    if not steps:
        return rec
    keypoints = dict(rec.keypoints)
    for camera in {s.camera for s in steps}:
        track = keypoints[camera]
        shift = np.zeros(len(track.t_s))
        for s in steps:
            if s.camera == camera:
                shift[track.t_s >= s.at_s] -= s.step_s
        t = track.t_s + shift
        keep = np.r_[True, t[1:] > np.maximum.accumulate(t)[:-1]]
        keypoints[camera] = replace(track, t_s=t[keep], uv_px=track.uv_px[keep],
                                    conf=track.conf[keep])
    return replace(rec, keypoints=keypoints)


__all__ = ["ClockStep", "find_clock_steps", "lag_track", "retime"]
