"""A procedural walk that needs no files: the embedded default motion.

Joint angles come from published normative gait curves, sampled at a few phases of the gait
cycle and smoothed with a periodic Fourier series; the root follows from the feet (the lowest
sole point of the body stays where it is on the floor), so feet do not slide and the step
length emerges from leg geometry and joint angles. The hip and knee amplitudes are scaled to
reach the requested step length, and the cadence then follows from the requested speed.

Normative curves (sagittal plane, degrees, % of the gait cycle from heel strike): read from
Perry, J. & Burnfield, J. M. (2010), *Gait Analysis: Normal and Pathological Function*, 2nd
ed., SLACK, ch. 4-7 (hip, knee, ankle, toe), and Winter, D. A. (2009), *Biomechanics and Motor
Control of Human Movement*, 4th ed., Appendix A (pelvis, hip ab/adduction); arm swing after
Meyns, P. et al. (2013), "How to measure arm swing in gait", Gait Posture 38(4):555-562
(shoulder +-15-25 deg, elbow 15-35 deg flexion, opposite to the ipsilateral leg). Values are
rounded readings of the plotted means, accurate to a few degrees.

The motion starts with a T-pose hold (IMU calibration), lowers the arms, stamps the right foot
once (camera-IMU synchronisation, as the paper does; the stamp is
``fgposer.sim.protocol.add_foot_stamp``), then walks a straight line, a circle or a
figure-eight. ``Motion.events`` holds "tpose_end" and "stamp" (impact time).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgposer.body import Skeleton, forward_kinematics
from fgposer.body.kinematics import lowest_point
from fgposer.errors import FgposerError
from fgposer.geometry import exp_so3, log_so3
from fgposer.sim.motion import Motion, smootherstep
from fgposer.sim.protocol import add_foot_stamp

# (gait-cycle %, degrees); positive = the DoF's named motion (skeleton.py conventions)
GAIT_TABLES: dict[str, tuple[tuple[float, float], ...]] = {
    "hip_flexion": ((0, 30), (10, 27), (20, 20), (30, 12), (40, 3), (50, -8), (55, -10),
                    (60, -5), (65, 5), (70, 15), (80, 27), (87, 33), (95, 31)),
    "knee_flexion": ((0, 5), (5, 10), (15, 18), (25, 12), (35, 6), (45, 5), (55, 15),
                     (62, 38), (70, 58), (73, 62), (80, 50), (90, 20), (97, 6)),
    "ankle_dorsiflexion": ((0, 0), (5, -5), (10, -3), (20, 5), (30, 8), (45, 12), (50, 10),
                           (58, -5), (62, -18), (65, -15), (75, -5), (85, 0)),
    "toe_extension": ((0, 10), (10, 0), (40, 0), (50, 15), (58, 40), (62, 45), (68, 20),
                      (75, 10)),
    "hip_abduction": ((0, -2), (15, -6), (40, -3), (60, 5), (75, 7), (90, 2)),
    # pelvis relative to the walking direction, for the side whose cycle this is
    "pelvis_rotation": ((0, 5), (25, 0), (50, -5), (75, 0)),  # deg, leading side forward
    # this side's iliac crest up (positive): it rises in its own stance as the other drops
    "pelvis_obliquity": ((0, 0), (15, 4), (35, 1), (50, 0), (65, -4), (85, -1)),
    "pelvis_tilt": ((0, 1), (15, -1), (50, 1), (65, -1)),  # two cycles per stride
}
# Perry & Burnfield's hip angles are thigh-to-pelvis with the pelvis tilted forward by about
# 10 deg on average; our pelvis is upright, so that tilt is taken off the hip flexion.
PELVIS_ANTERIOR_TILT_DEG = 10.0
ARM_SWING_DEG = 20.0  # shoulder sagittal swing amplitude at the reference step length
ELBOW_MEAN_DEG, ELBOW_SWING_DEG = 25.0, 10.0
ARM_HANG_DEG = -82.0  # shoulder abduction component with the arms down (8 deg off vertical)
_HARMONICS = 6


def _periodic_fourier(table: tuple[tuple[float, float], ...], harmonics: int = _HARMONICS):
    """Fit a periodic Fourier series to (percent, deg) samples; return f(phase) -> rad."""
    pct = np.array([p for p, _ in table]) / 100.0
    deg = np.array([v for _, v in table])
    # densify by periodic linear interpolation so that the fit follows the table's shape
    dense = np.linspace(0.0, 1.0, 200, endpoint=False)
    values = np.interp(dense, np.append(pct, pct[0] + 1.0), np.append(deg, deg[0]),
                       period=1.0)
    k = np.arange(1, harmonics + 1)
    basis = np.concatenate([np.ones((dense.size, 1)), np.cos(2 * np.pi * np.outer(dense, k)),
                            np.sin(2 * np.pi * np.outer(dense, k))], axis=1)
    coef = np.linalg.lstsq(basis, np.deg2rad(values), rcond=None)[0]

    def curve(phase: np.ndarray) -> np.ndarray:
        phase = np.asarray(phase, dtype=float)[..., None]
        return (coef[0] + np.cos(2 * np.pi * phase * k) @ coef[1:harmonics + 1]
                + np.sin(2 * np.pi * phase * k) @ coef[harmonics + 1:])

    return curve


_CURVES = {name: _periodic_fourier(table) for name, table in GAIT_TABLES.items()}


MAX_DURATION_S = 3600.0  # the longest walk simulated


PATHS = ("straight", "circle", "figure8", "turn")
TURN_AFTER_M = 1.0  # the "turn" path walks this far before it turns


@dataclass(frozen=True)
class WalkParams:
    """Parameters of the procedural walk.

    speed_m_s: walking speed once under way (self-selected adult speed is about 1.3 m/s).
    step_length_m: one step (heel strike to the other heel strike); None gives 0.4 x height,
        typical of self-selected adult walking (0.7 m at 1.75 m).
    path: "straight", "circle", "figure8" (two tangent circles of radius radius_m) or "turn"
        (straight for ``TURN_AFTER_M``, a 90 degree left turn of radius radius_m, straight).
    duration_s: total length including the T-pose hold and the stamp.
    """

    height_m: float = 1.75
    speed_m_s: float = 1.2
    step_length_m: float | None = None
    path: str = "circle"
    radius_m: float = 2.0
    duration_s: float = 20.0
    rate_hz: float = 60.0
    tpose_s: float = 2.0
    heading_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.path not in PATHS:
            raise FgposerError(f"path: expected one of {', '.join(PATHS)}, got {self.path!r}")
        for name in ("speed_m_s", "radius_m", "duration_s", "rate_hz", "tpose_s"):
            if not 0 < getattr(self, name) < float("inf"):
                raise FgposerError(f"{name}: expected a positive number, got {getattr(self, name)}")
        if self.duration_s > MAX_DURATION_S:  # checked before anything is allocated
            raise FgposerError(f"duration_s: expected at most {MAX_DURATION_S:.0f} s (an "
                               f"hour), got {self.duration_s:g}")
        if not 10.0 <= self.rate_hz <= 1000.0:
            raise FgposerError(f"rate_hz: expected 10-1000 Hz, got {self.rate_hz:g}")
        if self.step_length_m is not None and not 0.2 <= self.step_length_m <= 1.2:
            raise FgposerError(f"step_length_m: expected 0.2-1.2 m, got {self.step_length_m}")
        if self.duration_s < self.tpose_s + 4.0:
            raise FgposerError(f"duration_s: expected at least tpose_s + 4 s (hold, arms down, "
                             f"stamp, first steps), got {self.duration_s}")


def _set(q: np.ndarray, skel: Skeleton, dof: str, values: np.ndarray) -> None:
    q[:, skel.dof_index(dof)] = values


def _shoulder_components(skel: Skeleton, side: str, swing: np.ndarray) -> np.ndarray:
    """Rotation-vector components (F, 3) of an arm hanging down and swinging by ``swing``
    rad (forward positive) in the sagittal plane."""
    j = skel.joint_index(f"{side}_shoulder")
    A = skel.dof_axes[skel.dof_slices[j]].T  # columns = component axes
    lateral = 1.0 if side == "l" else -1.0
    hang = exp_so3(np.array([np.deg2rad(ARM_HANG_DEG) * lateral, 0.0, 0.0]))
    flex = exp_so3(swing[:, None] * np.array([0.0, -1.0, 0.0]))  # forward about -y
    return log_so3(flex @ hang) @ A  # A is a signed permutation: its inverse is A^T


def _swing_bump(phase: np.ndarray) -> np.ndarray:
    """0..1..0 over the swing phase (60%-100% of the cycle), peaking at 80%."""
    x = np.clip((np.mod(phase, 1.0) - 0.6) / 0.4, 0.0, 1.0)
    return np.sin(np.pi * x) ** 2


def _joint_angles(skel: Skeleton, t: np.ndarray, p: WalkParams, amp: float, cadence_hz: float,
                  clearance_rad: float = 0.0):
    """Joint angles (F, D), pelvis (yaw-free) rotation (F, 3, 3), the right leg's gait phase
    (F,) in strides (heel strike at integers) and the stamp's impact time. ``clearance_rad``
    adds knee flexion (and half as much dorsiflexion) in swing, so that the swing foot clears
    the floor on our leg geometry."""
    F = len(t)
    q = np.zeros((F, skel.n_dof))
    t_arms = p.tpose_s  # arms come down over 0.8 s
    t_lift, t_impact = p.tpose_s + 1.2, p.tpose_s + 1.6  # right foot lifts, then stamps
    t_walk = p.tpose_s + 2.4
    arms = smootherstep((t - t_arms) / 0.8)
    add_foot_stamp(skel, q, t, t_lift)
    # Gait initiation: from standing, lift the right foot into its mid-swing pose (0.5 s,
    # the left leg upright beside it), then run the cycle from there with the cadence rising
    # from zero to full over GAIT_RAMP_S: a slow first step, no sliding double support.
    gait = smootherstep((t - (t_walk - 0.5)) / 0.5)
    dt = np.diff(t, prepend=t[0])
    rate = cadence_hz * smootherstep((t - t_walk) / GAIT_RAMP_S)
    phase_r = GAIT_START_PHASE + np.cumsum(rate * dt)  # strides, right heel strike at 0


    for side, phase in (("r", phase_r), ("l", phase_r + 0.5)):
        for name in ("hip_flexion", "knee_flexion", "ankle_dorsiflexion", "toe_extension",
                     "hip_abduction"):
            joint, dof = name.split("_", 1)
            curve = _CURVES[name](phase)
            if name == "hip_flexion":
                # the step-length knob: scale the swing about its mean; and measure the thigh
                # from the vertical, not from the anteriorly tilted pelvis of the source data
                mean = _CURVES[name](np.linspace(0.0, 1.0, 64, endpoint=False)).mean()
                curve = mean + amp * (curve - mean) - np.deg2rad(PELVIS_ANTERIOR_TILT_DEG)
            q[:, skel.dof_index(f"{side}_{joint}_{dof}")] += gait * curve
        bump = gait * clearance_rad * _swing_bump(phase)
        q[:, skel.dof_index(f"{side}_knee_flexion")] += bump
        q[:, skel.dof_index(f"{side}_ankle_dorsiflexion")] += 0.5 * bump
        # arms hang from the T-pose, then swing opposite to their own leg
        other = phase + 0.5
        swing = gait * np.deg2rad(ARM_SWING_DEG) * amp * np.cos(2 * np.pi * other)
        sl = skel.dof_slices[skel.joint_index(f"{side}_shoulder")]
        q[:, sl] = arms[:, None] * _shoulder_components(skel, side, swing)
        _set(q, skel, f"{side}_elbow_flexion",
             arms * np.deg2rad(ELBOW_MEAN_DEG)
             + gait * np.deg2rad(ELBOW_SWING_DEG) * np.cos(2 * np.pi * other))
    # flat foot in mid-stance: the tables' few degrees of error against our leg geometry
    # would otherwise rock the planted foot between heel and ball
    _flatten_stance_feet(skel, q, {"r": phase_r, "l": phase_r + 0.5}, gait)
    # pelvis (driven by the right side's cycle) and counter-rotating thorax, steady head
    rot = gait * _CURVES["pelvis_rotation"](phase_r)
    obl = gait * _CURVES["pelvis_obliquity"](phase_r)  # right side up
    tilt = gait * _CURVES["pelvis_tilt"](2.0 * phase_r)
    _set(q, skel, "spine2_rotation", -0.5 * rot)
    _set(q, skel, "spine3_rotation", -0.7 * rot)
    _set(q, skel, "neck_rotation", 0.2 * rot)
    _set(q, skel, "spine1_lateral_bend", -0.5 * obl)
    zeros = np.zeros(F)
    R_pelvis = exp_so3(np.stack([zeros, zeros, rot], -1)) @ exp_so3(
        np.stack([zeros, tilt, zeros], -1)) @ exp_so3(np.stack([-obl, zeros, zeros], -1))
    # (a rotation about -x raises the right (-y) side)
    return q, R_pelvis, phase_r, t_impact


def _flatten_stance_feet(skel: Skeleton, q: np.ndarray, phases: dict[str, np.ndarray],
                         gait: np.ndarray) -> None:
    """Set the ankle so that the foot is level with the floor from 10% to 40% of the cycle
    (foot-flat stance), blending smoothly into the table's angle at both ends."""
    # foot pitch (toe up positive) is linear in the dorsiflexion angle with unit slope
    pose = forward_kinematics(skel, np.eye(4), q)
    for side, phase in phases.items():
        foot_x = pose.R_world_joint[:, skel.joint_index(f"{side}_ankle"), :, 0]
        pitch = np.arctan2(foot_x[:, 2], np.hypot(foot_x[:, 0], foot_x[:, 1]))
        cycle = np.mod(phase, 1.0)
        window = smootherstep((cycle - 0.04) / 0.08) * (1.0 - smootherstep((cycle - 0.36) / 0.1))
        q[:, skel.dof_index(f"{side}_ankle_dorsiflexion")] -= gait * window * pitch


