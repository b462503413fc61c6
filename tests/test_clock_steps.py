"""Clock steps in a camera's stamps, found from the stamps and the feet's motion together, and
re-timed before the estimate (fgposer.estimator.clock_steps)."""

from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from fgposer.estimator.clock_steps import find_clock_steps, lag_track, retime
from fgposer.estimator.methods import load_method
from fgposer.estimator.run import Estimator
from fgposer.estimator.startup import calibrate_causal
from fgposer.flags import Flag
from fgposer.imu import load_sensor_layout
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.faults import clock_step
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk

STEP_AT_S = 11.0


@cache
def take():
    """A 20 s walk (seed 2, realistic noise, 60 fps camera, 13 IMUs) and its calibration on
    its start, as run makes it."""
    walk = make_walk(WalkParams(duration_s=20.0, path="circle"))
    sim = simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                   load_noise_profile("realistic"), seed=2)
    return sim.recording, walk.skeleton, calibrate_causal(sim.recording, walk.skeleton)


def _dropped(rec, frames):
    track = rec.keypoints["cam0"]
    keep = np.ones(len(track.t_s), dtype=bool)
    keep[frames] = False
    return replace(rec, keypoints={"cam0": replace(track, t_s=track.t_s[keep],
                                                   uv_px=track.uv_px[keep],
                                                   conf=track.conf[keep])})


def test_the_lag_track_follows_the_calibrated_offset_through_a_walk():
    rec, _, calibration = take()
    centres, lags, corr = lag_track(rec, calibration, "cam0")
    good = corr >= 0.5
    assert good.mean() > 0.8
    # the simulated IMU clock runs 40 ms ahead; the windows agree with it to a few ms
    assert np.abs(np.median(lags[good]) - 0.040) < 0.015
    assert np.ptp(lags[good]) < 0.04


@pytest.mark.parametrize("step_s", [0.1, 0.07])
def test_a_step_forward_is_found_where_it_is_and_re_timed_away(step_s):
    rec, _, calibration = take()
    stepped = clock_step(rec, STEP_AT_S, step_s)
    (step,) = find_clock_steps(stepped, calibration)
    t0 = rec.keypoints["cam0"].t_s
    first = int(np.searchsorted(t0, STEP_AT_S))
    assert step.camera == "cam0" and step.at_s == pytest.approx(t0[first] + step_s)
    assert step.step_s == pytest.approx(step_s, abs=1e-9)  # the stamps' own step
    assert step.lag_before_s - step.lag_after_s == pytest.approx(step_s, abs=0.03)
    assert "stepped" in step.describe() and f"{1e3 * step_s:+.0f} ms" in step.describe()
    # re-timed, the stamps are the undisturbed ones
    again = retime(stepped, [step]).keypoints["cam0"]
    np.testing.assert_allclose(again.t_s, t0, atol=1e-9)
    np.testing.assert_array_equal(again.uv_px, rec.keypoints["cam0"].uv_px)


def test_dropped_frames_and_a_clean_take_are_no_step():
    rec, _, calibration = take()
    assert find_clock_steps(rec, calibration) == []
    assert find_clock_steps(_dropped(rec, [300, 301, 302, 303, 304, 305, 660, 900]),
                            calibration) == []


def test_a_whole_number_of_periods_back_is_not_found():
    """The documented limit: a step back by whole frame periods leaves no mark in the stamps
    (60 fps: 100 ms is six periods), so nothing tells it from the motion alone."""
    rec, _, calibration = take()
    assert find_clock_steps(clock_step(rec, STEP_AT_S, -0.1), calibration) == []


def test_without_foot_imus_nothing_is_tracked_or_changed():
    rec, _, calibration = take()
    no_feet = replace(rec, imus={n: s for n, s in rec.imus.items()
                                 if s.segment not in ("l_ankle", "r_ankle")})
    stepped = clock_step(no_feet, STEP_AT_S, 0.1)
    _, lags, _ = lag_track(stepped, calibration, "cam0")
    assert np.isnan(lags).all()
    assert find_clock_steps(stepped, calibration) == []


def test_the_estimator_re_times_the_step_flags_it_and_says_so():
    rec, skeleton, calibration = take()
    stepped = clock_step(rec, STEP_AT_S, 0.1)
    est = Estimator(stepped, load_method("full"), skeleton, calibration)
    np.testing.assert_allclose(est.meas.t_s, Estimator(rec, load_method("full"), skeleton,
                                                       calibration).meas.t_s, atol=1e-9)
    (note,) = est.calibration.report["clock_steps"]
    assert note["camera"] == "cam0" and note["step_ms"] == pytest.approx(100.0)
    assert any("stepped +100 ms" in w for w in est.calibration.report["warnings"])
    est.reset()
    first = int(np.searchsorted(est.meas.t_s, STEP_AT_S))
    flags = []
    while not est.done and est.f <= first + 1:
        flags.append(est.step().flags)
    flagged = [f for f, bits in enumerate(flags) if bits & Flag.CLOCK_STEP]
    assert flagged == [first]
