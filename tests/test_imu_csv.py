"""Generic IMU CSVs with a column-mapping TOML: every option round-trips, the TOML is strict."""

import numpy as np
import pytest
from write_dot import (
    GRAVITY_M_S2,
    random_quaternions,
    rotation_matrices,
    write_csv_columns,
    write_imu_csv,
)

from fgposer.io.imu_csv import (
    CsvColumns,
    load_csv_columns,
    read_imu_csv,
    read_imu_csv_folder,
)
from fgposer.io.imu_files import ImuFileError

RATE_HZ = 100.0
T0_S = 12.5

OPTIONS = {
    "default": {},
    "xyzw": dict(quat_columns=("qx", "qy", "qz", "qw"), order="xyzw"),
    "world_to_sensor": dict(maps="world_to_sensor"),
    "ms": dict(time_unit="ms", time_column="time_ms"),
    "us": dict(time_unit="us"),
    "ns": dict(time_unit="ns"),
    "us_counter_wrapping": dict(time_unit="us", time_wraps_at=2**32),
    "g": dict(acc_unit="g"),
    "sensor_gravity_removed": dict(gravity="removed"),
    "world_gravity_included": dict(acc_frame="world"),
    "world_gravity_removed": dict(acc_frame="world", gravity="removed"),
    "g_world_removed_xyzw_ms": dict(acc_unit="g", acc_frame="world", gravity="removed",
                                    quat_columns=("x", "y", "z", "w"), order="xyzw",
                                    time_unit="ms"),
    "semicolon": dict(delimiter=";"),
    "tab": dict(delimiter="\t"),
}


def motion(seed: int, n: int = 150):
    rng = np.random.default_rng(seed)
    t_s = T0_S + np.arange(n) / RATE_HZ
    acc = rng.normal(scale=3.0, size=(n, 3)) + [0.0, 0.0, GRAVITY_M_S2]
    return t_s, random_quaternions(rng, n), acc


def same_rotation(q_read, q_true, tol=1e-5):
    err = np.minimum(np.linalg.norm(q_read - q_true, axis=1),
                     np.linalg.norm(q_read + q_true, axis=1))
    assert err.max() < tol, err.max()


def write_pair(folder, name, t_s, q, acc, **options):
    csv = write_imu_csv(folder / f"{name}.csv", t_s, q, acc, **options)
    toml = write_csv_columns(folder / "columns.toml", **options)
    return csv, toml


@pytest.mark.parametrize("name", OPTIONS)
def test_round_trip(tmp_path, name):
    t_s, q, acc = motion(0)
    if name == "us_counter_wrapping":
        t_s = t_s + (2**32 * 1e-6 - T0_S - 0.5)  # the counter wraps 0.5 s in
    csv, toml = write_pair(tmp_path, "thigh_l", t_s, q, acc, **OPTIONS[name])
    s = read_imu_csv(csv, load_csv_columns(toml))
    assert s.sensor_id == "thigh_l"
    np.testing.assert_allclose(s.t_s, t_s, atol=1e-6, rtol=0)
    same_rotation(s.quat_wxyz, q)
    np.testing.assert_allclose(s.acc_m_s2, acc, atol=1e-4)
    assert s.rate_hz == pytest.approx(RATE_HZ, rel=1e-6)
    assert s.dropped_samples == 0
    if name == "us_counter_wrapping":
        raw = [int(line.split(",")[0]) for line in csv.read_text().splitlines()[1:]]
        assert np.any(np.diff(raw) < 0)  # the file did wrap
        assert s.clock_wrap_s == pytest.approx(2**32 * 1e-6)
    else:
        assert s.clock_wrap_s is None


@pytest.mark.parametrize("frame", ["sensor", "world"])
@pytest.mark.parametrize("gravity", ["included", "removed"])
@pytest.mark.parametrize("unit", ["m/s^2", "g"])
def test_at_rest_reads_g_up(tmp_path, frame, gravity, unit):
    rng = np.random.default_rng(1)
    q = np.vstack([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], random_quaternions(rng, 4)])
    f = np.einsum("nji,j->ni", rotation_matrices(q), [0.0, 0.0, GRAVITY_M_S2])
    options = dict(acc_frame=frame, gravity=gravity, acc_unit=unit)
    csv, toml = write_pair(tmp_path, "s", np.arange(6) / RATE_HZ, q, f, **options)
    text = csv.read_text()
    s = read_imu_csv(csv, load_csv_columns(toml))
    np.testing.assert_allclose(s.acc_m_s2[0], [0, 0, 9.81], atol=1e-5)  # level
    np.testing.assert_allclose(s.acc_m_s2[1], [0, 0, -9.81], atol=1e-5)  # upside down
    world = np.einsum("nij,nj->ni", rotation_matrices(s.quat_wxyz), s.acc_m_s2)
    np.testing.assert_allclose(world, np.tile([0, 0, 9.81], (6, 1)), atol=1e-4)
    if gravity == "removed":  # the file holds ~0 at rest: the reader added gravity back
        a = np.array([line.split(",")[-3:] for line in text.splitlines()[1:]], dtype=float)
        assert np.abs(a).max() < 1e-5