def _heading(distance: np.ndarray, p: WalkParams) -> np.ndarray:
    """Walking heading (rad) as a function of the distance walked (m)."""
    psi0 = np.deg2rad(p.heading_deg)
    if p.path == "straight":
        return psi0 + 0.0 * distance
    if p.path == "circle":
        return psi0 + distance / p.radius_m
    if p.path == "turn":  # straight, a 90 degree left turn on radius_m, straight again
        return psi0 + np.clip((distance - TURN_AFTER_M) / p.radius_m, 0.0, 0.5 * np.pi)
    # figure-eight: alternate left and right circles, each a full turn
    loop = 2.0 * np.pi * p.radius_m
    n = np.floor(distance / loop)
    within = distance - n * loop
    sign = np.where(n % 2 == 0, 1.0, -1.0)
    return psi0 + sign * within / p.radius_m


def _anchor_root(skel: Skeleton, R_pelvis_local: np.ndarray, q: np.ndarray,
                 p: WalkParams) -> tuple[np.ndarray, float]:
    """Root poses (F, 4, 4) that keep the lowest sole point where it is on the floor, and the
    distance walked (m). The heading follows the path as a function of that distance."""
    F = len(q)
    segments, offsets = zip(*(skel.sole_points(side) for side in ("l", "r")), strict=True)
    segments, offsets = np.concatenate(segments), np.concatenate(offsets)
    T0 = np.tile(np.eye(4), (F, 1, 1))
    T0[:, :3, :3] = R_pelvis_local
    # sole points relative to the root, before the heading turn (one batched FK)
    rel = forward_kinematics(skel, T0, q).points_world(segments, offsets)  # (F, 6, 3)
    anchor, _ = lowest_point(rel)
    heading = np.empty(F)
    position = np.zeros((F, 3))
    distance = 0.0
    for f in range(F):
        heading[f] = _heading(distance, p)
        if f == 0:
            continue
        # the anchor keeps its world position, so the root moves by its relative change
        a = anchor[f]
        c0, s0 = np.cos(heading[f - 1]), np.sin(heading[f - 1])
        c1, s1 = np.cos(heading[f]), np.sin(heading[f])
        x0, y0 = rel[f - 1, a, 0], rel[f - 1, a, 1]
        x1, y1 = rel[f, a, 0], rel[f, a, 1]
        step = (c0 * x0 - s0 * y0 - (c1 * x1 - s1 * y1), s0 * x0 + c0 * y0 - (s1 * x1 + c1 * y1))
        position[f, :2] = position[f - 1, :2] + step
        distance += float(np.hypot(*step))
    position[:, 2] = -rel[np.arange(F), anchor, 2]
    T = T0.copy()
    T[:, :3, :3] = exp_so3(np.stack([np.zeros(F), np.zeros(F), heading], -1)) @ R_pelvis_local
    T[:, :3, 3] = position
    return T, distance


