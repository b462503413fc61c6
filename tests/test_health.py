"""The run's health check (fgposer/estimator/health.py; docs/estimator.md, "Run health"): a
healthy short take gives no warning, broken ones name their likely cause, and the findings
reach metrics.json, calibration.json, frames.csv and the printout."""

import csv
import json
from dataclasses import replace

import numpy as np
import pytest

from fgposer.estimator.health import (
    MAX_RESTART_SHARE,
    SENSOR_RESIDUAL_DEG,
    assess,
    health_lines,
)
from fgposer.flags import Flag
from fgposer.geometry import exp_so3, rotation_z

# one worker runs this module (--dist loadgroup): its module fixture (the healthy take and its run)
# is computed once, not once a worker
pytestmark = pytest.mark.xdist_group("test_health")


@pytest.fixture(scope="module")
def take():
    """A 6 s simulated walk (13 IMUs, one camera, realistic noise, seed 3), its calibration
    (as ``fgposer run`` finds it) and the healthy per-frame estimate."""
    from fgposer.estimator.methods import load_method
    from fgposer.estimator.run import Estimator
    from fgposer.estimator.startup import calibrate_causal
    from fgposer.imu import load_sensor_layout
    from fgposer.sim.cameras import cameras_for_motion
    from fgposer.sim.noise import load_noise_profile
    from fgposer.sim.simulate import simulate
    from fgposer.sim.walk import WalkParams, make_walk

    walk = make_walk(WalkParams(duration_s=6.0))
    sim = simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                   load_noise_profile("realistic"), seed=3)
    calib = calibrate_causal(sim.recording, walk.skeleton)
    est = Estimator(sim.recording, load_method("full"), walk.skeleton, calib).run()
    return sim.recording, walk.skeleton, calib, est


def test_a_healthy_take_gives_no_warning(take):
    rec, _, _, est = take
    health = assess(est, rec.cameras)
    assert health.ok, [w.message for w in health.warnings]
    s = health.summary
    assert s["restart_share"] <= MAX_RESTART_SHARE
    worst = max(v["median_deg"] for v in s["imu_residual_deg"].values())
    assert worst < SENSOR_RESIDUAL_DEG / 2  # measured 1.3 deg
    assert 0 < s["keypoint_residual"]["cam0"] < 0.025  # measured 1.1 % of the height
    assert "heading_refit" not in s  # the heading test runs only on a doubtful camera fit
    assert health.imu_residual_deg.shape == est.t_s.shape
    json.dumps(health.to_dict(), allow_nan=False)  # no NaN in metrics.json
    (line,) = health_lines(health.to_dict())
    assert line.startswith("run health: no warning (restarts 0.0%")


def test_swapped_shank_sensors_name_the_pair(take):
    from fgposer.estimator.methods import load_method
    from fgposer.estimator.run import Estimator

    rec, skeleton, calib, _ = take
    left, right = rec.imus["l_shank"], rec.imus["r_shank"]
    swapped = replace(rec, imus={**rec.imus, "l_shank": replace(left, segment=right.segment),
                                 "r_shank": replace(right, segment=left.segment)})
    # the hold cannot tell the shanks apart (both hang alike), so the take's calibration
    # stands; the range-of-motion check needs no camera, so the quick imu-only method will do
    est = Estimator(swapped, load_method("imu-only"), skeleton, calib).run()
    health = assess(est, swapped.cameras)
    first = health.warnings[0]
    assert first.cause == "mapping", first.message
    assert "swapped" in first.message, first.message
    # the knees out alike on both sides: the shanks' or the thighs' pair (the full method
    # also puts the ankles out, and names the shanks alone: tools/health_report.py)
    assert {"l_shank", "r_shank"} <= set(first.evidence["sensors"]) \
        <= {"l_shank", "r_shank", "l_thigh", "r_thigh"}
    assert {"l_knee", "r_knee"} <= set(first.evidence["rom_out_joints"])


def test_a_heading_turned_90_deg_names_heading(take):
    """The IMU world's heading 90 deg off: every IMU orientation turned about the vertical,
    and the estimate with them (as the estimator gives it: tools/health_report.py heading90
    runs it), about its pelvis; the IMUs agree, the camera does not."""
    rec, _, _, est = take
    Rz = rotation_z(np.pi / 2)
    T = est.T_online.copy()
    T[:, :3, :3] = Rz @ T[:, :3, :3]
    meas = replace(est.measurements, R_world_bone=Rz @ est.measurements.R_world_bone)
    health = assess(replace(est, T_online=T, measurements=meas), rec.cameras)
    causes = [w.cause for w in health.warnings]
    assert causes and causes[0] == "heading", [w.message for w in health.warnings]
    refit = health.summary["heading_refit"]
    assert 70 < abs(refit["turn_deg"]) < 110
    assert refit["residual_turned"] < 0.5 * refit["residual_fixed"]
    assert "--heading-axis" in health.warnings[0].message


