"""Motion + sensor layout + cameras + noise profile + seed -> a Recording with ground truth.

Every random draw comes from ``np.random.SeedSequence(seed)``: one child stream for the IMUs
and one per camera, so a recording is the same for a seed whatever else changes, and adding
a camera does not change the IMU noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgposer.camera import Camera
from fgposer.imu import SensorLayout
from fgposer.io.npz import save_npz
from fgposer.recording import GroundTruth, Recording, Subject, load_recording, save_recording
from fgposer.sim.imu import ImuSimTruth, simulate_imus
from fgposer.sim.keypoints import KeypointSimTruth, simulate_keypoints
from fgposer.sim.motion import Motion
from fgposer.sim.noise import NoiseProfile
from fgposer.timing import sample_rate_hz

SIM_TRUTH_FILE = "sim_truth.npz"


@dataclass(frozen=True, eq=False)
class Simulation:
    """A simulated recording and what the simulator knows about it."""

    recording: Recording
    imu_truth: ImuSimTruth
    keypoint_truth: dict[str, KeypointSimTruth]  # camera name -> truth


def simulate(motion: Motion, sensors: SensorLayout, cameras: list[Camera],
             noise: NoiseProfile, seed: int, keypoint_layout: str = "coco17") -> Simulation:
    """Simulate IMUs and 2D keypoints of ``motion``; deterministic for ``seed``."""
    streams = np.random.SeedSequence(seed).spawn(1 + len(cameras))
    imus, imu_truth = simulate_imus(motion, sensors, noise.imu, np.random.default_rng(streams[0]))
    tracks, kp_truth = {}, {}
    for camera, stream in zip(cameras, streams[1:], strict=True):
        tracks[camera.name], kp_truth[camera.name] = simulate_keypoints(
            motion, camera, keypoint_layout, noise.keypoints, np.random.default_rng(stream))
    pose = motion.pose
    truth = GroundTruth(
        t_s=motion.t_s, T_world_pelvis=motion.T_world_pelvis, joint_angles=motion.q,
        joint_positions_world=pose.p_world_joint, joint_names=motion.skeleton.joint_names)
    meta = {
        "source": "fgposer simulate", "motion": motion.name, "seed": int(seed),
        "noise_profile": noise.name, "sensor_layout": sensors.name,
        "keypoint_layout": keypoint_layout, "clock_offset_ms": 1000.0 * imu_truth.clock_offset_s,
        # the simulator straps the layout's reference with its axes along its bone
        **({"sensor_reference": sensors.reference, "reference_heading_axis": "+x"}
           if sensors.reference is not None else {}),
        **{f"event_{k}_s": float(v) for k, v in motion.events.items()},
        **{f"motion_{k}": v for k, v in motion.meta.items()
           if isinstance(v, str | int | float | bool)},
    }
    recording = Recording(
        name=motion.name, subject=Subject(height_m=motion.skeleton.height_m),
        imus=imus, cameras={c.name: c for c in cameras}, keypoints=tracks, truth=truth,
        meta=meta)
    return Simulation(recording, imu_truth, kp_truth)


def save_simulation(sim: Simulation, directory: str | Path, overwrite: bool = False) -> Path:
    """Write the recording and, beside it, ``sim_truth.npz`` (mountings, heading offset,
    biases, clock offset, per-camera keypoint truth flags)."""
    arrays: dict[str, np.ndarray] = {
        "R_world_imuworld": sim.imu_truth.R_world_imuworld,
        "clock_offset_s": np.array(sim.imu_truth.clock_offset_s),
    }
    for sensor in sim.imu_truth.R_bone_sensor:
        arrays[f"imu/{sensor}/R_bone_sensor"] = sim.imu_truth.R_bone_sensor[sensor]
        arrays[f"imu/{sensor}/p_bone_sensor"] = sim.imu_truth.p_bone_sensor[sensor]
        arrays[f"imu/{sensor}/acc_bias_m_s2"] = sim.imu_truth.acc_bias_m_s2[sensor]
        arrays[f"imu/{sensor}/heading_error_deg"] = sim.imu_truth.heading_error_deg[sensor]
    for camera, truth in sim.keypoint_truth.items():
        for field in ("motion_frame", "uv_true_px", "in_view", "occluded", "sigma_px",
                      "outlier", "missed", "swapped", "no_detection", "swap_perm"):
            arrays[f"keypoints/{camera}/{field}"] = getattr(truth, field)
    return save_recording(sim.recording, directory, overwrite=overwrite,
                          extras=lambda root: save_npz(root / SIM_TRUTH_FILE, arrays))


def load_sim_truth(directory: str | Path) -> dict[str, np.ndarray] | None:
    """The simulator's extras saved beside a recording, or None if it was not simulated."""
    path = Path(directory) / SIM_TRUTH_FILE
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def summarize(directory: str | Path) -> dict:
    """A summary of a recording directory for ``fgposer inspect``: duration, rates, sensors,
    cameras, keypoint detection rate and (for simulated recordings) outlier rate."""
    rec = load_recording(directory)
    extra = load_sim_truth(directory)
    imus = {}
    for name, imu in rec.imus.items():
        imus[name] = {"segment": imu.segment, "samples": int(imu.t_s.size),
                      "rate_hz": sample_rate_hz(imu.t_s, fallback=None)}
    cameras = {}
    for name, cam in rec.cameras.items():
        entry = {"size_px": [cam.width_px, cam.height_px], "fx_px": cam.fx,
                 "position_m": [round(float(v), 3) for v in cam.position_world]}
        track = rec.keypoints.get(name)
        if track is not None:
            detected = track.conf > 0
            entry.update({
                "layout": track.layout, "frames": int(track.t_s.size),
                "rate_hz": sample_rate_hz(track.t_s, fallback=None),
                "detection_rate": float(detected.mean()),
                "frames_without_person": float((~detected.any(axis=1)).mean()),
                "mean_conf_detected": float(track.conf[detected].mean())
                if detected.any() else 0.0,
            })
            if extra is not None and f"keypoints/{name}/outlier" in extra:
                # the simulator's flags are per body point: count over detected body points
                truth = {k.rsplit("/", 1)[1]: v for k, v in extra.items()
                         if k.startswith(f"keypoints/{name}/")}
                found = truth["in_view"] & ~truth["missed"] & ~truth["no_detection"][:, None]
                n = max(int(found.sum()), 1)
                entry["outlier_rate"] = float((truth["outlier"] & found).sum() / n)
                entry["swap_rate"] = float(truth["swapped"].mean())
                entry["occluded_rate"] = float((truth["occluded"] & found).sum() / n)
        cameras[name] = entry
    starts = [s.t_s[0] for s in rec.imus.values()] + [k.t_s[0] for k in rec.keypoints.values()]
    return {
        "name": rec.name, "duration_s": rec.duration_s, "subject_height_m": rec.subject.height_m,
        "start_s": float(min(starts)), "imus": imus, "cameras": cameras,
        "ground_truth": rec.truth is not None, "simulated": extra is not None,
        "meta": dict(rec.meta),
    }
