"""IMU simulator: exact noiseless model, double integration, rest reading, noise statistics."""

import dataclasses

import numpy as np
import pytest

from fgposer.body import Skeleton
from fgposer.constants import GRAVITY_M_S2
from fgposer.geometry import exp_so3, log_so3, quat_wxyz_to_matrix, rotation_z
from fgposer.imu import load_sensor_layout, nominal_sensor_position, sensor_position
from fgposer.recording import ImuStream
from fgposer.sim.imu import (
    ImuSimTruth,
    random_rotation,
    sensor_placement,
    simulate_imus,
)
from fgposer.sim.motion import Motion
from fgposer.sim.noise import ImuNoise, load_noise_profile

RATE_HZ = 60.0


@pytest.fixture(scope="module")
def skel() -> Skeleton:
    return Skeleton.from_height(1.75)


@pytest.fixture(scope="module")
def layout():
    # every mounting random (the reference sensor's nominal mounting is tested on its own)
    return dataclasses.replace(load_sensor_layout("totalcapture13"), reference=None)


@pytest.fixture(scope="module")
def clean() -> ImuNoise:
    return load_noise_profile("clean").imu


@pytest.fixture(scope="module")
def realistic() -> ImuNoise:
    return load_noise_profile("realistic").imu


def moving_motion(skel: Skeleton, duration_s: float = 4.0, rate_hz: float = RATE_HZ) -> Motion:
    """Root on a smooth curve with a swaying heading; joint angles sinusoids inside the ROM."""
    t = np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, :3] = exp_so3(np.stack([0.05 * np.sin(1.3 * t), 0.1 * np.sin(t),
                                     0.3 * np.sin(0.5 * t) + 0.2 * t], axis=-1))
    T[:, :3, 3] = np.stack([0.8 * t, 0.2 * np.sin(t),
                            skel.standing_root_height() + 0.02 * np.sin(4 * t)], axis=-1)
    lo, hi = skel.rom_rad[:, 0], skel.rom_rad[:, 1]
    omega = np.linspace(1.0, 6.0, skel.n_dof)  # rad/s, a different speed per DoF
    phase = np.linspace(0.0, 2.0, skel.n_dof)
    q = 0.5 * (lo + hi) + 0.3 * (hi - lo) * np.sin(np.outer(t, omega) + phase)
    return Motion(skel, t, T, q, name="sway")


def static_motion(skel: Skeleton, duration_s: float = 2.0) -> Motion:
    t = np.arange(int(round(duration_s * RATE_HZ)) + 1) / RATE_HZ
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, :3] = exp_so3(np.array([0.1, -0.2, 1.0]))
    T[:, :3, 3] = [0.3, -0.5, skel.standing_root_height()]
    q = np.tile(0.3 * skel.rom_rad.mean(axis=1), (len(t), 1))
    return Motion(skel, t, T, q, name="still")


def sensor_truth(motion: Motion, layout, truth: ImuSimTruth, name: str):
    """True R_world_sensor (N, 3, 3) and p_world_sensor (N, 3) m of one sensor."""
    j = motion.skeleton.joint_index(layout.segments[name])
    R = motion.pose.R_world_joint[:, j] @ truth.R_bone_sensor[name]
    p = motion.pose.points_world(np.array([j]), truth.p_bone_sensor[name][None])[:, 0]
    return R, p


def test_noiseless_orientation_is_the_sensor_model(skel, layout, clean):
    motion = moving_motion(skel)
    streams, truth = simulate_imus(motion, layout, clean, np.random.default_rng(1))
    assert list(streams) == list(layout.segments)
    Rz = truth.R_world_imuworld
    assert np.allclose(Rz[2], [0, 0, 1]) and np.allclose(Rz[:, 2], [0, 0, 1])
    for name, stream in streams.items():
        assert stream.segment == layout.segments[name]
        R_world_sensor, _ = sensor_truth(motion, layout, truth, name)
        expected = Rz.T @ R_world_sensor
        np.testing.assert_allclose(quat_wxyz_to_matrix(stream.quat_wxyz), expected,
                                   rtol=0, atol=1e-12)
        np.testing.assert_array_equal(stream.t_s, motion.t_s)
        assert np.all(truth.heading_error_deg[name] == 0.0)
        assert np.all(truth.acc_bias_m_s2[name] == 0.0)


