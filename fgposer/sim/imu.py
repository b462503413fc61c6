"""Simulated body-worn IMUs: orientation (AHRS output) and specific force, from a Motion.

Sensor model (docs/design.md §2)::

    R_imuworld_sensor(t) = R_err(t) · R_world_imuworld^T · R_world_bone(t) · R_bone_sensor

with a constant mounting ``R_bone_sensor`` per sensor, one heading offset ``R_world_imuworld``
(a rotation about world z) shared by all sensors, and an AHRS error ``R_err(t)`` acting in the
IMU world frame (left-multiplied), as a real AHRS's heading and tilt errors do::

    R_err(t) = Rz(heading_error(t)) · Exp([tilt_x(t), tilt_y(t), 0]) · Exp(w(t))

- heading error, per sensor (each sensor runs its own AHRS and meets its own magnetic field):
  a random walk (``heading_drift_deg_per_sqrt_s``, starting at 0 at the first sample) plus
  magnetic-disturbance episodes (Poisson, ``disturbance_rate_per_min``; each a raised-cosine
  bump of ``disturbance_duration_s`` peaking at ``disturbance_magnitude_deg`` with a random
  sign; episodes may start up to one duration before the first sample, so that one may be
  in progress when the recording begins) plus noise ``heading_noise_deg`` (1 sigma);
- tilt error: noise ``tilt_noise_deg`` (1 sigma) about each of the two horizontal axes;
- both noises are white when ``orientation_noise_tau_s`` is 0, else band-limited (Gaussian-
  smoothed white noise of that time scale, ``noise.lowpass_unit_noise``): a real AHRS's error
  is its filter's, slow, and its output barely moves from one sample to the next (real Xsens
  MTw output: about 0.001 deg per sample at rest, docs/simulation.md);
- w(t): a small white rotation vector, ``orientation_white_deg`` (1 sigma) per axis.

The accelerometer reads the specific force in the sensor frame, gravity included::

    f(t) = R_world_sensor(t)^T (a_world(t) - g) + bias + white noise,  g = (0, 0, -9.81) m/s²

where ``a_world`` is the central second difference of the sensor's world position sampled at
the IMU rate, so that the discrete double integration p[k+1] = 2 p[k] - p[k-1] + a[k] dt²
reproduces the noiseless path exactly. The first and last samples copy their neighbour's
acceleration (no one-sided difference: it would be no more accurate and is never integrated).
Bias: constant per sensor and axis (sensor frame), ``acc_bias_m_s2`` sigma; noise:
``acc_noise_m_s2`` per sample and axis.

Timing: samples at ``noise.rate_hz`` from the motion's first time to its last. The IMU clock
reads t + ``clock_offset_ms`` at true time t, so stream timestamps are the truth times plus
the offset. A motion sampled at the IMU rate is used frame by frame; a faster one is
resampled (SLERP of the root rotation, linear for the root translation and the joint angles).
A slower motion is refused: linear interpolation would put all of its acceleration into
impulses at the motion's own frames.

Random draws (one ``numpy.random.Generator``, no global state) come in a fixed order: the
heading offset, then every sensor's placement, then the noise. So the same seed gives the same
mountings and heading offset under every noise profile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgposer.body import Skeleton
from fgposer.constants import GRAVITY_WORLD_M_S2
from fgposer.errors import FgposerError
from fgposer.geometry import (
    exp_so3,
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
    rotation_z,
    slerp_so3,
)
from fgposer.imu import SensorLayout, sensor_position
from fgposer.recording import ImuStream
from fgposer.sim.motion import Motion
from fgposer.sim.noise import ImuNoise, lowpass_unit_noise

# Relative rate mismatch below which the motion's frames are used as IMU samples directly.
_RATE_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class ImuSimTruth:
    """What a perfect calibration would find; for tests and for scoring calibration.

    Attributes:
        R_bone_sensor: sensor -> (3, 3) mounting, sensor frame -> bone frame.
        p_bone_sensor: sensor -> (3,) m, sensor position in its bone's frame.
        R_world_imuworld: (3, 3) heading offset shared by all sensors (rotation about world z).
        acc_bias_m_s2: sensor -> (3,) m/s², accelerometer bias in the sensor frame.
        heading_error_deg: sensor -> (N,) deg, the simulated heading error per sample (drift +
            disturbances + white noise), the angle of Rz in R_err (module docstring).
        clock_offset_s: s, IMU clock minus true time (stream t_s = truth t + offset).
    """

    R_bone_sensor: dict[str, np.ndarray]
    p_bone_sensor: dict[str, np.ndarray]
    R_world_imuworld: np.ndarray
    acc_bias_m_s2: dict[str, np.ndarray]
    heading_error_deg: dict[str, np.ndarray]
    clock_offset_s: float


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A rotation (3, 3) uniformly distributed over SO(3).

    A 4D standard normal vector, normalised, is uniform on the unit-quaternion sphere, and a
    uniform unit quaternion is a uniform (Haar) rotation.
    """
    quat_wxyz = rng.normal(size=4)
    return quat_wxyz_to_matrix(quat_wxyz / np.linalg.norm(quat_wxyz))