# A sole point is held where it touched down while the table's pose keeps it within
# CONTACT_HEIGHT_M of the floor; once the table lifts it, the hold fades out over
# RELEASE_S, so that heel-off and toe-off have no jerk.
CONTACT_HEIGHT_M = 0.003
RELEASE_S = 0.1
ROOT_CUTOFF_HZ = 6.0
GAIT_START_PHASE = 0.8  # the right leg in mid-swing, the left in mid-stance
GAIT_RAMP_S = 1.0
_LEG = ("hip_flexion", "hip_abduction", "hip_internal_rotation", "knee_flexion",
        "ankle_dorsiflexion", "ankle_inversion", "toe_extension")


def _lock_feet(skel: Skeleton, T: np.ndarray, q: np.ndarray, rate_hz: float,
               iterations: int = 10, damping: float = 1e-4) -> np.ndarray:
    """Joint angles (F, D) with the legs adjusted so that every sole point in contact stays
    where it touched down (weighted, damped Gauss-Newton on each leg's 7 DoF, staying close
    to the table's angles). The root is not changed: the lowest point already holds it."""
    q = q.copy()
    sides = {}
    for side in ("l", "r"):
        segments, offsets = skel.sole_points(side)
        dofs = np.array([skel.dof_index(f"{side}_{name}") for name in _LEG])
        on_floor = forward_kinematics(skel, T, q).points_world(segments, offsets)[..., 2] \
            < CONTACT_HEIGHT_M
        sides[side] = (segments, offsets, dofs, on_floor)
    locked = {side: np.full((3, 3), np.nan) for side in sides}
    hold = {side: np.zeros(3) for side in sides}  # 1 while on the floor, fading to 0 after
    fade = 1.0 / max(RELEASE_S * rate_hz, 1.0)
    for f in range(len(q)):
        for side, (segments, offsets, dofs, on_floor) in sides.items():
            lock, h = locked[side], hold[side]
            h[:] = np.where(on_floor[f], 1.0, np.maximum(h - fade, 0.0))
            w = smootherstep(h)
            lock[w <= 0.0] = np.nan
            held = w > 0.0
            if not held.any():
                continue
            target = q[f, dofs].copy()
            for _ in range(iterations):
                pose = forward_kinematics(skel, T[f], q[f])
                p, _, p_D_q = pose.point_jacobians(segments, offsets)
                new = held & np.isnan(lock[:, 0])
                lock[new] = p[new] * [1.0, 1.0, 0.0]  # touch down where it is, on the floor
                r = p[held] - lock[held]  # (n, 3)
                if np.abs(r).max() < 1e-6:
                    break
                J = p_D_q[held][:, :, dofs]  # (n, 3, 7)
                sw = np.repeat(w[held], 3)
                J, r = J.reshape(-1, len(dofs)), r.reshape(-1)
                # min sum w |J dq + r|^2 + damping |q + dq - target|^2
                A = J.T @ (sw[:, None] * J) + damping * np.eye(len(dofs))
                b = -J.T @ (sw * r) - damping * (q[f, dofs] - target)
                q[f, dofs] += np.linalg.solve(A, b)
    return q