def test_noiseless_double_integration_reproduces_the_path(skel, layout, clean):
    motion = moving_motion(skel)
    streams, truth = simulate_imus(motion, layout, clean, np.random.default_rng(2))
    dt = 1.0 / RATE_HZ
    n = int(RATE_HZ) + 1  # 1 s
    g = np.array([0.0, 0.0, -GRAVITY_M_S2])
    for name, stream in streams.items():
        _, p_true = sensor_truth(motion, layout, truth, name)
        R_world_sensor = truth.R_world_imuworld @ quat_wxyz_to_matrix(stream.quat_wxyz)
        a_world = np.einsum("nij,nj->ni", R_world_sensor, stream.acc_m_s2) + g
        start = 10
        p = [p_true[start], p_true[start + 1]]
        for k in range(start + 1, start + n - 1):
            p.append(2.0 * p[-1] - p[-2] + a_world[k] * dt * dt)
        err = np.abs(np.array(p) - p_true[start:start + n]).max()
        assert err < 1e-9, f"{name}: double integration off by {err:.2e} m"
        # a moving body: the path is not trivial
        assert np.ptp(p_true[start:start + n], axis=0).max() > 0.3


def test_sensor_at_rest_reads_gravity_up(skel, layout, clean):
    motion = static_motion(skel)
    streams, truth = simulate_imus(motion, layout, clean, np.random.default_rng(3))
    for name, stream in streams.items():
        R_world_sensor, _ = sensor_truth(motion, layout, truth, name)
        expected = R_world_sensor.transpose(0, 2, 1) @ np.array([0.0, 0.0, GRAVITY_M_S2])
        np.testing.assert_allclose(stream.acc_m_s2, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(stream.acc_m_s2, axis=1), GRAVITY_M_S2)


def test_same_seed_same_output_and_mountings_shared_across_profiles(skel, layout, realistic,
                                                                    clean):
    motion = moving_motion(skel, duration_s=2.0)
    a, ta = simulate_imus(motion, layout, realistic, np.random.default_rng(7))
    b, tb = simulate_imus(motion, layout, realistic, np.random.default_rng(7))
    c, tc = simulate_imus(motion, layout, realistic, np.random.default_rng(8))
    d, td = simulate_imus(motion, layout, clean, np.random.default_rng(7))
    for name in layout.segments:
        np.testing.assert_array_equal(a[name].quat_wxyz, b[name].quat_wxyz)
        np.testing.assert_array_equal(a[name].acc_m_s2, b[name].acc_m_s2)
        np.testing.assert_array_equal(ta.heading_error_deg[name], tb.heading_error_deg[name])
        assert not np.allclose(ta.R_bone_sensor[name], tc.R_bone_sensor[name])
        assert not np.allclose(ta.p_bone_sensor[name], tc.p_bone_sensor[name])
        # placements are drawn before the noise: the noise profile does not change them
        np.testing.assert_array_equal(ta.R_bone_sensor[name], td.R_bone_sensor[name])
        np.testing.assert_array_equal(ta.p_bone_sensor[name], td.p_bone_sensor[name])
    np.testing.assert_array_equal(ta.R_world_imuworld, td.R_world_imuworld)
    assert not np.allclose(ta.R_world_imuworld, tc.R_world_imuworld)


def _orientation_errors(motion, layout, noise, seed):
    """Per sensor: the heading error (N,) deg and the residual rotation after it (N, 3) deg."""
    streams, truth = simulate_imus(motion, layout, noise, np.random.default_rng(seed))
    out = []
    for name, stream in streams.items():
        R_world_sensor, _ = sensor_truth(motion, layout, truth, name)
        R_true = truth.R_world_imuworld.T @ R_world_sensor
        R_err = quat_wxyz_to_matrix(stream.quat_wxyz) @ R_true.transpose(0, 2, 1)
        # the error acts in the IMU world frame: Rz(heading error) times a rotation about a
        # horizontal axis (times the small white rotation)
        h = truth.heading_error_deg[name]
        out.append((h, np.rad2deg(log_so3(rotation_z(-np.deg2rad(h)) @ R_err))))
    return out


