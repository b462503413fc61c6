"""Writing an Estimate: poses as npz and CSV, per-frame flags and term costs, and metrics
against the ground truth in the shape ``fgposer run`` promises (``metrics.json``)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from fgposer.body import forward_kinematics
from fgposer.estimator.run import Estimate
from fgposer.flags import FLAG_NAMES
from fgposer.geometry import matrix_to_quat_wxyz
from fgposer.io.npz import save_npz
from fgposer.metrics import evaluate
from fgposer.recording import Recording
from fgposer.timing import sample_rate_hz

METRIC_KEYS = ("global_mpjpe_cm", "root_aligned_mpjpe_cm", "orientation_error_deg",
               "jitter_m_s3", "jitter_true_m_s3")


def truth_frames(rec: Recording, t_s: np.ndarray) -> np.ndarray:
    """Indices of the ground-truth frames nearest to the estimate's frames (F,)."""
    truth = rec.truth
    j = np.clip(np.searchsorted(truth.t_s, t_s), 1, len(truth.t_s) - 1)
    return np.where(np.abs(truth.t_s[j - 1] - t_s) <= np.abs(truth.t_s[j] - t_s), j - 1, j)


def _contact(est: Estimate, rec: Recording, idx: np.ndarray, rate_hz: float) -> dict:
    """The window's contact state (the feet its stationary-contact and floor terms hold
    down, ``diagnostics["feet_down"]``) against the truth's contacts
    (``metrics.contacts_from_truth``), both feet together and per foot; ``paper``: the
    per-frame ground-contact term's (the lower foot, its gate's confidence at least 0.5)."""
    from fgposer.body import forward_kinematics
    from fgposer.metrics import contact_scores, contacts_from_truth

    pose = forward_kinematics(est.skeleton, rec.truth.T_world_pelvis[idx],
                              rec.truth.joint_angles[idx])
    true = np.stack([contacts_from_truth(pose.points_world(*est.skeleton.sole_points(side)),
                                         rate_hz) for side in ("l", "r")], axis=1)
    down = np.asarray(est.diagnostics["feet_down"]) > 0
    out = contact_scores(down, true)
    for k, side in enumerate(("l", "r")):
        out[side] = contact_scores(down[:, k], true[:, k])
    out["no_foot_down_true"] = float((~true.any(axis=1)).mean())
    out["no_foot_down_est"] = float((~down.any(axis=1)).mean())
    # the paper's ground-contact term (Eq. 9) acts on the lower foot, weighted by the gate
    paper = (np.asarray(est.diagnostics["lower_foot"]) > 0.5) \
        & (np.asarray(est.diagnostics["contact_confidence"]) >= 0.5)
    out["paper"] = contact_scores(paper, true)
    return out


# the 95 % quantile of chi-square with 3 degrees of freedom: a root position error e whose
# e^T Sigma^-1 e is below it lies inside the covariance's 95 % ellipsoid
CHI2_3DOF_95 = 7.814727903251178


def root_sigma_cm(root_cov: np.ndarray) -> np.ndarray:
    """(F,) the root position's standard deviation along its worst direction, cm: the square
    root of the largest eigenvalue of each (F, 3, 3) covariance (m²); NaN where the
    covariance is NaN."""
    root_cov = np.asarray(root_cov, dtype=float)
    out = np.full(len(root_cov), np.nan)
    ok = np.isfinite(root_cov).all(axis=(1, 2))
    if ok.any():
        sym = 0.5 * (root_cov[ok] + np.swapaxes(root_cov[ok], 1, 2))
        out[ok] = 100.0 * np.sqrt(np.clip(np.linalg.eigvalsh(sym)[:, -1], 0.0, None))
    return out