def _steady_walk(skel: Skeleton, amp: float, clearance_rad: float):
    """Four strides of steady straight walking at one stride per second: (phase (F,), root
    poses (F, 4, 4), joint angles (F, D)). Used to tune amplitudes, not as output."""
    probe = WalkParams(height_m=skel.height_m, tpose_s=1.0, duration_s=5.0, path="straight")
    t = np.arange(0.0, 4.0, 1.0 / 60.0)
    start = probe.tpose_s + 2.4 + 2.0  # past the stamp and the gait's ramp-up
    q, R, phase, _ = _joint_angles(skel, t + start, probe, amp, 1.0, clearance_rad)
    T, _ = _anchor_root(skel, R, q, probe)
    return phase, T, q


def _stride_length(skel: Skeleton, amp: float, clearance_rad: float = 0.0) -> float:
    """Distance covered per stride in steady straight walking with hip amplitude ``amp``."""
    phase, T, _ = _steady_walk(skel, amp, clearance_rad)
    steady = phase >= 3.0
    moved = np.linalg.norm(T[steady][-1, :2, 3] - T[steady][0, :2, 3])
    return float(moved / (phase[steady][-1] - phase[steady][0]))


def _min_toe_clearance(skel: Skeleton, amp: float, clearance_rad: float) -> float:
    """Lowest height (m) of a swinging foot above the floor in mid-swing (70%-90%)."""
    phase, T, q = _steady_walk(skel, amp, clearance_rad)
    pose = forward_kinematics(skel, T, q)
    lowest = []
    for side, shift in (("r", 0.0), ("l", 0.5)):
        swing = (np.mod(phase + shift, 1.0) > 0.7) & (np.mod(phase + shift, 1.0) < 0.9)
        z = pose.lowest_sole_point(side)[1][..., 2]
        lowest.append(z[swing & (phase >= 3.0)].min())
    return float(min(lowest))