def test_white_orientation_errors(skel, layout, realistic):
    white = ImuNoise(tilt_noise_deg=realistic.tilt_noise_deg,
                     heading_noise_deg=realistic.heading_noise_deg)
    errors = _orientation_errors(static_motion(skel, duration_s=60.0), layout, white, 11)
    tilt = np.concatenate([t for _, t in errors])
    np.testing.assert_allclose(tilt[:, 2], 0.0, atol=1e-10)
    assert np.std(tilt[:, :2]) == pytest.approx(white.tilt_noise_deg, rel=0.1)
    heading = np.concatenate([h for h, _ in errors])
    assert np.std(heading) == pytest.approx(white.heading_noise_deg, rel=0.1)
    # independent per sample: successive differences have sqrt(2) sigma
    diffs = np.concatenate([np.diff(h) for h, _ in errors])
    assert np.std(diffs) / np.sqrt(2.0) == pytest.approx(white.heading_noise_deg, rel=0.1)


def test_band_limited_orientation_errors(skel, layout, realistic):
    """The realistic profile's filter error: its RMS, a Gaussian autocorrelation of the
    profile's time scale, and sample-to-sample steps as small as a real AHRS's."""
    noise = dataclasses.replace(realistic, heading_drift_deg_per_sqrt_s=0.0,
                                disturbance_rate_per_min=0.0)
    errors = _orientation_errors(static_motion(skel, duration_s=120.0), layout, noise, 11)
    tilt = np.stack([t for _, t in errors])  # (S, N, 3)
    heading = np.stack([h for h, _ in errors])  # (S, N)
    assert np.std(tilt[..., :2]) == pytest.approx(noise.tilt_noise_deg, rel=0.1)
    assert np.std(heading) == pytest.approx(noise.heading_noise_deg, rel=0.1)
    np.testing.assert_allclose(tilt[..., 2], 0.0, atol=6 * noise.orientation_white_deg)
    tau = noise.orientation_noise_tau_s * noise.rate_hz
    z = heading / noise.heading_noise_deg
    for lag in (1, 5, 15, 30):
        rho = np.mean(z[:, :-lag] * z[:, lag:])
        assert rho == pytest.approx(np.exp(-lag**2 / (4 * tau**2)), abs=0.06)
    # what a real MTw shows at rest (docs/simulation.md): its third difference bounds the
    # white part at 0.0007-0.0010 deg; here it is the profile's white part
    white = np.std(np.diff(tilt[..., :2], n=3, axis=1)) / np.sqrt(20.0)
    assert white == pytest.approx(noise.orientation_white_deg, rel=0.15)


def test_heading_drift_grows_like_sqrt_time(skel, layout, realistic):
    drift_only = ImuNoise(heading_drift_deg_per_sqrt_s=realistic.heading_drift_deg_per_sqrt_s)
    motion = static_motion(skel, duration_s=60.0)
    walks = np.concatenate([
        np.stack(list(simulate_imus(motion, layout, drift_only,
                                    np.random.default_rng(seed))[1].heading_error_deg.values()))
        for seed in range(20)
    ])  # (260, N)
    sigma = drift_only.heading_drift_deg_per_sqrt_s
    steps = np.diff(walks, axis=1) * np.sqrt(RATE_HZ)
    assert np.std(steps) == pytest.approx(sigma, rel=0.02)
    assert np.all(walks[:, 0] == 0.0)
    i15, i60 = int(15 * RATE_HZ), int(60 * RATE_HZ)
    var15, var60 = np.mean(walks[:, i15] ** 2), np.mean(walks[:, i60] ** 2)
    assert var15 == pytest.approx(sigma**2 * 15.0, rel=0.3)
    assert var60 == pytest.approx(sigma**2 * 60.0, rel=0.3)
    assert 2.5 < var60 / var15 < 6.0