def test_no_acceleration(tmp_path):
    t_s, q, acc = motion(2)
    csv, toml = write_pair(tmp_path, "s", t_s, q, acc, acc_columns=None)
    s = read_imu_csv(csv, load_csv_columns(toml))
    assert s.acc_m_s2 is None
    assert any("no [acceleration]" in note for note in s.notes)


def test_delimiter_detected_and_preamble_skipped(tmp_path):
    t_s, q, acc = motion(3)
    csv = write_imu_csv(tmp_path / "s.csv", t_s, q, acc, delimiter=";",
                        preamble=["# FooSensor logger v2", "# device: 7"])
    s = read_imu_csv(csv, load_csv_columns(write_csv_columns(tmp_path / "c.toml")))
    np.testing.assert_allclose(s.t_s, t_s, atol=1e-9)
    np.testing.assert_allclose(s.acc_m_s2, acc, atol=1e-5)


def test_gaps_counted_not_filled(tmp_path):
    t_s, q, acc = motion(4, n=300)
    keep = np.setdiff1d(np.arange(300), np.r_[20:23, 200])  # 4 missing in 2 gaps
    csv, toml = write_pair(tmp_path, "s", t_s[keep], q[keep], acc[keep])
    s = read_imu_csv(csv, load_csv_columns(toml))
    assert s.dropped_samples == 4
    assert len(s.t_s) == len(keep)
    np.testing.assert_allclose(s.t_s, t_s[keep], atol=1e-9)
    assert s.rate_hz == pytest.approx(RATE_HZ)


def test_renormalises_within_tolerance_refuses_beyond(tmp_path):
    t_s, q, acc = motion(5, n=20)
    q_off = q.copy()
    q_off[2] *= 0.995
    csv, toml = write_pair(tmp_path, "s", t_s, q_off, acc)
    s = read_imu_csv(csv, load_csv_columns(toml))
    same_rotation(s.quat_wxyz, q)
    np.testing.assert_allclose(np.linalg.norm(s.quat_wxyz, axis=1), 1.0, atol=1e-12)
    assert "renormalised 1 quaternions" in s.notes
    q_off[2] *= 0.95
    csv, toml = write_pair(tmp_path, "s", t_s, q_off, acc)
    with pytest.raises(ImuFileError, match=r"s\.csv: line 4: qw, qx, qy, qz: expected a unit "
                                           r"quaternion, its norm is 0\.94"):
        read_imu_csv(csv, load_csv_columns(toml))


def test_bad_cell_names_line_and_column(tmp_path):
    t_s, q, acc = motion(6, n=10)
    csv, toml = write_pair(tmp_path, "s", t_s, q, acc)
    lines = csv.read_text().splitlines()
    cells = lines[7].split(",")
    cells[-2] = "--"  # ay
    lines[7] = ",".join(cells)
    csv.write_text("\n".join(lines))
    with pytest.raises(ImuFileError, match=r"s\.csv: line 8, column 'ay': expected a number, "
                                           r"got '--'"):
        read_imu_csv(csv, load_csv_columns(toml))


def test_missing_column_lists_the_header(tmp_path):
    t_s, q, acc = motion(7, n=10)
    csv = write_imu_csv(tmp_path / "s.csv", t_s, q, acc)
    toml = write_csv_columns(tmp_path / "c.toml", acc_columns=("ax", "ay", "acc_z"))
    with pytest.raises(ImuFileError, match=r"s\.csv: no column 'acc_z'; the header has: "
                                           r"timestamp, qw, qx, qy, qz, temp_c, ax, ay, az"):
        read_imu_csv(csv, load_csv_columns(toml))


def test_time_not_increasing(tmp_path):
    t_s, q, acc = motion(8, n=10)
    t_s[6] = t_s[4]
    csv, toml = write_pair(tmp_path, "s", t_s, q, acc)
    with pytest.raises(ImuFileError, match=r"column 'timestamp': time does not increase "
                                           r"between lines 7 and 8"):
        read_imu_csv(csv, load_csv_columns(toml))


VALID = """\
[time]
column = "t"
unit = "ms"
[orientation]
columns = ["qw", "qx", "qy", "qz"]
order = "wxyz"
[acceleration]
columns = ["ax", "ay", "az"]
unit = "g"
frame = "world"
gravity = "removed"
[sensor]
id_regex = "^([^_]+)"
"""


