"""The hold's camera fit with the body's proportions fitted too (issue 24, a hold fit that is
good, not just flagged): a body off its height's proportions is recovered, a normal one is
left alone, the estimator and the exports use the body fitted, and a fit that is still
doubtful says why."""

from dataclasses import replace

import numpy as np
import pytest

from fgposer.body import Skeleton, forward_kinematics
from fgposer.body.skeleton import BODY_SCALES, body_scales_between
from fgposer.camera import Camera
from fgposer.errors import FgposerError
from fgposer.estimator import calibration
from fgposer.estimator.calibration import (
    DOUBTFUL_REPROJECTION_SHARE,
    calibrate,
    initial_root_pose,
)
from fgposer.estimator.methods import load_method
from fgposer.estimator.run import Estimator
from fgposer.export import load_run
from fgposer.imu import load_sensor_layout
from fgposer.io.npz import save_npz
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk

HEIGHT_M = 1.75
# a body off the height's proportions, as the retargeted BVH figures are (issue 24: legs
# 10-15 % longer, upper arms 20 % shorter, hips wider)
OFF = {"thigh": 1.12, "shank": 1.15, "upper_arm": 0.82, "forearm": 1.06,
       "shoulder_width": 1.08, "hip_width": 1.12}


def _take(skeleton: Skeleton, seed: int = 3, noise: str = "realistic"):
    motion = make_walk(WalkParams(height_m=HEIGHT_M, duration_s=6.0, heading_deg=-30.0),
                       skeleton=skeleton)
    rec = simulate(motion, load_sensor_layout("totalcapture13"), cameras_for_motion(motion, 1),
                   load_noise_profile(noise), seed).recording
    return motion, rec


@pytest.fixture(scope="module")
def off_body():
    return _take(Skeleton.from_height(HEIGHT_M).with_body_scales(OFF))


@pytest.fixture(scope="module")
def normal_body():
    return _take(Skeleton.from_height(HEIGHT_M))


# how well one camera's view of a 1.5 s hold tells each proportion, with realistic noise
# (measured on seeds 3 and 4): the legs, the trunk and the hips to a few %, the arm loosely,
# its split between the shoulders' width and its two segments (the shoulder, elbow and
# wrist keypoints on one line, seen obliquely) to ~15 %, its reach to ~3 %
TOLERANCE = {"thigh": 0.05, "shank": 0.05, "trunk": 0.05, "head": 0.06, "hip_width": 0.05,
             "upper_arm": 0.16, "forearm": 0.1, "shoulder_width": 0.1}
REACH_TOLERANCE = 0.04


def _reach_m(skeleton: Skeleton) -> float:
    """The left wrist's distance from the body's midline in the T-pose, m."""
    T = np.eye(4)
    pose = forward_kinematics(skeleton, T, skeleton.zero_pose())
    return float(pose.p_world_joint[skeleton.joint_index("l_wrist"), 1])


def _root_error_m(calib, motion) -> float:
    return float(np.linalg.norm(calib.T_world_pelvis0[:3, 3] - motion.T_world_pelvis[0, :3, 3]))


def test_with_body_scales_scales_and_composes():
    base = Skeleton.from_height(HEIGHT_M)
    body = base.with_body_scales({"thigh": 1.1, "upper_arm": 0.9})
    knee, elbow = base.joint_index("l_knee"), base.joint_index("r_elbow")
    assert np.allclose(body.offsets[knee], 1.1 * base.offsets[knee])
    assert np.allclose(body.offsets[elbow], 0.9 * base.offsets[elbow])
    # the longer thigh raises the standing root and the stature by as much
    rise = 0.1 * -base.offsets[knee, 2]
    assert body.standing_root_height() == pytest.approx(base.standing_root_height() + rise)
    assert body.stature() == pytest.approx(base.stature() + rise)
    assert base.stature() == pytest.approx(HEIGHT_M)
    again = body.with_body_scales({"thigh": 1.1})
    assert again.body_scales == pytest.approx({"thigh": 1.21, "upper_arm": 0.9})
    measured = body_scales_between(base, again)
    assert measured["thigh"] == pytest.approx(1.21) and measured["hip_width"] == 1.0
    with pytest.raises(FgposerError, match="body scales.*expected names"):
        base.with_body_scales({"neck_length": 1.1})
    with pytest.raises(FgposerError, match="positive factor"):
        base.with_body_scales({"thigh": 0.0})


def test_exact_detections_give_the_body_exactly(monkeypatch):
    """Without noise and with the prior on the proportions made negligible, every proportion
    and the root come back exactly (the fit's model of the body is exact); with the prior as
    it is, the proportions the hold shows well (legs, trunk, head) still do, and the arm's
    split (shoulder, elbow and wrist on one line in the T-pose) is pulled towards 1 by the
    prior, which costs only ~1 px."""
    motion, rec = _take(Skeleton.from_height(HEIGHT_M).with_body_scales(OFF), noise="clean")
    base = Skeleton.from_height(rec.subject.height_m)
    (camera, track), = rec.keypoints.items()
    hold = (0.2, rec.meta["event_tpose_end_s"] - 0.2)  # camera clock, inside the true hold

    def fit():
        T0, report = initial_root_pose(track, rec.cameras[camera], base, hold, fit_body=True)
        error_m = float(np.linalg.norm(T0[:3, 3] - motion.T_world_pelvis[0, :3, 3]))
        return report, error_m

    report, error_m = fit()
    for name in ("thigh", "shank", "trunk", "head"):
        assert report["body_scales"][name] == pytest.approx(OFF.get(name, 1.0), abs=0.01), name
    assert report["reprojection_rms_px"] < 1.0
    assert error_m < 0.005
    monkeypatch.setattr(calibration, "BODY_SCALE_PRIOR_PX", 1e-3)
    report, error_m = fit()
    for name, scale in report["body_scales"].items():
        assert scale == pytest.approx(OFF.get(name, 1.0), abs=0.002), name
    assert report["reprojection_rms_px"] < 0.01
    assert error_m < 1e-4


