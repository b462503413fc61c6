"""Retargeting checks itself (issue 24): every family, turning and resting in other poses,
retargets within a few cm and inside the range of motion, angles never wind up, and a fit
that does not hold is refused.

The fixtures are written by tests/bvh_families_writer.py: a motion of ours as a BVH of
another family's hierarchy (its names, its bones, the pose it rests in)."""

import numpy as np
import pytest
from bvh_families_writer import ASF19, family_from_names, write_family_bvh
from test_bvh_families import FAMILIES

from fgposer.body import JOINT_NAMES, Skeleton
from fgposer.errors import FgposerError
from fgposer.io.bvh import read_bvh
from fgposer.sim.retarget import (
    MAX_ROM_EXCESS_DEG,
    _wrapped,
    retarget,
)
from fgposer.sim.walk import WalkParams, make_walk

_PARENTS = dict(zip(JOINT_NAMES, [None, *(JOINT_NAMES[p] for p in
                                          Skeleton.from_height(1.75).parents[1:])], strict=True))
# each family rests in a pose of its own: the T-pose is the one our skeleton rests in
REST = {family: ("apose", "npose")[k % 2] for k, family in enumerate(sorted(FAMILIES))}


@pytest.fixture(scope="module")
def turning_walk():
    """A walk with a 90 degree left turn (straight, turn, straight)."""
    return make_walk(WalkParams(path="turn", duration_s=9.0))


def _yaw_turned_deg(motion) -> float:
    x = motion.T_world_pelvis[:, :3, 0]
    yaw = np.unwrap(np.arctan2(x[:, 1], x[:, 0]))
    return float(np.degrees(yaw[-1] - yaw[0]))


def _check(motion, report, truth=None):
    assert report.joint_error_cm_mean < 4.0, report
    assert max(report.rom_excess_deg.values(), default=0.0) <= MAX_ROM_EXCESS_DEG, report
    # wrapped and continuous: no angle beyond a turn of its range, no jump between frames
    centre = motion.skeleton.rom_rad.mean(axis=1)
    assert np.all(np.abs(motion.q - centre) <= np.pi + 1e-9)
    np.testing.assert_allclose(_wrapped(motion.skeleton, motion.q[-1]), motion.q[-1])
    jumps = np.abs(np.diff(motion.q, axis=0)).max(axis=0)
    if truth is not None and len(truth.q) == len(motion.q):
        # no faster than the motion itself (a real hand jumps 58 deg in a frame at 30 fps)
        own = np.abs(np.diff(truth.q, axis=0)).max(axis=0)
        assert np.all(jumps < own + np.radians(20.0)), motion.skeleton.dof_names[
            int(np.argmax(jumps - own))]
    else:
        assert jumps.max() < np.radians(40.0), motion.skeleton.dof_names[int(jumps.argmax())]
    if truth is not None:
        assert _yaw_turned_deg(motion) == pytest.approx(_yaw_turned_deg(truth), abs=5.0)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_family_turning_from_another_rest_pose(turning_walk, tmp_path, family):
    path = tmp_path / f"{family}.bvh"
    write_family_bvh(path, turning_walk, family_from_names(FAMILIES[family], _PARENTS),
                     rest=REST[family], rate_hz=30.0)
    motion, report = retarget(read_bvh(path), rate_hz=30.0)
    assert _yaw_turned_deg(turning_walk) == pytest.approx(90.0, abs=3.0)
    _check(motion, report, turning_walk)


@pytest.mark.parametrize("rest", ["npose", "tpose"])
def test_cmu_asf_19_joint_family_turning(turning_walk, tmp_path, rest):
    """ROOT pelvis, lfemur/ltibia/lfoot/ltoes, one thorax under the pelvis carrying head and
    both clavicles (from one point), 30 fps, root channels Z X Y: retargeted at 26.8 cm mean
    error with spine angles wound up to 735 deg before the fit was made to check itself."""
    path = tmp_path / "asf.bvh"
    write_family_bvh(path, turning_walk, ASF19, rest=rest, rate_hz=30.0)
    bvh = read_bvh(path)
    assert bvh.rate_hz == pytest.approx(30.0) and bvh.n_joints - bvh.is_end_site.sum() == 19
    motion, report = retarget(bvh, rate_hz=30.0)
    _check(motion, report, turning_walk)