def _bisect(fn, target: float, lo: float, hi: float, iterations: int = 18) -> float:
    """x in [lo, hi] with fn(x) ~= target for an increasing fn."""
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fn(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


# minimum toe clearance in mid-swing, as a fraction of height: about 1.5 cm for adults
# (Winter 1992, "Foot trajectory in human gait", Phys. Ther. 72(1):45-53: 1.29 +- 0.45 cm)
MIN_TOE_CLEARANCE_OF_HEIGHT = 0.0085


def make_walk(params: WalkParams | None = None, skeleton: Skeleton | None = None) -> Motion:
    """The procedural walk as a Motion of ``skeleton`` (default: built from params.height_m).

    The hip swing amplitude is tuned (bisection) so that the steady step length matches
    ``params.step_length_m``; the cadence is then speed / (2 x step length).
    """
    p = params or WalkParams()
    skel = skeleton or Skeleton.from_height(p.height_m)
    step = p.step_length_m if p.step_length_m is not None else 0.4 * skel.height_m
    clearance = MIN_TOE_CLEARANCE_OF_HEIGHT * skel.height_m
    def clearance_bump(amp: float) -> float:
        return _bisect(lambda b: _min_toe_clearance(skel, amp, b), clearance, 0.0,
                       np.deg2rad(30.0), iterations=12)

    def hip_amplitude(bump: float) -> float:
        if not _stride_length(skel, 0.3, bump) < 2 * step < _stride_length(skel, 1.6, bump):
            raise FgposerError(f"step_length_m: {step:.2f} m is out of reach for a "
                             f"{skel.height_m:.2f} m subject (hip swing 0.3-1.6x normative)")
        return _bisect(lambda a: _stride_length(skel, a, bump), 2 * step, 0.3, 1.6)

    bump = clearance_bump(1.0)
    for _ in range(2):  # step length and swing clearance hardly interact: two rounds settle
        amp = hip_amplitude(bump)
        bump = clearance_bump(amp)
    cadence_hz = p.speed_m_s / (2.0 * step)
    # one extra second at the end keeps the root filter's edge effects out of the motion
    n = int(round(p.duration_s * p.rate_hz))
    t = np.arange(n + int(p.rate_hz)) / p.rate_hz
    q, R_pelvis, _, t_impact = _joint_angles(skel, t, p, amp, cadence_hz, bump)
    T, distance = _anchor_root(skel, R_pelvis, q, p)
    # The lowest point switches from heel to ball to toe with a kink in the root's velocity;
    # low-pass the root path as biomechanics does with marker data (4th-order zero-lag
    # Butterworth at 6 Hz, Winter 2009 ch. 3) and let the foot lock absorb the millimetres.
    from scipy.signal import butter, filtfilt  # here: importing scipy.signal costs ~3.6 s

    b, a = butter(4, ROOT_CUTOFF_HZ / (0.5 * p.rate_hz))
    T[:, :3, 3] = filtfilt(b, a, T[:, :3, 3], axis=0, padtype="even")
    q = _lock_feet(skel, T, q, p.rate_hz)
    t, T, q = t[:n], T[:n], q[:n]
    distance = float(np.linalg.norm(np.diff(T[:, :2, 3], axis=0), axis=1).sum())
    return Motion(
        skeleton=skel, t_s=t, T_world_pelvis=T, q=q, name=f"walk-{p.path}",
        events={"tpose_end": p.tpose_s, "stamp": t_impact},
        meta={"source": "procedural walk", "path": p.path, "speed_m_s": p.speed_m_s,
              "step_length_m": step, "cadence_steps_per_min": 120.0 * cadence_hz,
              "hip_amplitude_scale": amp, "swing_knee_extra_deg": float(np.rad2deg(bump)),
              "distance_m": distance},
    )
