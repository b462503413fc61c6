"""Simulated 2D keypoint detections of a Motion seen by one camera.

Truth: the keypoints of a layout (``LAYOUTS``) are points fixed on the body model's bones
(``Skeleton.keypoints(layout)``); their true pixels are their projection through the camera,
distortion included (``Camera.project``). A keypoint is *in view* where ``Camera.visible``
says so (in front of the camera and inside the image); the detector cannot see the others:
they get conf 0 and NaN pixels.

Detector errors (``KeypointNoise``, configs/noise/*.toml), per frame f and keypoint k:

- person size s_f (px): the square root of the area of the box around the true pixels of the
  in-view keypoints (0 with fewer than two);
- pixel noise: Gaussian, per axis, sigma = noise_scale * kappa_k * s_f with kappa_k = 2
  oks_sigma_k (the OKS constant, docs/design.md §4), times occluded_noise_factor for
  self-occluded keypoints; white when noise_tau_s is 0, else correlated in time as a real
  detector's error is (an AR(1) process of that correlation time plus a white share
  noise_white_share of the variance; measured on OpenPose output in docs/simulation.md);
- confidence: N(conf_visible_mean, conf_visible_std) for visible keypoints,
  N(conf_occluded_mean, conf_occluded_std) for self-occluded ones, clipped to [0.01, 1];
- outliers (outlier_rate per detected keypoint): a jump of uniformly random direction and a
  length uniform in [0, outlier_jump_scale * s_f] px added to the noisy pixel, reported with
  a visible-like confidence even when the keypoint is occluded;
- left/right swaps (swap_rate per frame with a detection): every l_*/r_* pair of the layout
  exchanges its detections (pixels and confidence) at once;
- misses (miss_rate per in-view keypoint) and frames without a detection
  (no_detection_rate): conf 0, NaN pixels.

Noisy pixels are not clipped to the image (a detector near the border can report either).

Self-occlusion: the body is a set of capsules rigid on their bones (``_CAPSULES`` below,
radii for a 1.75 m subject, scaled with height). Keypoint k is occluded when the line segment
from the camera centre to it passes closer to a capsule's axis than the capsule's radius.
Three rules keep a keypoint from being hidden by the flesh it sits in (worked out once, in
the rest pose, by :func:`occlusion_model`):

- a joint centre lies inside its limb: it is tested from the skin facing the camera, i.e.
  moved towards the camera by its depth inside its own and parent bones' capsules;
- capsules on the keypoint's parent and child bones, and any other capsule that the
  keypoint's flesh touches at rest (a shoulder centre lies 4-6 cm outside the chest
  capsules), are not tested;
- capsules of the keypoint's own bone are tested with their radius cut to 0.9 of the
  keypoint's distance from their axis: a surface point (nose, ear, heel) hides when its own
  body part turns away from the camera (past about 116 deg from facing it), while a joint
  centre on the axis is never hidden by its own bone.

Frames: one per ``noise.rate_hz`` over the motion's times, which must be a whole fraction of
the motion's rate (every k-th motion frame is used; ValueError otherwise: resample the motion
first). Random draws come from one generator, in a fixed order and with fixed shapes whatever
the profile, so the same seed gives the same draws under every noise profile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fgposer.body import LAYOUTS, Pose, Skeleton, forward_kinematics
from fgposer.body import anthropometry as anthro
from fgposer.camera import Camera
from fgposer.errors import FgposerError
from fgposer.recording import KeypointTrack
from fgposer.sim.motion import Motion
from fgposer.sim.noise import KeypointNoise, ar1_unit_noise

CONF_MIN = 0.01  # a detected keypoint's confidence stays above this, conf 0 means missing
OWN_CAPSULE_SHRINK = 0.9  # own-bone capsule radius, as a fraction of the keypoint's distance
REFERENCE_HEIGHT_M = 1.75  # the subject height the capsule radii below are given for
_RATE_TOLERANCE = 1e-6  # relative tolerance on motion rate / camera rate being an integer
_CHUNK_FRAMES = 256  # frames per batch in the occlusion test (bounds the memory used)

_H = REFERENCE_HEIGHT_M
_FOOT_R = 0.035 / _H


def _foot_axis() -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Foot capsule axis on the ankle bone (fractions of H): heel to ball, one radius above
    the sole, starting one radius ahead of the heel, so the capsule's skin meets the sole."""
    foot, ankle_z = anthro.RATIOS["foot_length"], -anthro.RATIOS["ankle_height"]
    heel_x = -anthro.ASSUMED["heel_behind_ankle_of_foot"] * foot
    ball_x = (anthro.ASSUMED["ball_from_heel_of_foot"]
              - anthro.ASSUMED["heel_behind_ankle_of_foot"]) * foot
    return (heel_x + _FOOT_R, 0.0, ankle_z + _FOOT_R), (ball_x, 0.0, ankle_z + _FOOT_R)