def test_cmu_asf_19_joint_family_of_real_motion(bvh_dir, tmp_path):
    """The same family carrying a real CMU walk to a stop (the cgspeed retarget of 131_01,
    6 s): within 4 cm of its own joints, inside the range of motion."""
    source = read_bvh(bvh_dir / "walk_start_stop_cmu131_01.bvh", drop_lead_in=True)
    truth, _ = retarget(source.frames(0, int(6 * source.rate_hz)), rate_hz=30.0)
    path = tmp_path / "asf_walk.bvh"
    write_family_bvh(path, truth, ASF19, rest="npose")
    motion, report = retarget(read_bvh(path), rate_hz=30.0)
    _check(motion, report, truth)


def test_a_wrong_mapping_is_refused_naming_the_joints_and_writing_the_template(
        turning_walk, tmp_path):
    path = tmp_path / "mixamo.bvh"
    start = turning_walk.frames(0, int(4 * turning_walk.rate_hz))  # a bad fit is slow
    write_family_bvh(path, start, family_from_names(FAMILIES["mixamo"], _PARENTS),
                     rate_hz=30.0)
    bvh = read_bvh(path)
    # the knees swapped with the elbows: the fit cannot follow the BVH's joints
    wrong = {"l_knee": "mixamorig:LeftForeArm", "l_elbow": "mixamorig:LeftLeg",
             "r_knee": "mixamorig:RightForeArm", "r_elbow": "mixamorig:RightLeg"}
    template = tmp_path / "out.mapping.toml"
    with pytest.raises(FgposerError, match=r"retargeting refused: .*cm from the BVH's joints "
                                           r"on average .*worst: .*cm") as err:
        retarget(bvh, wrong, rate_hz=30.0, template=template)
    assert str(template) in str(err.value)
    assert 'l_knee = "mixamorig:LeftForeArm"' in template.read_text()


def test_motion_beyond_the_range_of_motion_is_refused_unless_allowed(turning_walk, tmp_path):
    walk = turning_walk.frames(0, int(4 * turning_walk.rate_hz))
    q = walk.q.copy()
    knee = walk.skeleton.dof_names.index("l_knee_flexion")
    q[:, knee] = np.radians(-45.0)  # the knee bent 40 deg backwards (beyond -5) all along
    bent = type(walk)(walk.skeleton, walk.t_s, walk.T_world_pelvis, q, walk.name)
    path = tmp_path / "bent.bvh"
    write_family_bvh(path, bent, family_from_names(FAMILIES["rokoko"], _PARENTS),
                     rate_hz=30.0)
    with pytest.raises(FgposerError, match=r"leaves the range-of-motion table .* "
                                           r"l_knee_flexion [2-4]\d deg .*--beyond-rom"):
        retarget(read_bvh(path), rate_hz=30.0)
    motion, report = retarget(read_bvh(path), rate_hz=30.0, beyond_rom=True)
    assert any("l_knee_flexion" in w for w in report.warnings)
    # followed, not clamped at the table's -5 (the fit's range-of-motion hinge, which decides
    # what the BVH leaves free, gives back ~9 of the 40 deg)
    assert np.degrees(motion.q[:, knee]).min() < -30.0


def test_wrapping_keeps_the_rotation():
    skel = Skeleton.from_height(1.75)
    rng = np.random.default_rng(3)
    q = rng.uniform(-12.0, 12.0, skel.n_dof)
    from fgposer.body import forward_kinematics

    a = forward_kinematics(skel, np.eye(4), q).R_world_joint
    w = _wrapped(skel, q)
    b = forward_kinematics(skel, np.eye(4), w).R_world_joint
    np.testing.assert_allclose(a, b, atol=1e-9)
    assert np.all(np.abs(w - skel.rom_rad.mean(axis=1)) <= np.pi + 1e-9)