def sensor_placement(
    skeleton: Skeleton, segment: str, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """A random mounting of one sensor on ``segment`` (a joint name or a segment alias).

    The rotation is uniform over SO(3): the estimator must not rely on a nominal mounting.
    The position is :func:`fgposer.imu.sensor_position` drawn with ``rng`` around the
    nominal place the estimator assumes: on the limb surface halfway along the bone, on the
    back of the pelvis (sacrum), lumbar and thoracic spine, on the front of the chest for the
    sternum (``spine3``), on top of the head (the ``head_top`` landmark, +-1 cm horizontally).
    Draws from ``rng``: the rotation first, then the position jitter.

    Returns:
        R_bone_sensor (3, 3), sensor frame -> bone frame; p_bone_sensor (3,) m, bone frame.
    """
    R_bone_sensor = random_rotation(rng)
    return R_bone_sensor, sensor_position(skeleton, segment, rng)


# --------------------------------------------------------------------------- simulation


def simulate_imus(
    motion: Motion, layout: SensorLayout, noise: ImuNoise, rng: np.random.Generator
) -> tuple[dict[str, ImuStream], ImuSimTruth]:
    """Simulate every sensor of ``layout`` on ``motion`` (model in the module docstring).

    Args:
        motion: the truth; resampled to ``noise.rate_hz`` if it is faster, refused (ValueError)
            if it is slower.
        layout: sensor name -> segment.
        noise: the error model; every field is used.
        rng: the only source of randomness.
    Returns:
        streams: sensor name -> ImuStream (N samples at ``noise.rate_hz``, timestamps = truth
            times + clock offset, orientation ``R_imuworld_sensor``, specific force in the
            sensor frame, m/s²), in the layout's order;
        truth: the mountings, heading offset, biases and error series used.
    """
    motion = _motion_at_rate(motion, noise.rate_hz)
    t_s = motion.t_s
    n_samples = len(t_s)
    if n_samples < 3:
        raise FgposerError(f"simulate_imus: expected a motion spanning at least 3 IMU samples at "
                         f"{noise.rate_hz} Hz, got {n_samples}")
    dt = (t_s[-1] - t_s[0]) / (n_samples - 1)
    skel = motion.skeleton
    names = list(layout.segments)

    # fixed draw order: heading offset, placements, then noise (module docstring)
    heading_offset = np.deg2rad(rng.uniform(-noise.heading_offset_max_deg,
                                            noise.heading_offset_max_deg))
    R_world_imuworld = rotation_z(heading_offset)
    placements = [sensor_placement(skel, layout.segments[s], rng) for s in names]
    R_bone_sensor = np.stack([R for R, _ in placements])  # (S, 3, 3)
    if layout.reference is not None:
        # the reference sensor is strapped with its axes along its bone's, up to a small
        # misalignment: it fixes the subject's heading in the IMU world at calibration
        jitter = np.deg2rad(noise.reference_mounting_jitter_deg) * rng.normal(size=3)
        R_bone_sensor[names.index(layout.reference)] = exp_so3(jitter)
    p_bone_sensor = np.stack([p for _, p in placements])  # (S, 3)
    segments = np.array([skel.joint_index(layout.segments[s]) for s in names], dtype=int)

    # truth, batched over frames: (N, S, ...)
    pose = motion.pose
    R_world_sensor = pose.R_world_joint[:, segments] @ R_bone_sensor
    p_world_sensor = pose.points_world(segments, p_bone_sensor)
    a_world = second_difference(p_world_sensor, dt)
    f_sensor = np.einsum("nsji,nsj->nsi", R_world_sensor, a_world - GRAVITY_WORLD_M_S2)

    # errors, (S, N, ...)
    n_sensors = len(names)
    heading_deg = _heading_error_deg(t_s, noise, n_sensors, rng)
    tilt_rad = np.zeros((n_sensors, n_samples, 3))
    tilt_rad[..., :2] = np.deg2rad(noise.tilt_noise_deg) * lowpass_unit_noise(
        rng.standard_normal((n_sensors, n_samples, 2)), noise.orientation_noise_tau_s / dt,
        axis=1)
    acc_bias = rng.normal(0.0, noise.acc_bias_m_s2, size=(n_sensors, 3))
    acc_white = rng.normal(0.0, noise.acc_noise_m_s2, size=(n_sensors, n_samples, 3))
    orientation_white = np.deg2rad(noise.orientation_white_deg) * rng.standard_normal(
        (n_sensors, n_samples, 3))

    R_err = (rotation_z(np.deg2rad(heading_deg)) @ exp_so3(tilt_rad)
             @ exp_so3(orientation_white))
    R_imuworld_sensor = R_err @ (R_world_imuworld.T @ np.swapaxes(R_world_sensor, 0, 1))
    quat_wxyz = matrix_to_quat_wxyz(R_imuworld_sensor)
    acc_m_s2 = np.swapaxes(f_sensor, 0, 1) + acc_bias[:, None, :] + acc_white

    clock_offset_s = noise.clock_offset_ms * 1e-3
    streams = {
        s: ImuStream(segment=layout.segments[s], t_s=t_s + clock_offset_s,
                     quat_wxyz=quat_wxyz[i], acc_m_s2=acc_m_s2[i])
        for i, s in enumerate(names)
    }
    truth = ImuSimTruth(
        R_bone_sensor={s: R_bone_sensor[i] for i, s in enumerate(names)},
        p_bone_sensor={s: p_bone_sensor[i] for i, s in enumerate(names)},
        R_world_imuworld=R_world_imuworld,
        acc_bias_m_s2={s: acc_bias[i] for i, s in enumerate(names)},
        heading_error_deg={s: heading_deg[i] for i, s in enumerate(names)},
        clock_offset_s=clock_offset_s,
    )
    return streams, truth


def second_difference(p: np.ndarray, dt: float) -> np.ndarray:
    """Central second difference along axis 0: (p[k+1] - 2 p[k] + p[k-1]) / dt², (N, ...).

    The first and last rows copy their neighbour's value. Needs N >= 3.
    """
    a = np.empty_like(p)
    a[1:-1] = (p[2:] - 2.0 * p[1:-1] + p[:-2]) / (dt * dt)
    a[0], a[-1] = a[1], a[-2]
    return a


def _heading_error_deg(
    t_s: np.ndarray, noise: ImuNoise, n_sensors: int, rng: np.random.Generator
) -> np.ndarray:
    """Heading error (S, N) deg per sensor: random walk + disturbance bumps + white noise."""
    n_samples = len(t_s)
    dt = (t_s[-1] - t_s[0]) / (n_samples - 1)
    steps = rng.normal(0.0, noise.heading_drift_deg_per_sqrt_s * np.sqrt(dt),
                       size=(n_sensors, n_samples - 1))
    heading = np.concatenate([np.zeros((n_sensors, 1)), np.cumsum(steps, axis=1)], axis=1)
    heading += noise.heading_noise_deg * lowpass_unit_noise(
        rng.standard_normal((n_sensors, n_samples)), noise.orientation_noise_tau_s / dt, axis=1)

    duration = noise.disturbance_duration_s
    if noise.disturbance_rate_per_min > 0 and duration > 0:
        # episodes starting up to one duration before the first sample may still be running
        span = t_s[-1] - t_s[0] + duration
        expected = noise.disturbance_rate_per_min / 60.0 * span
        for s in range(n_sensors):
            count = rng.poisson(expected)
            starts = t_s[0] - duration + rng.uniform(0.0, span, size=count)
            signs = rng.choice([-1.0, 1.0], size=count)
            phase = (t_s[None, :] - starts[:, None]) / duration  # (count, N)
            bump = 0.5 * (1.0 - np.cos(2.0 * np.pi * phase)) * ((phase >= 0) & (phase <= 1))
            heading[s] += noise.disturbance_magnitude_deg * (signs @ bump)
    return heading


def _motion_at_rate(motion: Motion, rate_hz: float) -> Motion:
    """The motion itself if sampled at ``rate_hz``, else resampled from its first time on."""
    if abs(motion.rate_hz - rate_hz) <= _RATE_TOLERANCE * rate_hz:
        return motion
    if motion.rate_hz < rate_hz:
        raise FgposerError(
            f"simulate_imus: motion {motion.name!r} is sampled at {motion.rate_hz:.6g} Hz, "
            f"slower than the IMU rate {rate_hz:.6g} Hz; linear interpolation would put its "
            f"acceleration into impulses at the motion's frames. Provide the motion at "
            f">= {rate_hz:.6g} Hz (or set the noise profile's rate_hz to the motion's rate)"
        )
    n_samples = int(np.floor(motion.duration_s * rate_hz + 1e-9)) + 1
    return _resample(motion, motion.t_s[0] + np.arange(n_samples) / rate_hz)


def _resample(motion: Motion, t_s: np.ndarray) -> Motion:
    """The motion at times ``t_s`` (M,) s inside its span: SLERP of the root rotation, linear
    interpolation of the root translation and the joint angles."""
    i = np.clip(np.searchsorted(motion.t_s, t_s, side="right") - 1, 0, motion.n_frames - 2)
    s = np.clip((t_s - motion.t_s[i]) / (motion.t_s[i + 1] - motion.t_s[i]), 0.0, 1.0)
    T0, T1 = motion.T_world_pelvis[i], motion.T_world_pelvis[i + 1]
    T = np.zeros((len(t_s), 4, 4))
    T[:, :3, :3] = slerp_so3(T0[:, :3, :3], T1[:, :3, :3], s)
    T[:, :3, 3] = (1.0 - s)[:, None] * T0[:, :3, 3] + s[:, None] * T1[:, :3, 3]
    T[:, 3, 3] = 1.0
    q = (1.0 - s)[:, None] * motion.q[i] + s[:, None] * motion.q[i + 1]
    events = {k: v for k, v in motion.events.items() if t_s[0] <= v <= t_s[-1]}
    return Motion(motion.skeleton, t_s, T, q, motion.name, events, dict(motion.meta))