# Capsules of the left side and the midline: (bone, start, end, radius / H). An end is a child
# joint's name (its rest offset in the bone frame, so segment_scale is followed), "origin"
# (the bone's joint) or an offset (3,) in fractions of H in the bone frame. Radii (m at
# 1.75 m) are round figures for an adult's segment girths: trunk 0.13-0.14 (half the chest
# breadth; a round capsule is deeper than the real trunk), with a 0.09 m transverse pelvis
# capsule between the hip joints that widens the hips to 0.18 m from the midline; clavicle
# (shoulder girdle) 0.06, upper arm 0.045, forearm 0.035, hand 0.03, thigh 0.07, shank 0.05,
# foot 0.035, neck 0.05, head 0.085 (a short vertical capsule: 0.17 m wide and deep, 0.25 m
# tall). Toes are too small to hide anything and have none.
_CAPSULES: tuple[tuple[str, object, object, float], ...] = (
    ("pelvis", "origin", "spine1", 0.13 / _H),
    ("pelvis", "l_hip", "r_hip", 0.09 / _H),
    ("spine1", "origin", "spine2", 0.13 / _H),
    ("spine2", "origin", "spine3", 0.14 / _H),
    ("spine3", "origin", "neck", 0.12 / _H),
    ("neck", "origin", "head", 0.05 / _H),
    ("head", (0.01 / _H, 0.0, 0.02 / _H), (0.01 / _H, 0.0, 0.10 / _H), 0.085 / _H),
    ("l_clavicle", "origin", "l_shoulder", 0.06 / _H),
    ("l_shoulder", "origin", "l_elbow", 0.045 / _H),
    ("l_elbow", "origin", "l_wrist", 0.035 / _H),
    ("l_wrist", "origin", (0.0, anthro.RATIOS["palm"], 0.0), 0.03 / _H),
    ("l_hip", "origin", "l_knee", 0.07 / _H),
    ("l_knee", "origin", "l_ankle", 0.05 / _H),
    ("l_ankle", *_foot_axis(), _FOOT_R),
)


