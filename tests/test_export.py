"""Exports (fgposer.export): BVH, TRC, MOT and STO, each read back."""

from pathlib import Path

import numpy as np
import pytest
from conftest import fgposer_in_process

from fgposer.body import Skeleton, forward_kinematics
from fgposer.errors import FgposerError
from fgposer.export import RunPoses, export, load_run, parse_formats
from fgposer.geometry import euler_to_matrix, exp_so3, quat_wxyz_to_matrix
from fgposer.io.bvh import M_OURS_BVH, read_bvh, write_bvh
from fgposer.io.mot import A_OPENSIM_OURS, MAPPED, read_mot, write_mot
from fgposer.io.opensense import OPENSIM_BODIES, read_orientations_sto
from fgposer.io.trc import read_trc

F = 40


@pytest.fixture(scope="module")
def poses() -> RunPoses:
    """Random poses over the whole range of motion, a moving and turning root."""
    skel = Skeleton.from_height(1.68)
    rng = np.random.default_rng(0)
    q = rng.uniform(skel.rom_rad[:, 0], skel.rom_rad[:, 1], size=(F, skel.n_dof))
    T = np.tile(np.eye(4), (F, 1, 1))
    T[:, :3, :3] = exp_so3(rng.normal(0.0, 1.0, (F, 3)))
    T[:, :3, 3] = rng.normal(0.0, 2.0, (F, 3))
    return RunPoses(skel, np.arange(F) / 60.0, T, q, "online", Path("<test>"))


def _fk(poses: RunPoses):
    return forward_kinematics(poses.skeleton, poses.T_world_pelvis, poses.q)


# ------------------------------------------------------------------------------ BVH


@pytest.mark.parametrize("unit, unit_m", [("cm", 0.01), ("m", 1.0), ("mm", 0.001)])
def test_bvh_reads_back_to_the_joint_positions(poses, tmp_path, unit, unit_m):
    path = export(poses, "bvh", tmp_path / "x.bvh", unit=unit)
    bvh = read_bvh(path)  # the unit found from the figure's height
    assert bvh.unit_m == pytest.approx(unit_m)
    assert bvh.rate_hz == 60.0 and bvh.n_frames == F
    R, p = bvh.forward()
    pose = _fk(poses)
    idx = [bvh.joint_names.index(n) for n in poses.skeleton.joint_names]
    np.testing.assert_allclose(p[:, idx], pose.p_world_joint, atol=1e-4, rtol=0)
    np.testing.assert_allclose(R[:, idx], pose.R_world_joint, atol=1e-6, rtol=0)
    # an End Site at each leaf: the head top, the fingers, the toes
    assert sum(bvh.is_end_site) == 5


def test_bvh_is_y_up_with_our_rest_offsets(poses, tmp_path):
    text = export(poses, "bvh", tmp_path / "x.bvh", unit="cm").read_text()
    lines = text.splitlines()
    assert lines[:3] == ["HIERARCHY", "ROOT pelvis", "{"]
    assert "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" in text
    # the knee below the hip: along BVH -Y, the thigh's length in cm
    knee = next(i for i, line in enumerate(lines) if line.strip() == "JOINT l_knee")
    offset = np.array(lines[knee + 2].split()[1:], dtype=float)
    thigh = poses.skeleton.offsets[poses.skeleton.joint_index("l_knee")]
    np.testing.assert_allclose(offset, 100 * M_OURS_BVH.T @ thigh, atol=1e-6)
    assert offset[1] < -30


