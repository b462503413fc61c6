"""OpenSense readers: the IMU mapping XML (written, malformed, APDM, the real one), OpenSim
frame names -> fgposer segments, and orientation .sto tables."""

import re

import numpy as np
import pytest
from conftest import SHARED_DATA
from write_xsens import (
    quat_to_matrix,
    random_quaternions,
    same_up_to_sign,
    write_imu_mappings_xml,
    write_orientations_sto,
)

from fgposer.body.segments import canonical_segment
from fgposer.geometry import matrix_to_quat_wxyz
from fgposer.io.imu_files import ImuFileError
from fgposer.io.opensense import (
    ImuMappings,
    opensim_segment,
    read_imu_mappings,
    read_orientations_sto,
)
from fgposer.io.xsens import read_xsens_folder

OPENSENSE = SHARED_DATA / "opensense"
STO_FIRST_LINE = 7  # DataRate, DataType, version, OpenSimVersion, endheader, column names


def _rot_x(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


# --------------------------------------------------------------------------- mapping XML


def test_mappings_round_trip(tmp_path):
    sensors = {"00B42268": "torso_imu", "00B4227C": "femur_r_imu", "00B421E6": "calcn_l_imu"}
    path = write_imu_mappings_xml(tmp_path / "map.xml", "MT_012005D6_009-001", sensors)
    assert 'name="_00B42268"' in path.read_text()  # OpenSim's underscore, as in the real file
    assert read_imu_mappings(path) == ImuMappings("MT_012005D6_009-001", sensors)
    no_prefix = write_imu_mappings_xml(tmp_path / "bare.xml", None, sensors)
    assert read_imu_mappings(no_prefix).trial_prefix is None


def test_apdm_mappings_keep_names(tmp_path):
    """APDM's settings have the same sensor list, no prefix, and names are CSV labels."""
    sensors = {"Lumbar": "pelvis_imu", "_Right Ankle": "tibia_r_imu"}
    path = write_imu_mappings_xml(tmp_path / "apdm.xml", None, sensors,
                                  settings="APDMDataReaderSettings")
    assert read_imu_mappings(path) == ImuMappings(None, sensors)


@pytest.mark.parametrize("body, message", [
    ("<OpenSimDocument><XsensDataReaderSettings>", r"not well-formed XML"),
    ("<OpenSimDocument><Model/></OpenSimDocument>",
     r"no <XsensDataReaderSettings> or <APDMDataReaderSettings> element under "
     r"<OpenSimDocument>"),
    ("<OpenSimDocument><XsensDataReaderSettings/></OpenSimDocument>",
     r"<XsensDataReaderSettings> has no <ExperimentalSensors>"),
    ("<XsensDataReaderSettings><ExperimentalSensors/></XsensDataReaderSettings>",
     r"<ExperimentalSensors> lists no <ExperimentalSensor>"),
    ("<XsensDataReaderSettings><ExperimentalSensors><ExperimentalSensor>"
     "<name_in_model>x</name_in_model></ExperimentalSensor></ExperimentalSensors>"
     "</XsensDataReaderSettings>", r"<ExperimentalSensor> number 1 has no name attribute"),
    ("<XsensDataReaderSettings><ExperimentalSensors><ExperimentalSensor name=\"_00B1\"/>"
     "</ExperimentalSensors></XsensDataReaderSettings>",
     r"<ExperimentalSensor name=\"_00B1\"> has no <name_in_model>"),
    ("<XsensDataReaderSettings><ExperimentalSensors>"
     "<ExperimentalSensor name=\"_A\"><name_in_model>pelvis_imu</name_in_model>"
     "</ExperimentalSensor><ExperimentalSensor name=\"_B\"><name_in_model>pelvis_imu"
     "</name_in_model></ExperimentalSensor></ExperimentalSensors></XsensDataReaderSettings>",
     r"<name_in_model>pelvis_imu</name_in_model> is given to both '_A' and '_B'"),
    ("<XsensDataReaderSettings><ExperimentalSensors>"
     "<ExperimentalSensor name=\"_A\"><name_in_model>pelvis_imu</name_in_model>"
     "</ExperimentalSensor><ExperimentalSensor name=\"_A\"><name_in_model>torso_imu"
     "</name_in_model></ExperimentalSensor></ExperimentalSensors></XsensDataReaderSettings>",
     r"sensor '_A' is listed twice"),
])
def test_bad_mappings_refused(tmp_path, body, message):
    path = tmp_path / "bad.xml"
    path.write_text(body)
    with pytest.raises(ImuFileError, match=r"bad\.xml: " + message):
        read_imu_mappings(path)


def test_real_mappings_match_the_files():
    path = OPENSENSE / "myIMUMappings.xml"
    if not path.is_file():
        pytest.skip(f"OpenSense example data not found at {path} (../shared/data beside the "
                    f"repository); this test needs it")
    mappings = read_imu_mappings(path)
    assert mappings.trial_prefix == "MT_012005D6_009-001"
    assert {k: opensim_segment(v) for k, v in mappings.sensors.items()} == {
        "00B42268": "torso", "00B42279": "pelvis", "00B4227C": "r_thigh",
        "00B421EE": "l_thigh", "00B4227D": "r_shank", "00B421ED": "l_shank",
        "00B421EF": "r_foot", "00B421E6": "l_foot",
    }
    files = read_xsens_folder(OPENSENSE / "IMUData", mappings.trial_prefix)
    assert set(files) == set(mappings.sensors)


# --------------------------------------------------------------------------- frame names


@pytest.mark.parametrize("name, segment", [
    ("pelvis_imu", "pelvis"), ("torso_imu", "torso"), ("torso", "torso"), ("head", "head"),
    ("femur_r_imu", "r_thigh"), ("femur_l", "l_thigh"), ("tibia_r_imu", "r_shank"),
    ("tibia_l_imu", "l_shank"), ("calcn_r_imu", "r_foot"), ("talus_l", "l_foot"),
    ("toes_r", "r_toes"), ("humerus_l_imu", "l_upper_arm"), ("radius_r_imu", "r_forearm"),
    ("ulna_l", "l_forearm"), ("hand_r_imu", "r_hand"),
    ("r_thigh", "r_thigh"), ("spine3_imu", "spine3"), ("l_knee", "l_knee"),
])
def test_opensim_segment(name, segment):
    assert opensim_segment(name) == segment
    canonical_segment(segment)  # raises if fgposer does not know it


@pytest.mark.parametrize("name", ["patella_r", "femur_x_imu", "imu", "Pelvis"])
def test_unknown_opensim_name(name):
    with pytest.raises(ValueError, match=rf"unknown OpenSim body or frame {name!r}; "
                                         r"expected one of pelvis, torso, .*femur_r"):
        opensim_segment(name)


# --------------------------------------------------------------------------- .sto tables


def _table(seed: int, n: int = 25):
    rng = np.random.default_rng(seed)
    t = 7.25 + np.arange(n) / 100.0
    return t, {"pelvis_imu": random_quaternions(rng, n),
               "femur_r_imu": random_quaternions(rng, n)}


def _edit_sto_cell(path, line: int, column: str, value: str) -> None:
    lines = path.read_text().split("\n")
    col = lines[STO_FIRST_LINE - 2].split("\t").index(column)
    cells = lines[line - 1].split("\t")
    cells[col] = value
    lines[line - 1] = "\t".join(cells)
    path.write_text("\n".join(lines))


def test_sto_round_trip(tmp_path):
    t, columns = _table(0)
    path = write_orientations_sto(tmp_path / "walk_orientations.sto", t, columns)
    sensors = read_orientations_sto(path)
    assert list(sensors) == ["pelvis_imu", "femur_r_imu"]
    for name, q in columns.items():
        s = sensors[name]
        assert s.sensor_id == name and s.acc_m_s2 is None and s.rate_hz == 100.0
        np.testing.assert_array_equal(s.t_s, t)  # not shifted to 0
        assert same_up_to_sign(s.quat_wxyz, q) < 1e-12
        assert "no accelerometer in a .sto: acc_m_s2 is None" in s.notes
        assert s.dropped_samples == 0 and s.clock_wrap_s is None


def test_sto_rate_from_median_period_without_data_rate(tmp_path):
    t, columns = _table(1)
    t = np.delete(t, 5)  # one lost row does not move the median
    columns = {k: np.delete(q, 5, axis=0) for k, q in columns.items()}
    path = write_orientations_sto(tmp_path / "norate.sto", t, columns, data_rate_hz=None)
    assert "DataRate" not in path.read_text()
    assert read_orientations_sto(path)["pelvis_imu"].rate_hz == pytest.approx(100.0)


def test_sto_y_up_world_rotated_to_z_up(tmp_path):
    """A table saved after OpenSense's sensor_to_opensim_rotations (-90° about x: z-up ->
    Y-up) comes back to z up with R_zup_file = +90° about x."""
    t, columns = _table(2)
    q = columns["pelvis_imu"]
    R_yup_sensor = _rot_x(-np.pi / 2) @ quat_to_matrix(q)
    assert np.allclose(_rot_x(-np.pi / 2) @ [0, 0, 1], [0, 1, 0])
    path = write_orientations_sto(tmp_path / "yup.sto", t,
                                  {"pelvis_imu": matrix_to_quat_wxyz(R_yup_sensor)})
    s = read_orientations_sto(path, R_zup_file=_rot_x(np.pi / 2))["pelvis_imu"]
    assert same_up_to_sign(s.quat_wxyz, q) < 1e-12
    assert "orientations left-multiplied by R_zup_file" in s.notes
    unrotated = read_orientations_sto(path)["pelvis_imu"]
    assert same_up_to_sign(unrotated.quat_wxyz, q) > 0.1
    with pytest.raises(ValueError, match=r"R_zup_file: expected a rotation matrix"):
        read_orientations_sto(path, R_zup_file=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match=r"R_zup_file: expected a finite \(3, 3\)"):
        read_orientations_sto(path, R_zup_file=np.eye(4))


def test_sto_data_type_vec3_refused(tmp_path):
    t, columns = _table(3)
    path = write_orientations_sto(tmp_path / "acc.sto", t, columns, data_type="Vec3")
    with pytest.raises(ImuFileError, match=r"acc\.sto: DataType=Vec3; expected "
                                           r"DataType=Quaternion"):
        read_orientations_sto(path)


def test_sto_time_must_increase(tmp_path):
    t, columns = _table(4)
    t[8] = t[7]
    path = write_orientations_sto(tmp_path / "stall.sto", t, columns)
    with pytest.raises(ImuFileError, match=rf"stall\.sto: column 'time': time does not "
                                           rf"increase between lines {STO_FIRST_LINE + 7} "
                                           rf"and {STO_FIRST_LINE + 8}"):
        read_orientations_sto(path)


@pytest.mark.parametrize("cell", ["0.5,0.5,0.5", "0.5,0.5,x,0.5", ""])
def test_sto_bad_quaternion_cell(tmp_path, cell):
    t, columns = _table(5)
    path = write_orientations_sto(tmp_path / "cell.sto", t, columns)
    _edit_sto_cell(path, STO_FIRST_LINE + 3, "femur_r_imu", cell)
    with pytest.raises(ImuFileError, match=rf"line {STO_FIRST_LINE + 3}, column "
                                           rf"'femur_r_imu': expected a quaternion 'w,x,y,z', "
                                           rf"got {re.escape(repr(cell))}"):
        read_orientations_sto(path)


def _cell(quat_wxyz: np.ndarray) -> str:
    return ",".join(str(float(v)) for v in quat_wxyz)


def test_sto_renormalises_within_tolerance_only(tmp_path):
    t, columns = _table(6)
    q = columns["pelvis_imu"]
    path = write_orientations_sto(tmp_path / "norm.sto", t, columns)
    _edit_sto_cell(path, STO_FIRST_LINE + 2, "pelvis_imu", _cell(q[2] * 1.004))
    s = read_orientations_sto(path)["pelvis_imu"]
    assert same_up_to_sign(s.quat_wxyz, q) < 1e-12 and "renormalised 1 quaternions" in s.notes
    _edit_sto_cell(path, STO_FIRST_LINE + 2, "pelvis_imu", _cell(q[2] * 1.1))
    with pytest.raises(ImuFileError, match=rf"line {STO_FIRST_LINE + 2}: column 'pelvis_imu': "
                                           r"expected a unit quaternion, its norm is 1\.1000"):
        read_orientations_sto(path)


def test_sto_without_endheader_refused(tmp_path):
    t, columns = _table(7)
    path = write_orientations_sto(tmp_path / "noend.sto", t, columns)
    path.write_text(path.read_text().replace("endheader\n", ""))
    with pytest.raises(ImuFileError, match=r"noend\.sto: no 'endheader' line"):
        read_orientations_sto(path)