def test_magnetic_disturbances(skel, layout):
    bumps_only = ImuNoise(disturbance_rate_per_min=6.0, disturbance_duration_s=4.0,
                          disturbance_magnitude_deg=10.0)
    motion = static_motion(skel, duration_s=60.0)
    _, truth = simulate_imus(motion, layout, bumps_only, np.random.default_rng(5))
    h = np.stack(list(truth.heading_error_deg.values()))
    assert np.abs(h).max() > 5.0  # ~6 episodes per sensor: some must be there
    disturbed = np.mean(np.abs(h) > 1e-12)  # expected fraction ~ 6/min * 4 s = 0.4
    assert 0.2 < disturbed < 0.6
    # both signs occur, and the bumps are smooth: a raised cosine's slope is at most
    # pi * m / d (0.13 deg per sample here), a few overlapping episodes add up
    assert h.max() > 5.0 and h.min() < -5.0
    assert np.abs(np.diff(h, axis=1)).max() < 0.5


def test_biases_noise_and_clock_offset(skel, layout, clean, realistic):
    motion = moving_motion(skel, duration_s=10.0)
    exact, _ = simulate_imus(motion, layout, clean, np.random.default_rng(4))
    biases = []
    for seed in range(10):
        noisy, truth = simulate_imus(motion, layout, realistic, np.random.default_rng(seed))
        biases.append(np.stack(list(truth.acc_bias_m_s2.values())))
        assert truth.clock_offset_s == pytest.approx(realistic.clock_offset_ms * 1e-3)
        for stream in noisy.values():
            np.testing.assert_allclose(stream.t_s, motion.t_s + 0.040, rtol=0, atol=1e-12)
    assert np.std(np.concatenate(biases)) == pytest.approx(realistic.acc_bias_m_s2, rel=0.15)
    # same seed as the clean run: same mountings, so the difference is bias + white noise
    noisy, truth = simulate_imus(motion, layout, realistic, np.random.default_rng(4))
    for name in layout.segments:
        residual = noisy[name].acc_m_s2 - exact[name].acc_m_s2
        np.testing.assert_allclose(residual.mean(axis=0), truth.acc_bias_m_s2[name], atol=0.01)
        assert np.std(residual - truth.acc_bias_m_s2[name]) == pytest.approx(
            realistic.acc_noise_m_s2, rel=0.1)


def test_streams_are_valid_imu_streams(skel, layout, realistic):
    streams, _ = simulate_imus(moving_motion(skel, 2.0), layout, realistic,
                               np.random.default_rng(0))
    for stream in streams.values():
        assert isinstance(stream, ImuStream)
        ImuStream(stream.segment, stream.t_s, stream.quat_wxyz, stream.acc_m_s2)
        np.testing.assert_allclose(np.linalg.norm(stream.quat_wxyz, axis=1), 1.0, atol=1e-12)


def test_faster_motion_is_resampled(skel, layout, clean):
    fast = moving_motion(skel, duration_s=3.0, rate_hz=120.0)
    streams, truth = simulate_imus(fast, layout, clean, np.random.default_rng(6))
    for name, stream in streams.items():
        assert len(stream.t_s) == 181
        np.testing.assert_allclose(np.diff(stream.t_s), 1.0 / RATE_HZ, atol=1e-12)
        R_world_sensor, _ = sensor_truth(fast, layout, truth, name)  # frames 0, 2, 4, ...
        np.testing.assert_allclose(quat_wxyz_to_matrix(stream.quat_wxyz),
                                   truth.R_world_imuworld.T @ R_world_sensor[::2], atol=1e-9)
    # a rate that is not a multiple: interpolated, and close to the truth in between
    odd = moving_motion(skel, duration_s=3.0, rate_hz=100.0)
    streams, truth = simulate_imus(odd, layout, clean, np.random.default_rng(6))
    reference = moving_motion(skel, duration_s=3.0, rate_hz=300.0)  # frames on the 60 Hz grid
    for name, stream in streams.items():
        assert len(stream.t_s) == 181
        R_world_sensor, _ = sensor_truth(reference, layout, truth, name)
        R_true = truth.R_world_imuworld.T @ R_world_sensor[::5]
        R_err = quat_wxyz_to_matrix(stream.quat_wxyz) @ R_true.transpose(0, 2, 1)
        assert np.rad2deg(np.linalg.norm(log_so3(R_err), axis=1)).max() < 0.5