def test_bvhio_reads_our_bvh_the_same(poses, tmp_path):
    """A test-only cross-read with another reader (bvhio)."""
    bvhio = pytest.importorskip("bvhio")
    path = export(poses, "bvh", tmp_path / "x.bvh", unit="m")
    root = bvhio.readAsHierarchy(str(path))
    pose = _fk(poses)
    for f in (0, F // 2, F - 1):
        root.loadPose(f)
        for j, name in enumerate(poses.skeleton.joint_names):
            p = np.array(root.filter(name)[0].PositionWorld)
            np.testing.assert_allclose(M_OURS_BVH @ p, pose.p_world_joint[f, j], atol=1e-4)


def test_bvh_writer_refuses_bad_input(poses, tmp_path):
    skel = poses.skeleton
    T, q = poses.T_world_pelvis.copy(), poses.q.copy()
    q[3, 2] = np.nan
    with pytest.raises(FgposerError, match="finite"):
        write_bvh(tmp_path / "x.bvh", skel, T, q, 60.0)
    with pytest.raises(FgposerError, match="unit"):
        write_bvh(tmp_path / "x.bvh", skel, T, poses.q, 60.0, unit="inch")
    with pytest.raises(FgposerError, match=r"q \(F, 47\)"):
        write_bvh(tmp_path / "x.bvh", skel, T, poses.q[:, :5], 60.0)
    assert not (tmp_path / "x.bvh").exists()


# ------------------------------------------------------------------------------ TRC


def test_trc_reads_back_to_the_joint_centres(poses, tmp_path):
    path = export(poses, "trc", tmp_path / "x.trc")
    trc = read_trc(path)
    assert trc.marker_names == poses.skeleton.joint_names
    np.testing.assert_array_equal(trc.frame_numbers, np.arange(1, F + 1))
    np.testing.assert_allclose(trc.t_s, poses.t_s, atol=1e-6)
    np.testing.assert_allclose(trc.p_world_m, _fk(poses).p_world_joint, atol=1e-5)
    header = path.read_text().splitlines()
    fields = dict(zip(header[1].split("\t"), header[2].split("\t"), strict=True))
    assert fields["Units"] == "m" and float(fields["DataRate"]) == 60.0
    assert int(fields["NumMarkers"]) == poses.skeleton.n_joints
    # OpenSim's Y is up: the second column of a marker is our height
    first = np.array(header[6].split("\t")[2:5], dtype=float)
    assert first[1] == pytest.approx(_fk(poses).p_world_joint[0, 0, 2], abs=1e-6)


# ------------------------------------------------------------------------------ MOT


def _single(skel, **angles_deg):
    q = np.zeros((1, skel.n_dof))
    for name, deg in angles_deg.items():
        q[0, skel.dof_index(name)] = np.radians(deg)
    return q


@pytest.mark.parametrize("angles, expected", [
    ({"l_hip_flexion": 30}, {"hip_flexion_l": 30}),
    ({"r_hip_flexion": 30}, {"hip_flexion_r": 30}),
    ({"l_hip_abduction": 20}, {"hip_adduction_l": -20}),
    ({"r_hip_abduction": 20}, {"hip_adduction_r": -20}),
    ({"l_hip_internal_rotation": 15}, {"hip_rotation_l": 15}),
    ({"r_hip_internal_rotation": 15}, {"hip_rotation_r": 15}),
    ({"r_knee_flexion": 60}, {"knee_angle_r": 60}),
    ({"l_ankle_dorsiflexion": 10}, {"ankle_angle_l": 10}),
    ({"l_elbow_flexion": 90}, {"elbow_flex_l": 90}),
    ({"spine1_flexion": 10, "spine2_flexion": 10, "spine3_flexion": 10},
     {"lumbar_extension": -30}),
    # OpenSim's arm hangs at zero; ours is out to the side (T-pose)
    ({"l_shoulder_abduction": -90, "r_shoulder_abduction": -90},
     {"arm_flex_l": 0, "arm_add_l": 0, "arm_rot_l": 0, "arm_flex_r": 0, "arm_add_r": 0}),
    ({}, {"arm_add_l": -90, "arm_add_r": -90, "pelvis_tilt": 0, "pelvis_list": 0}),
])
def test_mot_single_plane_motions_have_opensim_names_and_signs(tmp_path, angles, expected):
    skel = Skeleton.from_height(1.75)
    T = np.eye(4)[None]
    write_mot(tmp_path / "x.mot", skel, np.zeros(1), T, _single(skel, **angles))
    mot = read_mot(tmp_path / "x.mot")
    assert mot.in_degrees
    for name, deg in expected.items():
        assert mot.column(name)[0] == pytest.approx(deg, abs=1e-6), name
    others = [n for n in MAPPED if n not in expected and not n.startswith("pelvis")
              and not n.startswith("arm")]
    assert np.allclose([mot.column(n)[0] for n in others], 0.0, atol=1e-6)


def test_mot_angles_rebuild_each_joints_rotation(poses, tmp_path):
    """Exact for OpenSim's joints: the mapped angles, composed Z-X-Y in OpenSim's axes, give
    back our relative rotations; the pelvis is in the TRC's ground."""
    write_mot(tmp_path / "x.mot", poses.skeleton, poses.t_s, poses.T_world_pelvis, poses.q)
    mot = read_mot(tmp_path / "x.mot")
    R = _fk(poses).R_world_joint
    j = poses.skeleton.joint_index
    A = A_OPENSIM_OURS

    def rotation(prefix: tuple[str, str, str], sign=(1, 1, 1)) -> np.ndarray:
        angles = np.stack([mot.column(n) * s for n, s in zip(prefix, sign, strict=True)], -1)
        return euler_to_matrix(np.radians(angles), "ZXY")

    rel = np.swapaxes(R[:, 0], -1, -2) @ R[:, j("r_hip")]
    np.testing.assert_allclose(rotation(("hip_flexion_r", "hip_adduction_r", "hip_rotation_r")),
                               A @ rel @ A.T, atol=1e-6)
    rel = np.swapaxes(R[:, 0], -1, -2) @ R[:, j("l_hip")]
    np.testing.assert_allclose(rotation(("hip_flexion_l", "hip_adduction_l", "hip_rotation_l"),
                                        (1, -1, -1)), A @ rel @ A.T, atol=1e-6)
    rel = np.swapaxes(R[:, 0], -1, -2) @ R[:, j("spine3")]
    np.testing.assert_allclose(rotation(("lumbar_extension", "lumbar_bending",
                                         "lumbar_rotation")), A @ rel @ A.T, atol=1e-6)
    pelvis = M_OURS_BVH.T @ R[:, 0] @ A.T
    np.testing.assert_allclose(rotation(("pelvis_tilt", "pelvis_list", "pelvis_rotation")),
                               pelvis, atol=1e-6)
    p = np.stack([mot.column(f"pelvis_t{a}") for a in "xyz"], -1)
    np.testing.assert_allclose(M_OURS_BVH @ p.T, poses.T_world_pelvis[:, :3, 3].T, atol=1e-6)
    np.testing.assert_allclose(mot.column("knee_angle_l"),
                               np.degrees(poses.q[:, poses.skeleton.dof_index("l_knee_flexion")]),
                               atol=1e-6)
    # what does not map keeps our name
    assert "l_wrist_flexion" in mot.names and "l_toe_extension" in mot.names


def test_read_mot_refuses_bad_files(tmp_path):
    path = tmp_path / "bad.mot"
    path.write_text("version=1\nnRows=2\ntime\ta\n0\t1\n")
    with pytest.raises(FgposerError, match="endheader"):
        read_mot(path)
    path.write_text("nRows=3\nendheader\ntime\ta\n0\t1\n1\t2\n")
    with pytest.raises(FgposerError, match="nRows=3 but 2 rows"):
        read_mot(path)
    path.write_text("endheader\ntime\ta\n0\tx\n")
    with pytest.raises(FgposerError, match=":3: expected numbers"):
        read_mot(path)


# ------------------------------------------------------------------------------ STO


def test_sto_reads_back_to_the_bone_orientations(poses, tmp_path):
    path = export(poses, "sto", tmp_path / "x_orientations.sto")
    table = read_orientations_sto(path)
    assert set(table) == {f"{body}_imu" for body in OPENSIM_BODIES.values()}
    R = _fk(poses).R_world_joint
    for joint, body in OPENSIM_BODIES.items():
        samples = table[f"{body}_imu"]
        np.testing.assert_allclose(samples.t_s, poses.t_s, atol=1e-6)
        np.testing.assert_allclose(quat_wxyz_to_matrix(samples.quat_wxyz),
                                   R[:, poses.skeleton.joint_index(joint)], atol=1e-7)
    assert path.read_text().splitlines()[:5] == [
        "DataRate=60.000000", "DataType=Quaternion", "version=3", "OpenSimVersion=4.2",
        "endheader"]


# ------------------------------------------------------------------------------ runs


def test_parse_formats():
    assert parse_formats("bvh, TRC,bvh") == ("bvh", "trc")
    for bad in ("", ",", "bvh,fbx"):
        with pytest.raises(FgposerError, match="--export"):
            parse_formats(bad)


def test_a_run_folder_from_before_exports_is_refused(tmp_path):
    np.savez(tmp_path / "poses.npz", t_s=np.zeros(2), T_world_pelvis_online=np.zeros((2, 4, 4)))
    with pytest.raises(FgposerError, match="no skeleton_offsets.*run it again"):
        load_run(tmp_path)
    with pytest.raises(FgposerError, match="smoothed"):
        load_run(tmp_path, smoothed=True)
    with pytest.raises(FgposerError, match="expected an fgposer run folder"):
        load_run(tmp_path / "nothing")


def _fgposer(*args, cwd):
    return fgposer_in_process(*args, cwd=cwd)


def test_run_exports_and_export_command_agree(tmp_path):
    """simulate -> run --export -> export: the files of both are the same poses, and user
    mistakes are one line and exit code 2."""
    # 6 s, the shortest walk: the test is about the files, not the estimate
    assert _fgposer("simulate", "--duration", "6", "-o", "sim", cwd=tmp_path).returncode == 0
    done = _fgposer("run", "sim", "-o", "run", "--export", "bvh,mot", "--no-rrd", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    run = tmp_path / "run"
    for name in ("poses_online.bvh", "poses_smoothed.bvh", "poses_online.mot",
                 "poses_smoothed.mot"):
        assert (run / name).is_file(), name
    done = _fgposer("export", "run", "--format", "bvh", "--smoothed", "-o", "s.bvh",
                    cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    a, b = read_bvh(run / "poses_smoothed.bvh"), read_bvh(tmp_path / "s.bvh")
    np.testing.assert_allclose(a.forward()[1], b.forward()[1], atol=1e-9)
    poses = load_run(run, smoothed=True)
    idx = [a.joint_names.index(n) for n in poses.skeleton.joint_names]
    np.testing.assert_allclose(a.forward()[1][:, idx], _fk(poses).p_world_joint, atol=1e-4)
    # the smoothed file and the npz's smoothed joint positions agree
    with np.load(run / "poses.npz") as npz:
        np.testing.assert_allclose(npz["joint_positions_world_smoothed"],
                                   _fk(poses).p_world_joint, atol=1e-9)
    for args, message in ((("export", "run", "--format", "bvh", "-o", "nodir/x.bvh"),
                           "no folder"),
                          (("export", "sim", "--format", "trc"), "expected an fgposer run"),
                          (("run", "sim", "-o", "run2", "--export", "fbx"), "--export")):
        done = _fgposer(*args, cwd=tmp_path)
        assert done.returncode == 2, (args, done.stderr)
        assert message in done.stderr and "Traceback" not in done.stderr
        assert len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run2").exists()
