"""A simulated take written out as a lab's own files, imported with ``fgposer import`` and
estimated with fixed-lag: the estimate must be as good as the direct run of the same take.

The take (a short procedural walk: T-pose hold, foot stamp, walking; 13 IMUs, one camera,
the "realistic" noise profile) is written by test-only writers (numpy and the standard library,
tests/write_*.py) as each IMU vendor's files:

- ``xsens``: Xsens MT Manager ``.txt`` exports (rotation matrices, Acc) named
  ``<trial>_<device id>.txt``, with an OpenSense ``myIMUMappings.xml`` naming OpenSim frames;
  the Awinda packet counter starts just below 2**16, so some sensors start after its wrap.
- ``dot``: Movella DOT CSV exports named by MAC address (no device tag), FreeAcc (earth
  frame, gravity removed), a TOML mapping; SampleTimeFine (µs) starts just below 2**32.
- ``sto``: an OpenSense orientation table in OpenSim's y-up ground (no accelerations).
- ``csv``: generic CSVs (``;``-delimited, a comment line, quaternions x, y, z, w of
  world -> sensor, accelerations in g, a µs clock wrapping at 2**32) with a ``columns.toml``.

and the camera as OpenPose JSON files (COCO-18) with a Pose2Sim TOML calibration. The
streams as imported are checked against the take directly (orientations, specific force,
times) so that a failure says which convention broke; then fixed-lag runs on each imported
recording, whose global MPJPE (scored against the take's truth, the camera clock being the
same) must be within 15 % of the direct run's.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest
from write_dot import write_csv_columns, write_dot_csv, write_imu_csv
from write_pose2sim import write_pose2sim_calibration
from write_xsens import (
    same_up_to_sign,
    write_imu_mappings_xml,
    write_orientations_sto,
    write_xsens_txt,
)

from fgposer.estimator.methods import load_method
from fgposer.estimator.results import metrics
from fgposer.estimator.run import Estimator
from fgposer.geometry import yaw_of
from fgposer.imu import load_sensor_layout
from fgposer.io.importer import import_recording
from fgposer.io.openpose import write_openpose_json
from fgposer.recording import ImuStream, load_recording
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk

SEED = 0
NOISE = "realistic"
DURATION_S = 11.0
# A 3 s hold (the walk's default is 2 s): the direct run takes the hold from the simulator's
# meta (event_tpose_end_s), the imported recording has none and fgposer detects the hold,
# which needs every sensor still for 1.4 s after the last one has started
TPOSE_S = 3.0
RATE_HZ = 60.0  # the noise profile's IMU and camera rate
CAMERA = "cam0"
MPJPE_RATIO = 1.15  # the acceptance criterion: within 15 % of the direct run
HEADING_TOL_DEG = 3.0  # the imported take's heading against the truth

# How the take differs from the raw simulation, so that the clocks are really exercised:
# each sensor loses its first samples (the sensors start at different times; the earliest,
# the pelvis, FIRST_SAMPLE samples in, so the importer's t = 0 is not the simulator's), and
# one sensor loses a few packets mid-take (a gap that must stay a gap).
FIRST_SAMPLE = 6
STARTS = {  # sensor -> index of its first sample in the simulated stream
    "pelvis": FIRST_SAMPLE, "head": 7, "sternum": 9, "l_upper_arm": 8, "r_upper_arm": 11,
    "l_forearm": 10, "r_forearm": 12, "l_thigh": 13, "r_thigh": 7, "l_shank": 14,
    "r_shank": 9, "l_foot": 15, "r_foot": 16,
}
GAP = ("l_forearm", 300, 303)  # samples [300, 303) of the simulated stream are lost
# The late starts cost accuracy by themselves (the camera's first frames miss sensors, and
# the root is kicked ~10 cm when the foot sensors come on: 6.5 cm global MPJPE online here
# against 4.7 cm for the untrimmed take), but the direct run has the same take. Note the
# estimator's MPJPE moves by up to ~10 % for perturbations as small as the writers' rounding
# (seeds 0-3: the formats with accelerations came out at 0.86-1.02 of the direct run).

# The layout's sensors in each format's naming.
OPENSIM_FRAMES = {
    "head": "head_imu", "sternum": "torso_imu", "pelvis": "pelvis_imu",
    "l_upper_arm": "humerus_l_imu", "r_upper_arm": "humerus_r_imu",
    "l_forearm": "radius_l_imu", "r_forearm": "radius_r_imu", "l_thigh": "femur_l_imu",
    "r_thigh": "femur_r_imu", "l_shank": "tibia_l_imu", "r_shank": "tibia_r_imu",
    "l_foot": "calcn_l_imu", "r_foot": "calcn_r_imu",
}
XSENS_TRIAL = "MT_012005D6_009-001"
XSENS_IDS = {s: f"00B422{0x60 + i:02X}" for i, s in enumerate(STARTS)}
XSENS_FIRST_PACKET = 2**16 - 8  # counter of the simulated stream's sample 0: wraps at 8
DOT_MACS = {s: f"D4:22:CD:00:{0x30 + i:02X}:{0x9A - i:02X}" for i, s in enumerate(STARTS)}
DOT_FIRST_US = 2**32 - 125_000  # SampleTimeFine of sample 0: wraps 125 ms (7.5 samples) in
CSV_FIRST_US = 2**32 - 160_000  # the CSV logger's µs clock at sample 0: wraps at 9.6 samples

# Tolerances of the direct checks: the writers print six (Xsens, DOT) or seven (CSV)
# decimals; the DOT's FreeAcc goes through R and g and back (errors ~1e-5 m/s²); the DOT's
# clock has 1 µs steps.
QUAT_TOL = 1e-5
ACC_TOL_M_S2 = 1e-3
TIME_TOL_S = 2e-6


# --------------------------------------------------------------------------- the take


def _trimmed(stream: ImuStream, start: int, gap: tuple[int, int] | None) -> ImuStream:
    keep = np.arange(len(stream.t_s)) >= start
    if gap is not None:
        keep[gap[0]:gap[1]] = False
    return ImuStream(stream.segment, stream.t_s[keep], stream.quat_wxyz[keep],
                     stream.acc_m_s2[keep])


def _score(est, take) -> dict[str, float]:
    doc = metrics(est, take)
    return {"online": doc["online"]["global_mpjpe_cm"],
            "smoothed": doc["smoothed"]["global_mpjpe_cm"]}


@pytest.fixture(scope="module")
def take():
    """The simulated take, the direct fixed-lag run on it, and what the runs are judged by."""
    walk = make_walk(WalkParams(duration_s=DURATION_S, rate_hz=RATE_HZ, tpose_s=TPOSE_S))
    sim = simulate(walk, load_sensor_layout("totalcapture13"), cameras_for_motion(walk, 1),
                   load_noise_profile(NOISE), seed=SEED)
    rec = sim.recording
    assert set(rec.imus) == set(STARTS)
    imus = {s: _trimmed(imu, STARTS[s], GAP[1:] if s == GAP[0] else None)
            for s, imu in rec.imus.items()}
    rec = replace(rec, imus=imus)
    start = time.perf_counter()
    est = Estimator(rec, load_method("fixed-lag")).run()
    return {
        "rec": rec, "sim": sim, "direct": est, "direct_mpjpe": _score(est, rec),
        "direct_s": time.perf_counter() - start,
        # the time every importer puts at t = 0: the earliest IMU sample of the take
        "imu_zero_s": min(float(imu.t_s[0]) for imu in imus.values()),
    }


@pytest.fixture(scope="module")
def camera_files(take, tmp_path_factory):
    """The OpenPose JSON folder and the Pose2Sim calibration, shared by every format."""
    rec = take["rec"]
    root = tmp_path_factory.mktemp("camera")
    track, camera = rec.keypoints[CAMERA], rec.cameras[CAMERA]
    # The simulated camera's first frame is at t = 0 on its own clock (the truth's clock), and
    # its frames lie on the 60 Hz grid: JSON frame n = t * fps is then exactly what OpenPose
    # numbers the frames of a video started at t = 0, and the importer's t = n / fps gives the
    # camera times back, so the imported estimate is scored against the take's truth as it is.
    assert track.t_s[0] == 0.0
    np.testing.assert_allclose(track.t_s * RATE_HZ, np.arange(len(track.t_s)), atol=1e-9)
    write_openpose_json(track, root / "openpose" / CAMERA, CAMERA, fps=RATE_HZ)
    calibration = write_pose2sim_calibration(root / "Calib_scene.toml", [camera])
    return {"openpose": root / "openpose" / CAMERA, "calibration": calibration}


# --------------------------------------------------------------------------- the writers


def _hamilton(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion product a b (w first) of one quaternion a (4,) and rows b (N, 4)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = np.asarray(b, dtype=float).T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw],
                    -1)


# OpenSim's y-up ground from the z-up world: -90° about x (z up -> y up), as OpenSense's
# sensor_to_opensim_rotations = (-pi/2, 0, 0) does
Q_YUP_FROM_ZUP = np.array([np.cos(np.pi / 4), -np.sin(np.pi / 4), 0.0, 0.0])


def _write_xsens(rec, root, take):
    """MT Manager exports and an OpenSense mapping; also an unmapped sensor and a file of
    another trial (which the mapping's trial_prefix must leave out)."""
    folder = root / "xsens"
    folder.mkdir()
    for sensor, imu in rec.imus.items():
        # one Awinda master: every sensor's counter is the station's, sample k of the
        # simulation having packet XSENS_FIRST_PACKET + k (mod 2**16)
        write_xsens_txt(folder / f"{XSENS_TRIAL}_{XSENS_IDS[sensor]}.txt", imu.t_s,
                        imu.quat_wxyz, imu.acc_m_s2, RATE_HZ,
                        first_packet=(XSENS_FIRST_PACKET + STARTS[sensor]) % 2**16)
    spare = rec.imus["pelvis"]
    write_xsens_txt(folder / f"{XSENS_TRIAL}_00B42299.txt", spare.t_s, spare.quat_wxyz,
                    spare.acc_m_s2, RATE_HZ, first_packet=XSENS_FIRST_PACKET + FIRST_SAMPLE)
    write_xsens_txt(folder / f"MT_012005D6_010-001_{XSENS_IDS['pelvis']}.txt", spare.t_s,
                    spare.quat_wxyz, spare.acc_m_s2, RATE_HZ, first_packet=17)
    mapping = write_imu_mappings_xml(root / "myIMUMappings.xml", XSENS_TRIAL,
                                     {XSENS_IDS[s]: OPENSIM_FRAMES[s] for s in rec.imus})
    return {"imu": f"xsens:{folder}", "mapping": mapping}, ["00B42299"]


def _write_dot(rec, root, take):
    """DOT app exports named by MAC address and a TOML mapping (fgposer and OpenSim names)."""
    folder = root / "dot"
    folder.mkdir()
    lines = []
    for i, (sensor, imu) in enumerate(rec.imus.items()):
        since_us = round((imu.t_s[0] - take["sim"].recording.imus[sensor].t_s[0]) * 1e6)
        mac = DOT_MACS[sensor]
        write_dot_csv(folder / f"{mac.replace(':', '')}_20240611_101500.csv", imu.t_s,
                      imu.quat_wxyz, imu.acc_m_s2, device_tag=None, mac_address=mac,
                      first_time_us=(DOT_FIRST_US + since_us) % 2**32,
                      first_counter=(65_500 + 37 * i) % 2**16, rate_hz=RATE_HZ,
                      acc_kind="free")
        segment = OPENSIM_FRAMES[sensor].removesuffix("_imu") if i % 3 == 0 else sensor
        lines += [f'[imu."{mac}"]', f'segment = "{segment}"', ""]
    mapping = root / "dot_mapping.toml"
    mapping.write_text("\n".join(lines), encoding="utf-8")
    return {"imu": f"dot:{folder}", "mapping": mapping}, []


def _write_sto(rec, root, take):
    """One OpenSense orientation table in OpenSim's y-up ground, columns named after OpenSim
    frames (no mapping). A table has one time column: it holds the times where every sensor
    has a sample (from the last sensor's start, without the gap's rows)."""
    common = rec.imus["pelvis"].t_s
    for imu in rec.imus.values():
        common = common[np.isin(np.round(common * RATE_HZ), np.round(imu.t_s * RATE_HZ))]
    columns = {}
    for sensor, imu in rec.imus.items():
        rows = np.isin(np.round(imu.t_s * RATE_HZ), np.round(common * RATE_HZ))
        columns[OPENSIM_FRAMES[sensor]] = _hamilton(Q_YUP_FROM_ZUP, imu.quat_wxyz[rows])
    path = write_orientations_sto(root / "walk_orientations.sto", common, columns,
                                  data_rate_hz=RATE_HZ)
    # Without accelerations the foot stamp cannot be seen, so fgposer run cannot sync the
    # clocks and falls back to offset 0 (on this take: 273 ms off, global MPJPE 12.0 cm); a
    # user of a .sto passes --clock-offset-ms. We pass the offset the direct run estimated,
    # on the import's clock (t = 0 at the table's first row), so that the two runs share
    # their sync and differ by what the file holds.
    offset_ms = 1e3 * (take["direct"].calibration.clock_offset_s - common[0])
    return {"imu": f"sto:{path}", "sto_world": "y-up", "clock_offset_ms": offset_ms,
            "common_t_s": common}, []


CSV_FORMAT = dict(time_column="micros", time_unit="us", time_wraps_at=2**32,
                  quat_columns=("qx", "qy", "qz", "qw"), order="xyzw", maps="world_to_sensor",
                  acc_columns=("ax_g", "ay_g", "az_g"), acc_unit="g", acc_frame="sensor",
                  gravity="included", id_regex=r"^imu_(.+)$")


def _write_csv(rec, root, take):
    """A logger's CSVs named imu_<segment>.csv (no mapping) and their columns.toml."""
    folder = root / "csv"
    folder.mkdir()
    shift_s = CSV_FIRST_US * 1e-6 - take["sim"].recording.imus["pelvis"].t_s[0]
    for sensor, imu in rec.imus.items():
        write_imu_csv(folder / f"imu_{sensor}.csv", imu.t_s + shift_s, imu.quat_wxyz,
                      imu.acc_m_s2, delimiter=";", preamble=("# imu logger 2.1, 60 Hz",),
                      **CSV_FORMAT)
    write_csv_columns(folder / "columns.toml", delimiter=None, **CSV_FORMAT)
    return {"imu": f"csv:{folder}"}, []


WRITERS = {"xsens": _write_xsens, "dot": _write_dot, "sto": _write_sto, "csv": _write_csv}


# --------------------------------------------------------------------------- the test


def _vendor_ids(fmt: str) -> dict[str, str]:
    """Take sensor -> its id in the files of ``fmt``."""
    return {"xsens": XSENS_IDS, "dot": DOT_MACS, "sto": OPENSIM_FRAMES,
            "csv": {s: s for s in STARTS}}[fmt]


# an 11 s take estimated by fixed-lag once per format and once directly (~20-40 s a format):
# the acceptance test of the importers (issue 24: within 15 % of the direct run), whose
# numbers above were measured on this take
@pytest.mark.slow
@pytest.mark.parametrize("fmt", list(WRITERS))
def test_imported_take_estimates_as_well_as_the_direct_run(fmt, take, camera_files, tmp_path):
    rec, direct = take["rec"], take["direct"]
    source, left_out = WRITERS[fmt](rec, tmp_path, take)
    common_t_s = source.pop("common_t_s", None)
    _, report = import_recording(
        tmp_path / "recording", rec.subject.height_m, **source,
        keypoints=[f"openpose:{camera_files['openpose']}@{CAMERA}"],
        calibration=camera_files["calibration"], fps=RATE_HZ,
        reference="pelvis")
    imported = load_recording(tmp_path / "recording")
    assert sorted(report.left_out) == left_out

    # ---- the IMU streams as imported: every sensor on its segment, the same samples
    by_segment = {imu.segment: name for name, imu in imported.imus.items()}
    assert sorted(by_segment) == sorted(imu.segment for imu in rec.imus.values())
    # the importer's t = 0: the earliest sample (a .sto table's first row)
    zero_s = take["imu_zero_s"] if common_t_s is None else float(common_t_s[0])
    dropped = {entry["name"]: entry["dropped"] for entry in report.sensors}
    for sensor, truth in rec.imus.items():
        name = by_segment[truth.segment]
        got = imported.imus[name]
        where = f"{fmt}: sensor {sensor} (imported as {name})"
        assert imported.meta[f"sensor_id_{name}"] == _vendor_ids(fmt)[sensor], where
        rows = (np.ones(len(truth.t_s), bool) if common_t_s is None
                else np.isin(np.round(truth.t_s * RATE_HZ), np.round(common_t_s * RATE_HZ)))
        assert len(got.t_s) == rows.sum(), where
        # one clock for all sensors: their different starts, and the gap, are kept
        np.testing.assert_allclose(got.t_s, truth.t_s[rows] - zero_s, atol=TIME_TOL_S,
                                   rtol=0, err_msg=where)
        if fmt != "sto":  # the packet counters (Xsens, DOT) or the clock (CSV) see the gap
            assert dropped[name] == (GAP[2] - GAP[1] if sensor == GAP[0] else 0), where
        # R_imuworld_sensor, w first, in the vendor's z-up world
        assert same_up_to_sign(got.quat_wxyz, truth.quat_wxyz[rows]) < QUAT_TOL, where
        if fmt == "sto":
            assert got.acc_m_s2 is None, where
        else:  # the sensor-frame specific force, gravity included (+9.81 up at rest)
            np.testing.assert_allclose(got.acc_m_s2, truth.acc_m_s2[rows], atol=ACC_TOL_M_S2,
                                       rtol=0, err_msg=where)

    # ---- the camera: the same calibration, frames and detections
    cam, cam_in = rec.cameras[CAMERA], imported.cameras[CAMERA]
    np.testing.assert_allclose(cam_in.K, cam.K, atol=1e-9)
    np.testing.assert_allclose(cam_in.dist, cam.dist, atol=1e-12)
    np.testing.assert_allclose(cam_in.R_cam_world, cam.R_cam_world, atol=1e-9)
    np.testing.assert_allclose(cam_in.t_cam_world, cam.t_cam_world, atol=1e-9)
    track, track_in = rec.keypoints[CAMERA], imported.keypoints[CAMERA]
    assert track_in.layout == track.layout
    np.testing.assert_allclose(track_in.t_s, track.t_s, atol=1e-9, rtol=0)
    np.testing.assert_array_equal(track_in.conf > 0, track.conf > 0)
    np.testing.assert_allclose(track_in.conf, track.conf, atol=1e-12)
    seen = track.conf > 0
    np.testing.assert_allclose(track_in.uv_px[seen], track.uv_px[seen], atol=1e-9)

    # ---- fixed-lag on the imported recording, scored against the take's truth (the camera
    # frames are the take's, on the same clock)
    start = time.perf_counter()
    est = Estimator(imported, load_method("fixed-lag")).run()
    run_s = time.perf_counter() - start
    np.testing.assert_allclose(est.t_s, direct.t_s, atol=1e-9, rtol=0)
    got, want = _score(est, rec), take["direct_mpjpe"]
    offset_ms = 1e3 * est.calibration.clock_offset_s
    # the direct run's offset (IMU clock minus camera clock) moved to the import's IMU clock
    expected_ms = 1e3 * (direct.calibration.clock_offset_s - zero_s)
    print(f"\n{fmt}: global MPJPE online {got['online']:.2f} cm (direct {want['online']:.2f}),"
          f" smoothed {got['smoothed']:.2f} cm (direct {want['smoothed']:.2f}); clock offset "
          f"{offset_ms:.1f} ms ({est.calibration.report.get('sync_method')}; the direct run's on "
          f"the import's clock {expected_ms:.1f} ms); run {run_s:.1f} s (direct "
          f"{take['direct_s']:.1f} s); import warnings {report.warnings}")
    # the foot stamp is found where the direct run found it (for the .sto, given at import)
    assert offset_ms == pytest.approx(expected_ms, abs=2.0)
    # no heading axis given: the heading comes from the camera's view of the motion, as the
    # direct run's does, within a few degrees of the truth (the camera's fit of the hold)
    truth_deg = np.rad2deg(yaw_of(take["sim"].imu_truth.R_world_imuworld))
    for label, calibration in (("import", est.calibration), ("direct", direct.calibration)):
        error_deg = (np.rad2deg(yaw_of(calibration.R_world_imuworld)) - truth_deg + 180) % 360 \
            - 180
        print(f"{fmt} {label}: heading from {calibration.report['heading_source']}, "
              f"{error_deg:+.2f} deg from the truth")
        assert calibration.report["heading_source"] == "camera", (label, calibration.report)
        assert abs(error_deg) < HEADING_TOL_DEG, (label, error_deg)
    if fmt == "sto":
        # What a .sto cannot hold costs accuracy by itself: no accelerations (no foot stamp,
        # a contact gate on orientations only, a hold detected from rotations alone). The
        # direct run on the take cut down to what the table holds must give what the import
        # gives: the importer itself loses nothing. Measured: equal to 0.01 cm (seeds 0, 2).
        same = _direct_on(take, common_t_s)
        print(f"sto: direct run on the table's information: online {same['online']:.2f} cm, "
              f"smoothed {same['smoothed']:.2f} cm")
        for label in ("online", "smoothed"):
            assert got[label] == pytest.approx(same[label], rel=0.05), (label, got, same)
        # No ratio criterion for the .sto: what it lacks is information, not the import's
        # fault (measured at 597e4bf: 6.53 cm online against the direct run's 8.07, the
        # cut-down direct run giving 6.54; at 48c36fe 6.46, 8.36 and 6.65).
        return
    # The criterion, for the formats with accelerations, no heading axis given (issue 24's
    # target: <= 1.15 x the direct run). Measured at 597e4bf and 48c36fe, seed 0: online and
    # smoothed 0.91-0.96 for xsens, dot and csv (7.5-7.7 cm against 8.1-8.4 cm direct), every
    # heading from the camera, within 0.7 and 1.3 deg of the truth.
    for label in ("online", "smoothed"):
        assert got[label] <= MPJPE_RATIO * want[label], (fmt, label, got, want)


def _direct_on(take, t_s: np.ndarray) -> dict[str, float]:
    """The direct run on the take's orientations at the times ``t_s`` (no accelerations)
    with the direct run's clock offset and, as an import has, no event times in meta."""
    rec = take["rec"]
    imus = {}
    for sensor, imu in rec.imus.items():
        rows = np.isin(np.round(imu.t_s * RATE_HZ), np.round(t_s * RATE_HZ))
        imus[sensor] = ImuStream(imu.segment, imu.t_s[rows], imu.quat_wxyz[rows], None)
    meta = {k: v for k, v in rec.meta.items() if not k.startswith("event_")}
    est = Estimator(replace(rec, imus=imus, meta=meta), load_method("fixed-lag"),
                    clock_offset_s=take["direct"].calibration.clock_offset_s).run()
    return _score(est, rec)