def test_restarts_past_2_percent_warn(take):
    rec, _, _, est = take
    F = len(est.t_s)
    for share, warned in ((0.01, False), (0.05, True)):
        flags = est.flags.copy()
        flags[np.arange(int(share * F)) * int(1 / share)] |= Flag.RESTARTED
        health = assess(replace(est, flags=flags), rec.cameras)
        assert (not health.ok) is warned
        if warned:
            w = health.warnings[0]
            assert w.cause == "divergence" and "restarted the estimator on" in w.message
            assert w.evidence["restart_share"] == pytest.approx(share, abs=0.005)
            (line,) = health_lines(health.to_dict(), "full")
            assert line.startswith("warning: run health (full): divergence: ")


def test_one_sensor_off_names_it(take):
    """A sensor whose measurements the estimate does not follow (its mounting turned 90 deg
    about its bone after the hold, the estimate held by the others) is named alone."""
    rec, _, _, est = take
    i = est.measurements.sensors.index("l_forearm")
    R = est.measurements.R_world_bone.copy()
    R[:, i] = R[:, i] @ exp_so3(np.array([np.pi / 2, 0.0, 0.0]))
    off = replace(est, measurements=replace(est.measurements, R_world_bone=R))
    health = assess(off, rec.cameras)
    (w,) = health.warnings
    assert w.cause == "mapping" and list(w.evidence["sensors"]) == ["l_forearm"]
    assert 80 < w.evidence["sensors"]["l_forearm"]["median_deg"] < 100


def test_imu_only_is_not_held_to_the_camera(take):
    """Without the keypoint term (imu-only) the root drifts by design: no camera findings."""
    rec, _, _, est = take
    costs = {**est.costs, "keypoints": np.zeros_like(est.costs["keypoints"])}
    T = est.T_online.copy()
    T[:, 0, 3] += np.linspace(0.0, 1.0, len(T))  # a metre of drift
    health = assess(replace(est, costs=costs, T_online=T), rec.cameras)
    assert health.ok and health.summary["keypoint_residual"] == {}


def test_the_health_is_written_with_the_run(take, tmp_path):
    from fgposer.estimator.results import write_estimate

    rec, _, _, est = take
    doc = write_estimate(est, rec, tmp_path)
    assert doc["health"]["ok"] and doc["health"]["warnings"] == []
    written = json.loads((tmp_path / "metrics.json").read_text())
    assert written["health"]["restart_share"] == doc["health"]["restart_share"]
    calib = json.loads((tmp_path / "calibration.json").read_text())
    assert set(calib["health"]["imu_residual_deg"]) == set(rec.imus)
    with (tmp_path / "frames.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    # empty where nothing was measured (the take's last frame has no IMU sample)
    late = [float(r["imu_residual_deg"]) for r in rows[-60:] if r["imu_residual_deg"]]
    assert len(late) >= 59 and 0 < np.median(late) < SENSOR_RESIDUAL_DEG
    assert sum(r["keypoint_residual"] != "" for r in rows[-60:]) >= 59


def test_crossed_legs_are_named(take):
    """The camera's left and right legs swapped (the detector's sides mixed up, or the legs'
    sensors swapped under sparse6, which tools/health_report.py measures: 20 % of the frames
    crossed): the estimate's legs fit them crossed."""
    from fgposer.body.keypoints import LAYOUTS

    rec, _, _, est = take
    meas = est.measurements
    name = next(iter(meas.keypoints))
    marks = LAYOUTS[meas.layout[name]].landmarks
    a = [marks.index(f"l_{p}") for p in ("knee", "ankle")]
    b = [marks.index(f"r_{p}") for p in ("knee", "ankle")]
    uv, conf = (x.copy() for x in meas.keypoints[name])
    uv[:, a + b], conf[:, a + b] = uv[:, b + a], conf[:, b + a]
    mixed = replace(est, measurements=replace(meas, keypoints={name: (uv, conf)}))
    health = assess(mixed, rec.cameras)
    assert health.summary["crossed_limbs"]["legs"] > 0.3
    assert health.summary["crossed_limbs"]["arms"] < 0.02
    (w,) = [w for w in health.warnings if w.evidence.get("limb") == "legs"]
    assert w.cause == "mapping" and "detector's left and right" in w.message
    assert assess(est, rec.cameras).summary["crossed_limbs"]["legs"] < 0.02  # measured 0.6 %
