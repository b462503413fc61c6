"""The procedural walk: calibration prefix, gait, no foot sliding, speed, step, paths."""

import numpy as np
import pytest

from fgposer.sim.walk import WalkParams, make_walk


def contact_slides_cm(motion, side: str, height_m: float = 0.002) -> float:
    """Longest horizontal slide (cm) of any sole point over a run of frames on the floor."""
    sole = motion.sole_points_world(side)
    on = sole[..., 2] < height_m
    both = on[1:] & on[:-1]
    step = np.linalg.norm(np.diff(sole[..., :2], axis=0), axis=-1) * both
    worst = 0.0
    for k in range(sole.shape[1]):
        run = 0.0
        for moved, held in zip(step[:, k], both[:, k], strict=True):
            run = run + moved if held else 0.0
            worst = max(worst, run)
    return 100 * worst


@pytest.fixture(scope="module", params=["straight", "circle", "figure8"])
def walk(request):
    return make_walk(WalkParams(path=request.param, duration_s=14.0))


def test_feet_do_not_slide_or_sink(walk):
    for side in ("l", "r"):
        assert contact_slides_cm(walk, side) < 1.0
        assert walk.sole_points_world(side)[..., 2].min() > -0.005


def test_starts_with_a_tpose_hold_then_a_foot_stamp(walk):
    hold = walk.t_s < walk.events["tpose_end"]
    assert hold.sum() >= 60
    np.testing.assert_allclose(walk.q[hold], 0.0, atol=1e-9)
    root = walk.T_world_pelvis[hold, :3, 3]
    assert np.ptp(root, axis=0).max() < 1e-3
    # the right foot is lifted before the stamp and down at it; the left stays down
    right = walk.sole_points_world("r")[..., 2].min(axis=1)
    left = walk.sole_points_world("l")[..., 2].min(axis=1)
    stamp = walk.events["stamp"]
    before = (walk.t_s > stamp - 0.2) & (walk.t_s < stamp - 0.1)
    assert right[before].min() > 0.05
    assert right[np.argmin(np.abs(walk.t_s - stamp - 0.05))] < 0.005
    assert left[walk.t_s < stamp + 0.3].max() < 0.005


def test_speed_and_step_length():
    params = WalkParams(path="straight", speed_m_s=1.4, step_length_m=0.75, duration_s=16.0)
    walk = make_walk(params)
    steady = walk.t_s > walk.events["stamp"] + 4.0
    xy = walk.T_world_pelvis[steady, :2, 3]
    speed = np.linalg.norm(xy[-1] - xy[0]) / (walk.t_s[steady][-1] - walk.t_s[steady][0])
    assert speed == pytest.approx(1.4, rel=0.05)
    cadence_hz = walk.meta["cadence_steps_per_min"] / 60.0
    assert speed / cadence_hz == pytest.approx(0.75, rel=0.05)  # metres per step


def test_circle_follows_its_radius():
    walk = make_walk(WalkParams(path="circle", radius_m=2.5, duration_s=30.0))
    steady = walk.t_s > walk.events["stamp"] + 3.0
    xy = walk.T_world_pelvis[steady, :2, 3]
    # algebraic circle fit: x^2 + y^2 + D x + E y + F = 0
    A = np.c_[xy, np.ones(len(xy))]
    D, E, F = np.linalg.lstsq(A, -(xy**2).sum(axis=1), rcond=None)[0]
    radius = np.sqrt(D * D / 4 + E * E / 4 - F)
    assert radius == pytest.approx(2.5, rel=0.1)


def test_figure_eight_turns_both_ways():
    walk = make_walk(WalkParams(path="figure8", radius_m=1.5, duration_s=30.0))
    x_axis = walk.T_world_pelvis[:, :2, 0]
    heading = np.unwrap(np.arctan2(x_axis[:, 1], x_axis[:, 0]))
    turn = np.diff(heading)
    assert (turn > 0.002).any() and (turn < -0.002).any()


def test_rejects_bad_parameters():
    with pytest.raises(ValueError, match="path: expected"):
        WalkParams(path="zigzag")
    with pytest.raises(ValueError, match="step_length_m: expected 0.2-1.2 m"):
        WalkParams(step_length_m=2.0)
    with pytest.raises(ValueError, match="duration_s: expected at least"):
        WalkParams(duration_s=3.0)