def test_slower_motion_is_refused(skel, layout, clean):
    slow = moving_motion(skel, duration_s=2.0, rate_hz=30.0)
    with pytest.raises(ValueError, match="slower than the IMU rate 60 Hz"):
        simulate_imus(slow, layout, clean, np.random.default_rng(0))


def test_sensor_placement(skel):
    rng = np.random.default_rng(9)
    for segment, child in (("l_upper_arm", "l_elbow"), ("r_forearm", "r_wrist"),
                           ("l_thigh", "l_knee"), ("r_shank", "r_ankle")):
        for _ in range(20):
            R, p = sensor_placement(skel, segment, rng)
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
            assert np.linalg.det(R) == pytest.approx(1.0)
            end = skel.offsets[skel.joint_index(child)]
            axis = end / np.linalg.norm(end)
            assert p @ axis == pytest.approx(0.5 * np.linalg.norm(end))  # halfway
            assert 0.04 <= np.linalg.norm(p - (p @ axis) * axis) <= 0.06
    _, p = sensor_placement(skel, "pelvis", rng)
    assert p[0] < -0.1  # on the back
    _, p = sensor_placement(skel, "sternum", rng)
    assert p[0] > 0.08  # on the front
    _, p = sensor_placement(skel, "head", rng)
    assert p[2] == pytest.approx(skel.landmarks["head_top"][1][2])  # on top
    _, p_left = sensor_placement(skel, "l_thigh", rng)
    _, p_right = sensor_placement(skel, "r_thigh", rng)
    assert p_left[1] > 0.03 and p_right[1] < -0.03  # lateral on both sides
    for segment in skel.joint_names:  # every bone can carry a sensor
        sensor_placement(skel, segment, rng)


def test_random_rotation_is_uniform():
    rng = np.random.default_rng(10)
    R = np.stack([random_rotation(rng) for _ in range(4000)])
    # Haar measure: E[R] = 0 and E[trace R] = 0
    assert np.abs(R.mean(axis=0)).max() < 0.05
    assert abs(np.trace(R, axis1=1, axis2=2).mean()) < 0.1


def test_reference_sensor_is_strapped_along_its_bone(skel, realistic):
    layout = load_sensor_layout("totalcapture13")
    assert layout.reference == "pelvis"
    motion = moving_motion(skel, duration_s=2.0)
    angles = []
    for seed in range(20):
        _, truth = simulate_imus(motion, layout, realistic, np.random.default_rng(seed))
        angles.append(np.linalg.norm(log_so3(truth.R_bone_sensor["pelvis"])))
    jitter = np.deg2rad(realistic.reference_mounting_jitter_deg)
    assert np.sqrt(np.mean(np.square(angles)) / 3) == pytest.approx(jitter, rel=0.3)


def test_random_placement_is_drawn_around_the_nominal_one(skel):
    """The simulator's placement and the estimator's nominal one come from one function:
    the draws scatter around the nominal place, within the tables' ranges."""
    for segment in ("pelvis", "sternum", "head", "neck", "l_upper_arm", "r_forearm", "r_hand",
                    "l_thigh", "r_shank", "l_foot", "r_toe"):
        nominal = nominal_sensor_position(skel, segment)
        np.testing.assert_array_equal(nominal, sensor_position(skel, segment))
        rng = np.random.default_rng(3)
        draws = np.stack([sensor_placement(skel, segment, rng)[1] for _ in range(400)])
        spread = np.linalg.norm(draws - nominal, axis=1)
        assert spread.max() < 0.05, segment
        assert np.linalg.norm(draws.mean(axis=0) - nominal) < 0.4 * spread.mean(), segment
    # the draws come after the rotation, from the same generator
    a, b = np.random.default_rng(4), np.random.default_rng(4)
    random_rotation(b)
    np.testing.assert_array_equal(sensor_placement(skel, "l_thigh", a)[1],
                                  sensor_position(skel, "l_thigh", b))
