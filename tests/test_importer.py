"""fgposer import: sources, mappings, segments, one clock, and the command's bad-input paths
(the end-to-end proof against the truth is tests/test_import_roundtrip.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from write_xsens import write_imu_mappings_xml, write_orientations_sto, write_xsens_txt

from fgposer.cli import main
from fgposer.geometry import matrix_to_quat_wxyz, rotation_z
from fgposer.io.importer import (
    ImportFilesError,
    SegmentMapping,
    assign_segments,
    common_clock,
    import_recording,
    parse_imu_source,
    parse_keypoint_source,
    read_segment_mapping,
)
from fgposer.io.imu_files import SensorSamples
from fgposer.recording import load_recording

RATE_HZ = 100.0


def _samples(sensor_id: str, t_s: np.ndarray, wrap: float | None = None,
             path: str = "x.txt") -> SensorSamples:
    n = len(t_s)
    return SensorSamples(sensor_id=sensor_id, path=Path(path), t_s=t_s,
                         quat_wxyz=np.tile([1.0, 0, 0, 0], (n, 1)), acc_m_s2=None,
                         rate_hz=RATE_HZ, clock_wrap_s=wrap)


def _xsens_folder(tmp_path: Path, ids: dict[str, int], n: int = 300) -> Path:
    """One still Xsens export per device id, starting at the given packet counter."""
    folder = tmp_path / "xsens"
    folder.mkdir()
    t = np.arange(n) / RATE_HZ
    R = rotation_z(np.deg2rad(30.0))
    quat = np.tile(matrix_to_quat_wxyz(R), (n, 1))
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    for sensor_id, first in ids.items():
        write_xsens_txt(folder / f"MT_trial-001_{sensor_id}.txt", t, quat, acc, RATE_HZ,
                        first_packet=first)
    return folder


# --------------------------------------------------------------------------- sources


def test_sources_parse_and_refuse_with_the_formats_named():
    assert parse_imu_source("xsens:data/IMU").format == "xsens"
    src = parse_keypoint_source("openpose:runs/json@cam_01")
    assert (src.format, src.path, src.camera) == ("openpose", Path("runs/json"), "cam_01")
    assert parse_keypoint_source("fgposer:out").camera is None
    with pytest.raises(ImportFilesError, match="xsens .*dot .*sto .*csv"):
        parse_imu_source("vicon:data")
    with pytest.raises(ImportFilesError, match="FORMAT:PATH"):
        parse_imu_source("data/IMU")
    with pytest.raises(ImportFilesError, match="openpose"):
        parse_keypoint_source("json@cam0")


# --------------------------------------------------------------------------- mappings


def test_opensense_mapping_gives_fgposer_segments(tmp_path):
    xml = write_imu_mappings_xml(tmp_path / "map.xml", "MT_trial-001",
                                 {"00B42279": "pelvis_imu", "00B4227C": "femur_r_imu",
                                  "00B421E6": "calcn_l_imu", "00B42268": "torso_imu"})
    mapping = read_segment_mapping(xml)
    assert mapping.trial_prefix == "MT_trial-001"
    assert mapping.segments == {"00B42279": "pelvis", "00B4227C": "r_thigh",
                                "00B421E6": "l_foot", "00B42268": "torso"}


def test_toml_mapping_takes_our_or_opensim_names_and_refuses_unknown(tmp_path):
    good = tmp_path / "map.toml"
    good.write_text('[imu.D422CD00]\nsegment = "pelvis"\n[imu.left_shin]\nsegment = "tibia_l"\n')
    assert read_segment_mapping(good).segments == {"D422CD00": "pelvis", "left_shin": "l_shank"}
    bad = tmp_path / "bad.toml"
    bad.write_text('[imu.D422CD00]\nsegment = "shin"\n')
    with pytest.raises(ImportFilesError, match=r"bad.toml: \[imu.D422CD00\] segment: .*'shin'"):
        read_segment_mapping(bad)
    empty = tmp_path / "empty.toml"
    empty.write_text('title = "x"\n')
    with pytest.raises(ImportFilesError, match=r"empty.toml: no \[imu.<sensor>\] tables"):
        read_segment_mapping(empty)


def test_segments_from_a_mapping_leave_out_unlisted_and_refuse_missing():
    t = np.arange(10) / RATE_HZ
    sensors = {s: _samples(s, t) for s in ("A1", "B2", "C3")}
    mapping = SegmentMapping(Path("m.toml"), {"a1": "pelvis", "_B2": "l_thigh"})
    placed, left_out = assign_segments(sensors, mapping)
    assert {k: v[0] for k, v in placed.items()} == {"pelvis": "pelvis", "l_thigh": "l_thigh"}
    assert left_out == ["C3"]
    with pytest.raises(ImportFilesError, match=r"m.toml: no file for sensor\(s\) D4"):
        assign_segments(sensors, SegmentMapping(Path("m.toml"), {"A1": "pelvis",
                                                                 "D4": "r_thigh"}))
    with pytest.raises(ImportFilesError, match="both on segment"):
        assign_segments(sensors, SegmentMapping(Path("m.toml"), {"A1": "pelvis", "B2": "pelvis"}))
    with pytest.raises(ImportFilesError, match="same bone"):  # l_foot is the l_ankle's bone
        assign_segments(sensors, SegmentMapping(Path("m.toml"), {"A1": "l_foot",
                                                                 "B2": "l_ankle"}))


def test_segments_without_a_mapping_come_from_names_or_are_refused():
    t = np.arange(10) / RATE_HZ
    named = {"pelvis_imu": _samples("pelvis_imu", t), "tibia_r_imu": _samples("tibia_r_imu", t)}
    placed, _ = assign_segments(named, None)
    assert list(placed) == ["pelvis", "r_shank"]
    with pytest.raises(ImportFilesError, match="00B42279.*pass --imu-mapping"):
        assign_segments({"00B42279": _samples("00B42279", t)}, None)


# --------------------------------------------------------------------------- one clock


def test_common_clock_keeps_offsets_and_undoes_a_wrap():
    wrap = 2**16 / RATE_HZ  # an Xsens packet counter
    t = np.arange(100) / RATE_HZ
    streams = {"a": _samples("a", 600.0 + t, wrap),  # counter 60000
               "b": _samples("b", 0.3 + t, wrap),  # counter 30: wrapped since a started
               "c": _samples("c", 600.1 + t, wrap)}
    times, zero = common_clock(streams)
    assert zero == pytest.approx(600.0)
    assert times["a"][0] == pytest.approx(0.0)
    assert times["c"][0] == pytest.approx(0.1)
    assert times["b"][0] == pytest.approx(0.3 + wrap - 600.0)
    np.testing.assert_allclose(np.diff(times["b"]), 1 / RATE_HZ)


# --------------------------------------------------------------------------- import


def test_import_xsens_folder_with_mapping(tmp_path):
    folder = _xsens_folder(tmp_path, {"00B42279": 472, "00B4227C": 473, "00B421E6": 65530})
    xml = write_imu_mappings_xml(tmp_path / "map.xml", "MT_trial-001",
                                 {"00B42279": "pelvis_imu", "00B4227C": "femur_r_imu"})
    rec, report = import_recording(tmp_path / "rec", 1.7, f"xsens:{folder}", xml,
                                   heading_axis="-z", pose="npose")
    assert list(rec.imus) == ["pelvis", "r_thigh"]
    assert report.left_out == ["00B421E6"]
    assert rec.imus["r_thigh"].t_s[0] == pytest.approx(0.01)  # one packet later
    assert rec.meta["sensor_id_pelvis"] == "00B42279"
    assert rec.meta["calibration_pose"] == "npose" and rec.meta["reference_heading_axis"] == "-z"
    loaded = load_recording(tmp_path / "rec")
    np.testing.assert_allclose(loaded.imus["pelvis"].quat_wxyz, rec.imus["pelvis"].quat_wxyz)
    assert [s["dropped"] for s in report.sensors] == [0, 0]


def test_import_sto_has_no_accelerometer(tmp_path):
    t = np.arange(200) / RATE_HZ
    q = np.tile([1.0, 0, 0, 0], (200, 1))
    sto = write_orientations_sto(tmp_path / "walk_orientations.sto", t,
                                 {"pelvis_imu": q, "femur_l_imu": q})
    rec, report = import_recording(tmp_path / "rec", 1.7, f"sto:{sto}")
    assert set(rec.imus) == {"pelvis", "l_thigh"}
    assert all(imu.acc_m_s2 is None and imu.acc_frame == "none" for imu in rec.imus.values())
    assert not any(s["accelerometer"] for s in report.sensors)
    assert load_recording(tmp_path / "rec").imus["pelvis"].acc_m_s2 is None


def test_import_cli_reports_and_refuses_bad_input_in_one_line(tmp_path, capsys):
    folder = _xsens_folder(tmp_path, {"00B42279": 0})
    mapping = tmp_path / "map.toml"
    mapping.write_text('[imu.00B42279]\nsegment = "pelvis"\n')
    out = tmp_path / "rec"
    args = ["import", "-o", str(out), "--height", "1.8", "--imu", f"xsens:{folder}",
            "--imu-mapping", str(mapping)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "pelvis" in printed and "00B42279" in printed and "100.0 Hz" in printed
    assert "--method imu-only" in printed

    def fails(argv: list[str], *needles: str) -> None:
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("fgposer import: error:"), err
        for needle in needles:
            assert needle in err, err

    fails(args, "already there", "--overwrite")
    fails(["import", "-o", str(tmp_path / "r2"), "--height", "1.8", "--imu", "vicon:x"],
          "xsens")
    fails(["import", "-o", str(tmp_path / "r2"), "--height", "1.8", "--imu",
           f"xsens:{tmp_path / 'nowhere'}"], "nowhere", "not found")
    fails(["import", "-o", str(tmp_path / "r2"), "--height", "1.8", "--imu", f"xsens:{folder}"],
          "00B42279", "--imu-mapping")
    fails(["import", "-o", str(tmp_path / "r2"), "--height", "18", "--imu", f"xsens:{folder}",
           "--imu-mapping", str(mapping)], "--height")
    fails(args[:2] + [str(tmp_path / "r2")] + args[3:] + ["--keypoints",
                                                          f"openpose:{tmp_path}@cam1"],
          "--calibration")
    fails(args[:2] + [str(tmp_path / "r2")] + args[3:] + ["--heading-axis", "forward"],
          "heading axis")
    assert not (tmp_path / "r2").exists()  # a failed import leaves nothing behind
    broken = folder / "MT_trial-001_00B42279.txt"
    text = broken.read_text().splitlines()
    text[-1] = text[-1].replace("0.", "x.", 1)
    broken.write_text("\n".join(text) + "\n")
    fails(args + ["--overwrite"], broken.name, "line")
    assert load_recording(out).imus["pelvis"].t_s.size == 300  # the old recording is kept