def _uncertainty(est: Estimate, rec: Recording) -> dict:
    """metrics.json's "uncertainty": the root sigma's median and p95 over the frames that
    have a covariance, and, with the truth, the fraction of those frames whose true root
    position lies inside the covariance's 95 % ellipsoid and the mean normalised error
    e^T Sigma^-1 e (a consistent covariance gives 0.95 and 3; less inside and a larger mean
    say it is too small, more inside and a smaller mean too large)."""
    sigma = root_sigma_cm(est.root_cov)
    ok = np.isfinite(sigma)
    which = "smoothed" if est.T_smoothed is not None else "online"
    out: dict = {"estimate": which, "frames_with_covariance": int(ok.sum()),
                 "root_sigma_cm_median": float(np.median(sigma[ok])) if ok.any() else None,
                 "root_sigma_cm_p95": float(np.percentile(sigma[ok], 95)) if ok.any() else None}
    if rec.truth is not None and ok.any():
        T = est.T_smoothed if est.T_smoothed is not None else est.T_online
        idx = truth_frames(rec, est.t_s)
        err = (T[:, :3, 3] - rec.truth.T_world_pelvis[idx, :3, 3])[ok]
        # e^T Sigma^-1 e through the eigenvectors (a singular covariance: outside)
        w, V = np.linalg.eigh(0.5 * (est.root_cov[ok] + np.swapaxes(est.root_cov[ok], 1, 2)))
        proj = np.einsum("fij,fi->fj", V, err)
        with np.errstate(divide="ignore", invalid="ignore"):
            d2 = np.where((w > 0).all(axis=1), (proj**2 / np.where(w > 0, w, 1.0)).sum(1),
                          np.inf)
        out["root_inside_95pct"] = float(np.mean(d2 <= CHI2_3DOF_95))
        # the normalised estimation error squared: 3 on average for a consistent covariance
        out["root_nees_mean"] = float(np.mean(d2)) if np.isfinite(d2).all() else None
    return out


def metrics(est: Estimate, rec: Recording) -> dict:
    """The metrics.json document: accuracy online (and smoothed), speed and, with
    ``--uncertainty``, the root's covariance summed up (``"uncertainty"``)."""
    out: dict = {"method": est.method, "frames": int(len(est.t_s)),
                 "partial": est.partial}
    if est.partial:
        out["frames_total"] = int(est.frames_total)
        out["stopped_at_s"] = float(est.t_s[-1])
    if rec.truth is not None:
        idx = truth_frames(rec, est.t_s)
        T_true, q_true = rec.truth.T_world_pelvis[idx], rec.truth.joint_angles[idx]
        rate = sample_rate_hz(est.t_s, fallback=math.nan)
        segments = list(rec.sensor_segments().values())
        for label, T, q in (("online", est.T_online, est.q_online),
                            ("smoothed", est.T_smoothed, est.q_smoothed)):
            if T is None:
                continue
            m = evaluate(est.skeleton, T, q, T_true, q_true, segments, rate)
            out[label] = {k: float(getattr(m, k)) for k in METRIC_KEYS}
        if "feet_down" in est.diagnostics:
            out["contact"] = _contact(est, rec, idx, rate)
    # the frame's whole wall time where it was measured (Estimator.run), else the solve's
    frame_ms = est.solve_ms if est.frame_ms is None else est.frame_ms
    out["speed"] = {"ms_per_frame_median": float(np.median(frame_ms)),
                    "ms_per_frame_p95": float(np.percentile(frame_ms, 95)),
                    "solve_ms_median": float(np.median(est.solve_ms)),
                    "counts": "the whole frame: build, solve, costs, bookkeeping"
                    if est.frame_ms is not None else "build and solve"}
    if est.uncertainty_ms is not None:  # included in ms_per_frame
        out["speed"]["uncertainty_ms_median"] = float(np.median(est.uncertainty_ms))
        out["speed"]["uncertainty_ms_p95"] = float(np.percentile(est.uncertainty_ms, 95))
    if est.root_cov is not None:
        out["uncertainty"] = _uncertainty(est, rec)
    return out


CHUNK_FRAMES = 4096  # frames per block written: the writers' memory does not grow with F