def test_load_valid(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(VALID)
    assert load_csv_columns(path) == CsvColumns(
        time_column="t", time_unit="ms", quat_columns=("qw", "qx", "qy", "qz"),
        quat_order="wxyz", acc_columns=("ax", "ay", "az"), acc_unit="g", acc_frame="world",
        acc_gravity="removed", id_regex="^([^_]+)", source=path)


@pytest.mark.parametrize("old, new, message", [
    ('[time]\n', 'colour = "red"\n[time]\n',
     r"c\.toml: unknown key 'colour'; expected 'time', 'orientation'"),
    ('unit = "ms"\n', 'unit = "ms"\noffset = 3\n',
     r"c\.toml: \[time\]: unknown key 'offset'; expected 'column', 'unit', 'wraps_at'"),
    ('gravity = "removed"\n', 'gravity = "removed"\nscale = 2.0\n',
     r"\[acceleration\]: unknown key 'scale'"),
    ('unit = "ms"', 'unit = "msec"',
     r"c\.toml: \[time\] unit: expected one of 's', 'ms', 'us', 'ns', got 'msec'"),
    ('unit = "g"', 'unit = "m/s2"',
     r"\[acceleration\] unit: expected one of 'm/s\^2', 'g', got 'm/s2'"),
    ('frame = "world"', 'frame = "earth"',
     r"\[acceleration\] frame: expected one of 'sensor', 'world', got 'earth'"),
    ('order = "wxyz"', 'order = 1',
     r"\[orientation\] order: expected one of 'wxyz', 'xyzw', got 1"),
    ('columns = ["qw", "qx", "qy", "qz"]', 'columns = ["qw", "qx", "qy"]',
     r"\[orientation\] columns: expected a list of 4 column names, got \['qw', 'qx', 'qy'\]"),
    ('columns = ["ax", "ay", "az"]', 'columns = "ax, ay, az"',
     r"\[acceleration\] columns: expected a list of 3 column names"),
    ('columns = ["ax", "ay", "az"]', 'columns = ["ax", "ax", "az"]',
     r"expected 3 different column names"),
    ('column = "t"', 'column = 3', r"\[time\] column: expected a non-empty string, got 3"),
    ('unit = "ms"\n', 'unit = "ms"\nwraps_at = -5\n',
     r"\[time\] wraps_at: expected a positive integer"),
    ('order = "wxyz"\n', '', r"\[orientation\]: missing key 'order'"),
    ('gravity = "removed"\n', '', r"\[acceleration\]: missing key 'gravity'"),
    ('id_regex = "^([^_]+)"', 'id_regex = "(["', r"\[sensor\] id_regex: expected a regular"),
    ('[time]\ncolumn = "t"\nunit = "ms"\n', 'time = 3\n',
     r"c\.toml: time: expected a table \[time\], got 3"),
    ('[time]\n', 'delimiter = "|"\n[time]\n',
     r"c\.toml: delimiter: expected one of ',', ';', '\\t', got '\|'"),
    ('column = "t"', 'column = "t', r"c\.toml: invalid TOML"),
])
def test_toml_errors(tmp_path, old, new, message):
    assert old in VALID
    path = tmp_path / "c.toml"
    path.write_text(VALID.replace(old, new, 1))
    with pytest.raises(ImuFileError, match=message):
        load_csv_columns(path)


def test_toml_missing_table_and_file(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(VALID.split("[orientation]")[0])
    with pytest.raises(ImuFileError, match=r"c\.toml: missing key 'orientation'"):
        load_csv_columns(path)
    with pytest.raises(ImuFileError, match=r"nope\.toml: file not found"):
        load_csv_columns(tmp_path / "nope.toml")


def test_csv_columns_checks_its_values():
    with pytest.raises(ValueError, match=r"CsvColumns\.time_unit: expected one of .* got 'min'"):
        CsvColumns(time_column="t", time_unit="min", quat_columns=("a", "b", "c", "d"),
                   quat_order="wxyz")


def test_folder(tmp_path):
    t_s, q, acc = motion(9, n=20)
    options = dict(id_regex="^([^_]+)_")
    write_imu_csv(tmp_path / "pelvis_2024-05-01.csv", t_s, q, acc)
    write_imu_csv(tmp_path / "thighL_2024-05-01.csv", t_s, q, acc)
    write_csv_columns(tmp_path / "columns.toml", **options)
    sensors = read_imu_csv_folder(tmp_path)
    assert sorted(sensors) == ["pelvis", "thighL"]
    np.testing.assert_allclose(sensors["pelvis"].acc_m_s2, acc, atol=1e-5)

    write_imu_csv(tmp_path / "pelvis_2024-05-02.csv", t_s, q, acc)
    with pytest.raises(ImuFileError, match=r"pelvis_2024-05-01\.csv and pelvis_2024-05-02\.csv "
                                           r"both give sensor id 'pelvis'"):
        read_imu_csv_folder(tmp_path)

    write_imu_csv(tmp_path / "nounderscore.csv", t_s, q, acc)
    other = write_csv_columns(tmp_path / "elsewhere.toml", **options)
    with pytest.raises(ImuFileError, match=r"nounderscore\.csv: the file stem 'nounderscore' "
                                           r"does not give a sensor id through id_regex"):
        read_imu_csv_folder(tmp_path, other)


def test_folder_errors(tmp_path):
    with pytest.raises(ImuFileError, match=r"columns\.toml: file not found"):
        read_imu_csv_folder(tmp_path)
    write_csv_columns(tmp_path / "columns.toml")
    with pytest.raises(ImuFileError, match=r"no \*\.csv files"):
        read_imu_csv_folder(tmp_path)
    with pytest.raises(ImuFileError, match="not a folder"):
        read_imu_csv_folder(tmp_path / "columns.toml")