@dataclass(frozen=True, eq=False)
class Capsules:
    """Body capsules, rigid on their bones (C capsules).

    Attributes:
        bones: (C,) joint index of the bone each capsule is fixed to.
        start_bone, end_bone: (C, 3) m, the ends of each capsule's axis in its bone frame.
        radius_m: (C,) m.
    """

    bones: np.ndarray
    start_bone: np.ndarray
    end_bone: np.ndarray
    radius_m: np.ndarray

    def axes_world(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Capsule axis ends in the world, (..., C, 3) m each, for a (batched) pose."""
        return (pose.points_world(self.bones, self.start_bone),
                pose.points_world(self.bones, self.end_bone))


def body_capsules(skeleton: Skeleton) -> Capsules:
    """The capsule model of ``skeleton`` (see the module docstring); radii scale with its
    height, axis ends follow its bone offsets."""
    H = skeleton.height_m
    mirror = np.array([1.0, -1.0, 1.0])
    bones, starts, ends, radii = [], [], [], []

    def end(spec: object, side_mirror: bool) -> np.ndarray:
        if spec == "origin":
            return np.zeros(3)
        if isinstance(spec, str):
            return skeleton.offsets[skeleton.joint_index(spec)].copy()
        return np.array(spec, dtype=float) * H * (mirror if side_mirror else 1.0)

    for bone, start, stop, radius in _CAPSULES:
        sides = [(bone, start, stop, False)]
        if bone.startswith("l_"):
            sides.append((
                "r_" + bone[2:],
                *("r_" + s[2:] if isinstance(s, str) and s.startswith("l_") else s
                  for s in (start, stop)),
                True,
            ))
        for name, a, b, mirrored in sides:
            j = skeleton.joint_index(name)
            bones.append(j)
            starts.append(end(a, mirrored))
            ends.append(end(b, mirrored))
            radii.append(radius * H)
    return Capsules(np.array(bones), np.array(starts), np.array(ends), np.array(radii))


def segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray,
                     q1: np.ndarray) -> np.ndarray:
    """Closest distance (...) between 3D segments [p0, p1] and [q0, q1], each (..., 3), with
    broadcasting; either segment may be a point. Ericson, Real-Time Collision Detection
    (2005), §5.1.9, vectorised."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    tiny = 1e-12
    a_ok, e_ok = a > tiny, e > tiny
    safe_a, safe_e = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    # s on segment p for the lines' closest points (0 for parallel lines), then t, then the
    # clamping passes of the algorithm
    parallel = denom <= tiny * a * e
    s = np.where(parallel, 0.0,
                 np.clip((b * f - c * e) / np.where(parallel, 1.0, denom), 0.0, 1.0))
    t = (b * s + f) / safe_e
    s = np.where(t < 0.0, np.clip(-c / safe_a, 0.0, 1.0),
                 np.where(t > 1.0, np.clip((b - c) / safe_a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # degenerate segments: q a point (t = 0), p a point (s = 0)
    s = np.where(e_ok, s, np.clip(-c / safe_a, 0.0, 1.0))
    t = np.where(e_ok, t, 0.0)
    t = np.where(a_ok, t, np.clip(f / safe_e, 0.0, 1.0) * e_ok)
    s = np.where(a_ok, s, 0.0)
    gap = (p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)
    return np.linalg.norm(gap, axis=-1)


def occlusion_model(skeleton: Skeleton, capsules: Capsules, segments: np.ndarray,
                    offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which capsules can hide which keypoint, worked out once in the rest pose.

    Args:
        segments: (K,) joint indices of the keypoints' bones; offsets: (K, 3) m in them.
    Returns:
        radii: (K, C) m, the radius capsule c has in the test of keypoint k, 0 where the pair
            is not tested (module docstring): capsules on the keypoint's own bone get
            OWN_CAPSULE_SHRINK times the keypoint's distance from their axis (at most their
            radius); capsules on its parent or child bones, and any other that its flesh
            touches at rest (distance < radius + depth), are not tested.
        depth_m: (K,) m, how deep the keypoint lies inside the capsules of its own and
            parent bones (radius minus distance, at least 0): the test moves the keypoint this
            far towards the camera, to the skin over a joint centre.
    """
    rest = forward_kinematics(skeleton, np.eye(4), skeleton.zero_pose())
    p_rest = rest.points_world(segments, offsets)  # (K, 3)
    start, end = capsules.axes_world(rest)  # (C, 3) each
    distance = segment_distance(p_rest[:, None], p_rest[:, None], start[None], end[None])
    radius = np.broadcast_to(capsules.radius_m, distance.shape)
    parents = skeleton.parents
    kb, cb = np.asarray(segments)[:, None], capsules.bones[None, :]
    own = kb == cb
    own_or_parent = own | (parents[kb] == cb)
    depth_m = np.maximum(np.where(own_or_parent, radius - distance, 0.0).max(axis=1), 0.0)
    touching = distance < radius + depth_m[:, None]
    skipped = (parents[kb] == cb) | (parents[cb] == kb) | (touching & ~own)
    radii = np.where(own, np.minimum(radius, OWN_CAPSULE_SHRINK * distance), radius)
    return np.where(skipped, 0.0, radii), depth_m


def self_occluded(camera_position_world: np.ndarray, p_world: np.ndarray,
                  capsule_start_world: np.ndarray, capsule_end_world: np.ndarray,
                  radii: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """(F, K) bool: keypoints hidden behind a capsule, seen from the camera centre.

    Args:
        camera_position_world: (3,) m.
        p_world: (F, K, 3) m, keypoints.
        capsule_start_world, capsule_end_world: (F, C, 3) m, capsule axis ends.
        radii: (K, C) m and depth_m: (K,) m, from :func:`occlusion_model`; each keypoint is
            tested at depth_m from its position towards the camera.
    """
    to_camera = camera_position_world - p_world
    to_camera /= np.maximum(np.linalg.norm(to_camera, axis=-1, keepdims=True), 1e-12)
    p_world = p_world + depth_m[:, None] * to_camera
    k_idx, c_idx = np.nonzero(radii > 0.0)  # the P tested (keypoint, capsule) pairs
    pair_of_keypoint = np.zeros((len(k_idx), radii.shape[0]))  # (P, K) one-hot
    pair_of_keypoint[np.arange(len(k_idx)), k_idx] = 1.0
    out = np.zeros(p_world.shape[:2], dtype=bool)
    for lo in range(0, len(p_world), _CHUNK_FRAMES):
        hi = lo + _CHUNK_FRAMES
        distance = segment_distance(camera_position_world, p_world[lo:hi, k_idx],
                                    capsule_start_world[lo:hi, c_idx],
                                    capsule_end_world[lo:hi, c_idx])  # (f, P)
        hidden = (distance < radii[k_idx, c_idx]).astype(float)
        out[lo:hi] = hidden @ pair_of_keypoint > 0.0
    return out


def swap_permutation(layout: str) -> np.ndarray:
    """(K,) int: column k of a left/right-swapped frame holds the detection of keypoint
    perm[k]; pairs come from the layout's l_*/r_* landmark names, midline points stay."""
    landmarks = LAYOUTS[layout].landmarks
    mirror = {"l_": "r_", "r_": "l_"}
    perm = np.arange(len(landmarks))
    for k, name in enumerate(landmarks):
        if name[:2] in mirror:
            perm[k] = landmarks.index(mirror[name[:2]] + name[2:])
    return perm


@dataclass(frozen=True, eq=False)
class KeypointSimTruth:
    """What the keypoint simulator did, per frame f and keypoint k (F frames, K keypoints).

    Per-keypoint arrays describe the body point of that name; in a swapped frame its
    detection is reported in column ``swap_perm[k]`` (an involution: perm[perm] = identity).

    Attributes:
        layout: keypoint layout name.
        motion_frame: (F,) int, index of each frame in the motion.
        uv_true_px: (F, K, 2) px, exact projection of the keypoint (finite, meaningless where
            not in view).
        in_view: (F, K) bool, in front of the camera and inside the image.
        occluded: (F, K) bool, self-occluded (geometric, also computed out of view).
        person_size_px: (F,) s_f, sqrt of the in-view keypoints' box area, px.
        sigma_px: (F, K) per-axis pixel noise standard deviation used, px.
        outlier: (F, K) bool, a jump was added to the detection.
        missed: (F, K) bool, in view but not detected (not set in no-detection frames).
        swapped: (F,) bool, left and right exchanged.
        no_detection: (F,) bool, no person detected.
        swap_perm: (K,) int, see above.
    """

    layout: str
    motion_frame: np.ndarray
    uv_true_px: np.ndarray
    in_view: np.ndarray
    occluded: np.ndarray
    person_size_px: np.ndarray
    sigma_px: np.ndarray
    outlier: np.ndarray
    missed: np.ndarray
    swapped: np.ndarray
    no_detection: np.ndarray
    swap_perm: np.ndarray

    def by_column(self, values: np.ndarray) -> np.ndarray:
        """Per-body-point values (F, K, ...) rearranged to the track's columns: in swapped
        frames column k shows body point swap_perm[k] (e.g. ``by_column(in_view)``)."""
        values = np.array(values)
        values[self.swapped] = values[self.swapped][:, self.swap_perm]
        return values

    @property
    def detected(self) -> np.ndarray:
        """(F, K) bool: the body point has a detection (in view, not missed, frame detected),
        by body point as the other per-keypoint arrays."""
        return self.in_view & ~self.missed & ~self.no_detection[:, None]


def camera_frames(motion: Motion, rate_hz: float) -> np.ndarray:
    """Motion frame indices (F,) sampled at ``rate_hz``: every k-th frame with k = motion
    rate / rate_hz, which must be a positive integer (ValueError otherwise)."""
    step = motion.rate_hz / rate_hz
    k = round(step)
    if k < 1 or abs(step - k) > _RATE_TOLERANCE * step:
        raise FgposerError(
            f"camera rate {rate_hz} Hz: expected a whole fraction of the motion's rate "
            f"{motion.rate_hz:.6g} Hz (motion rate / camera rate = {step:.6g}); resample the "
            f"motion or choose another rate_hz"
        )
    return np.arange(0, motion.n_frames, k)


def _pixel_noise(correlated: np.ndarray, white: np.ndarray, noise: KeypointNoise
                 ) -> np.ndarray:
    """Unit-variance pixel noise (F, K, 2) from two standard normal draws of that shape: an
    AR(1) process over frames (at the camera's ``noise.rate_hz``) from ``correlated`` plus the
    white share from ``white``."""
    if noise.noise_tau_s <= 0:
        return correlated
    share = noise.noise_white_share
    tau_frames = noise.noise_tau_s * noise.rate_hz
    return (np.sqrt(1.0 - share) * ar1_unit_noise(correlated, tau_frames, 0)
            + np.sqrt(share) * white)


def _person_size_px(uv_px: np.ndarray, in_view: np.ndarray) -> np.ndarray:
    """(F,) px: sqrt of the area of the box around the in-view pixels (F, K, 2); 0 for
    frames with fewer than two keypoints in view."""
    mask = in_view[..., None]
    extent = (np.max(np.where(mask, uv_px, -np.inf), axis=1)
              - np.min(np.where(mask, uv_px, np.inf), axis=1))  # (F, 2)
    enough = in_view.sum(axis=1) >= 2
    return np.where(enough, np.sqrt(np.prod(np.where(enough[:, None], extent, 0.0), -1)), 0.0)


def simulate_keypoints(
    motion: Motion,
    camera: Camera,
    layout: str,
    noise: KeypointNoise,
    rng: np.random.Generator,
) -> tuple[KeypointTrack, KeypointSimTruth]:
    """Detections of ``layout``'s keypoints of ``motion`` in ``camera`` (module docstring).

    Returns the track (times are the motion's, at noise.rate_hz; pixels in the camera's
    distorted image; conf 0 and NaN pixels where nothing was detected) and the truth.
    """
    if layout not in LAYOUTS:
        raise FgposerError(f"unknown keypoint layout {layout!r}; expected one of "
                         f"{sorted(LAYOUTS)}")
    spec = LAYOUTS[layout]
    frames = camera_frames(motion, noise.rate_hz)
    skeleton = motion.skeleton
    full = motion.pose
    pose = Pose(skeleton, full.T_world_pelvis[frames], full.R_world_joint[frames],
                full.p_world_joint[frames], full.dof_axis_world[frames])
    segments, offsets = skeleton.keypoints(layout)
    p_world = pose.points_world(segments, offsets)  # (F, K, 3)
    F, K = p_world.shape[:2]
    uv_true, _ = camera.project(p_world.reshape(-1, 3))
    uv_true = uv_true.reshape(F, K, 2)
    in_view = camera.visible(p_world.reshape(-1, 3)).reshape(F, K)

    capsules = body_capsules(skeleton)
    occluded = self_occluded(camera.position_world, p_world, *capsules.axes_world(pose),
                             *occlusion_model(skeleton, capsules, segments, offsets))

    # draws in a fixed order and shape (module docstring)
    unit_noise = rng.standard_normal((F, K, 2))
    unit_conf = rng.standard_normal((F, K))
    outlier_u, jump_u, jump_angle_u = rng.random((3, F, K))
    swap_u = rng.random(F)
    miss_u = rng.random((F, K))
    no_detection_u = rng.random(F)
    white_noise = rng.standard_normal((F, K, 2))

    size = _person_size_px(uv_true, in_view)
    kappa = 2.0 * np.asarray(spec.oks_sigma)
    sigma = noise.noise_scale * kappa[None, :] * size[:, None]
    sigma = np.where(occluded, noise.occluded_noise_factor * sigma, sigma)
    uv = uv_true + sigma[..., None] * _pixel_noise(unit_noise, white_noise, noise)
    visible_conf = noise.conf_visible_mean + noise.conf_visible_std * unit_conf
    conf = np.where(occluded,
                    noise.conf_occluded_mean + noise.conf_occluded_std * unit_conf, visible_conf)

    no_detection = no_detection_u < noise.no_detection_rate
    missed = (miss_u < noise.miss_rate) & in_view & ~no_detection[:, None]
    detected = in_view & ~missed & ~no_detection[:, None]
    outlier = (outlier_u < noise.outlier_rate) & detected
    jump = noise.outlier_jump_scale * size[:, None] * jump_u
    angle = 2.0 * np.pi * jump_angle_u
    uv = np.where(outlier[..., None],
                  uv + jump[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1), uv)
    conf = np.where(outlier, visible_conf, conf)
    conf = np.where(detected, np.clip(conf, CONF_MIN, 1.0), 0.0)
    uv = np.where(detected[..., None], uv, np.nan)

    perm = swap_permutation(layout)
    swapped = (swap_u < noise.swap_rate) & detected.any(axis=1)
    uv[swapped] = uv[swapped][:, perm]
    conf[swapped] = conf[swapped][:, perm]

    track = KeypointTrack(layout=layout, names=spec.names, t_s=motion.t_s[frames],
                          uv_px=uv, conf=conf)
    truth = KeypointSimTruth(
        layout=layout, motion_frame=frames, uv_true_px=uv_true, in_view=in_view,
        occluded=occluded, person_size_px=size, sigma_px=sigma, outlier=outlier,
        missed=missed, swapped=swapped, no_detection=no_detection, swap_perm=perm,
    )
    return track, truth