def _write_poses_csv(path: Path, est: Estimate, T: np.ndarray, q: np.ndarray) -> np.ndarray:
    """poses_<label>.csv, written in blocks of frames; returns the joint positions (F, J, 3)
    m, world frame (for poses.npz)."""
    skel = est.skeleton
    joints = np.empty((len(T), skel.n_joints, 3))
    header = (["t_s", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz"]
              + [f"{n}_rad" for n in skel.dof_names]
              + [f"{j}_{a}_m" for j in skel.joint_names for a in "xyz"])
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for a in range(0, len(T), CHUNK_FRAMES):
            b = min(a + CHUNK_FRAMES, len(T))
            joints[a:b] = forward_kinematics(skel, T[a:b], q[a:b]).p_world_joint
            rows = np.column_stack([est.t_s[a:b], T[a:b, :3, 3],
                                    matrix_to_quat_wxyz(T[a:b, :3, :3]), q[a:b],
                                    joints[a:b].reshape(b - a, -1)])
            writer.writerows(np.round(rows, 6).tolist())
    return joints


def body_scale_arrays(skeleton) -> dict[str, np.ndarray]:
    """poses.npz's ``skeleton_scale_names`` and ``skeleton_scales``: the body's
    ``body_scales`` (empty arrays for the height's proportions)."""
    names = sorted(skeleton.body_scales)
    return {"skeleton_scale_names": np.array(names, dtype=str),
            "skeleton_scales": np.array([skeleton.body_scales[n] for n in names], dtype=float)}


def write_estimate(est: Estimate, rec: Recording, out: str | Path) -> dict:
    """Write poses.npz, poses_online.csv (and poses_smoothed.csv), frames.csv (flags and
    term costs), calibration.json and, with ground truth, metrics.json. Returns the metrics,
    with the run's health (``fgposer.estimator.health.assess``: its warnings and numbers, also
    in calibration.json and metrics.json under "health"; docs/estimator.md, "Run health")."""
    from fgposer.estimator.health import assess

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    health = assess(est, rec.cameras)
    # no timings here (they are in frames.csv and metrics.json): the same inputs and method
    # give the same poses.npz, byte for byte
    arrays = {"t_s": est.t_s, "flags": est.flags,
              "dof_names": np.array(est.skeleton.dof_names),
              "joint_names": np.array(est.skeleton.joint_names),
              # the body model's dimensions, for exports (fgposer.export.load_run)
              "skeleton_offsets": est.skeleton.offsets,
              "skeleton_height_m": np.float64(est.skeleton.height_m),
              # ... and its proportions, fitted to the hold (Skeleton.with_body_scales)
              **body_scale_arrays(est.skeleton)}
    for label, T, q in (("online", est.T_online, est.q_online),
                        ("smoothed", est.T_smoothed, est.q_smoothed)):
        if T is None:
            continue
        arrays[f"T_world_pelvis_{label}"] = T
        arrays[f"joint_angles_{label}"] = q
        arrays[f"joint_positions_world_{label}"] = _write_poses_csv(
            out / f"poses_{label}.csv", est, T, q)
    for term, cost in est.costs.items():
        arrays[f"cost_{term}"] = cost
    if est.root_cov is not None:  # (F, 3, 3) m², world frame (docs/estimator.md)
        arrays["root_position_cov_m2"] = est.root_cov
    save_npz(out / "poses.npz", arrays)
    with (out / "frames.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        terms = list(est.costs)
        # "partial": 1 on every row of an interrupted run (the take went on past these)
        # with --uncertainty, "root_sigma_cm": the root position's sigma along its worst
        # direction, cm (root_sigma_cm above), empty where there is no covariance
        sigma = None if est.root_cov is None else root_sigma_cm(est.root_cov)
        # "imu_residual_deg": the largest IMU orientation residual of the frame, deg, and
        # "keypoint_residual": its median keypoint residual, share of the subject's image
        # height (Health; empty where nothing was measured)
        writer.writerow(["frame", "t_s", "flags", *FLAG_NAMES.values(), "solve_ms",
                         *(f"cost_{t}" for t in terms),
                         *(["root_sigma_cm"] if sigma is not None else []),
                         "imu_residual_deg", "keypoint_residual", "partial"])
        partial = int(est.partial)

        def cell(x: float, digits: int) -> str:
            return f"{x:.{digits}f}" if np.isfinite(x) else ""

        for f in range(len(est.t_s)):
            bits = [int(bool(est.flags[f] & b)) for b in FLAG_NAMES]
            extra = [] if sigma is None else [cell(sigma[f], 4)]
            writer.writerow([f, f"{est.t_s[f]:.6f}", int(est.flags[f]), *bits,
                             f"{est.solve_ms[f]:.3f}",
                             *(f"{est.costs[t][f]:.6g}" for t in terms), *extra,
                             cell(health.imu_residual_deg[f], 2),
                             cell(health.keypoint_residual[f], 4), partial])
    calib = est.calibration
    (out / "calibration.json").write_text(json.dumps({
        "clock_offset_ms": 1e3 * calib.clock_offset_s,
        "R_world_imuworld": calib.R_world_imuworld.tolist(),
        "T_world_pelvis0": calib.T_world_pelvis0.tolist(),
        "R_bone_sensor": {k: v.tolist() for k, v in calib.R_bone_sensor.items()},
        "report": _jsonable(calib.report),
        "health": _jsonable(health.to_dict()),
    }, indent=2))
    doc = metrics(est, rec)
    doc["health"] = _jsonable(health.to_dict())
    if rec.truth is not None:
        (out / "metrics.json").write_text(json.dumps(doc, indent=2))
    return doc


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value
