"""The window's contact gate against the truth's contacts."""

import numpy as np


def test_the_gate_scores_of_the_short_walk(estimates):
    """On the 6 s simulated walk the window's feet-down state against the truth's contacts:
    it keeps rejecting swinging feet (precision) and finds most stance frames (recall)."""
    from fgposer.estimator.results import metrics

    recording, (_, fixed_lag) = estimates
    scores = metrics(fixed_lag, recording)["contact"]
    print(scores)
    assert scores["precision"] >= 0.9
    assert scores["recall"] >= 0.8


def test_a_shank_imu_tells_the_planted_foot_without_a_foot_imu():
    """sparse6 has no foot IMU: the ankle's acceleration, the shank IMU's moved along the
    shank (fgposer.estimator.problem.foot_stillness), tells the stance frames of a walk."""
    from fgposer.estimator.methods import load_method
    from fgposer.estimator.problem import foot_stillness, shank_to_ankle
    from fgposer.estimator.run import Estimator
    from fgposer.imu import load_sensor_layout
    from fgposer.metrics import contact_scores, contacts_from_truth
    from fgposer.sim.cameras import cameras_for_motion
    from fgposer.sim.noise import load_noise_profile
    from fgposer.sim.simulate import simulate
    from fgposer.sim.walk import WalkParams, make_walk

    walk = make_walk(WalkParams(duration_s=6.0))
    sim = simulate(walk, load_sensor_layout("sparse6"), cameras_for_motion(walk, 1),
                   load_noise_profile("realistic"), seed=3)
    meas = Estimator(sim.recording, load_method("fixed-lag"), walk.skeleton).meas
    dt = float(np.median(np.diff(meas.t_s)))
    r = shank_to_ankle(walk.skeleton)
    still = np.array([[foot_stillness(meas, f, dt, r)[s] for s in ("l", "r")]
                      for f in range(meas.n_frames)])
    idx = np.clip(np.searchsorted(walk.t_s, meas.t_s), 0, len(walk.t_s) - 1)
    true = np.stack([contacts_from_truth(walk.sole_points_world(side)[idx], 1.0 / dt)
                     for side in ("l", "r")], axis=1)
    walking = meas.t_s > 2.5  # after the hold and the stamp
    scores = contact_scores(still[walking] > 0, true[walking])
    print(scores)
    assert scores["precision"] >= 0.9
    assert scores["recall"] >= 0.4
    # without the shank's place on the bone nothing is told still
    assert not any(foot_stillness(meas, f, dt)[s] for f in range(meas.n_frames)
                   for s in ("l", "r"))