def test_a_body_off_its_heights_proportions_is_fitted(off_body):
    motion, rec = off_body
    base = Skeleton.from_height(rec.subject.height_m)
    fitted = calibrate(rec, base)
    plain = calibrate(rec, base, fit_body=False)
    scales = fitted.report["body_scales"]
    for name in BODY_SCALES:
        assert scales[name] == pytest.approx(OFF.get(name, 1.0), abs=TOLERANCE[name]), name
    assert _reach_m(fitted.skeleton) == pytest.approx(_reach_m(motion.skeleton),
                                                     rel=REACH_TOLERANCE)
    assert fitted.skeleton is not None and fitted.skeleton.body_scales == scales
    share = fitted.report["quality"]["reprojection_share"]
    assert share < 0.4 * DOUBTFUL_REPROJECTION_SHARE
    assert share < 0.5 * plain.report["quality"]["reprojection_share"]
    assert fitted.report["quality"]["verdict"] == "good"
    assert _root_error_m(fitted, motion) < 0.05 < _root_error_m(plain, motion)
    assert plain.skeleton is None and "body_scales" not in plain.report


def test_a_normal_body_keeps_its_proportions(normal_body):
    motion, rec = normal_body
    calib = calibrate(rec, Skeleton.from_height(rec.subject.height_m))
    for name, scale in calib.report["body_scales"].items():
        assert scale == pytest.approx(1.0, abs=TOLERANCE[name]), name
    assert _reach_m(calib.skeleton) == pytest.approx(_reach_m(motion.skeleton),
                                                    rel=REACH_TOLERANCE)
    assert calib.report["quality"]["body_stature_ratio"] == pytest.approx(1.0, abs=0.02)
    assert _root_error_m(calib, motion) < 0.06
    assert calib.report["body_scales_at_bound"] == []


def test_the_estimator_uses_the_body_fitted_and_export_rebuilds_it(off_body, tmp_path):
    _, rec = off_body
    est = Estimator(rec, load_method("full"))
    assert est.skeleton is est.calibration.skeleton
    assert est.skeleton.body_scales == est.calibration.report["body_scales"]
    given = Skeleton.from_height(rec.subject.height_m)
    with_given = Estimator(rec, load_method("full"), skeleton=given)
    assert with_given.skeleton is given and with_given.calibration.skeleton is None
    # poses.npz as write_estimate writes it: the export's body is the estimator's, the
    # points it carries included
    from fgposer.estimator.results import body_scale_arrays

    skel = est.skeleton
    T = np.tile(np.eye(4), (2, 1, 1))
    save_npz(tmp_path / "poses.npz", {
        "t_s": np.arange(2) / 60.0, "T_world_pelvis_online": T,
        "joint_angles_online": np.zeros((2, skel.n_dof)), "dof_names": np.array(skel.dof_names),
        "skeleton_offsets": skel.offsets, "skeleton_height_m": np.float64(skel.height_m),
        **body_scale_arrays(skel)})
    back = load_run(tmp_path).skeleton
    assert np.array_equal(back.offsets, skel.offsets)
    assert back.body_scales == pytest.approx(skel.body_scales)
    for name, (segment, offset) in skel.landmarks.items():
        assert back.landmarks[name][0] == segment and np.allclose(back.landmarks[name][1],
                                                                   offset), name
    save_npz(tmp_path / "poses.npz", {**dict(np.load(tmp_path / "poses.npz")),
                                      "skeleton_scale_names": np.array(["neck_length"]),
                                      "skeleton_scales": np.array([1.1])})
    with pytest.raises(FgposerError, match="poses.npz: skeleton_scale_names"):
        load_run(tmp_path)


def test_a_doubtful_fit_says_why(normal_body):
    """A focal length 35 % off: the body fitted to it stands far off the subject's height,
    and the verdict says the height or the camera's calibration is wrong; the arms held down
    while a T-pose is assumed: the verdict points at the arms and the pose."""
    motion, rec = normal_body
    (name, cam), = rec.cameras.items()
    K = cam.K.copy()
    K[1, 1] *= 0.65
    wrong = replace(rec, cameras={name: Camera(name, cam.width_px, cam.height_px, K, cam.dist,
                                               cam.R_cam_world, cam.t_cam_world)})
    try:
        calib = calibrate(wrong, Skeleton.from_height(rec.subject.height_m))
    except FgposerError as err:
        assert "calibration refused" in str(err)
    else:
        verdict = calib.report["quality"]["verdict"]
        assert "focal length" in verdict and "times the subject's" in verdict
        assert any("doubtful calibration" in w for w in calib.report["warnings"])
    calib = calibrate(rec, Skeleton.from_height(rec.subject.height_m), pose="npose")
    verdict = calib.report["quality"]["verdict"]
    assert "arms" in verdict and "--pose" in verdict

