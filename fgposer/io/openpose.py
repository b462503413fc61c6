"""OpenPose per-frame JSON keypoints (read and write).

OpenPose writes one JSON file per frame, ``{"people": [{"pose_keypoints_2d": [x, y, c, ...]},
...]}``, with (x, y) in px of the distorted image (u right, v down) and c the confidence; an
undetected point is ``0, 0, 0``. Files are ordered by the frame number in their names: the
last group of digits (``Static_cam_01.00003.json`` -> 3, ``video_000000000012_keypoints.json``
-> 12), and ``t_s = frame number / fps``.

Layouts (keypoint order, see :mod:`fgposer.body.keypoints`):

* ``body25``: OpenPose BODY_25, 25 points.
* ``body25b``: OpenPose's experimental BODY_25B (the one Pose2Sim uses), 25 points: 0 Nose,
  1-16 the COCO points left before right (eyes, ears, shoulders, elbows, wrists, hips, knees,
  ankles), 17 Neck, 18 HeadTop (our name ``Head``, as in Pose2Sim), 19-21 left big toe, small
  toe, heel, 22-24 the right ones.
* ``coco18``: OpenPose COCO, 18 points (0 nose, 1 neck, 2-4 right shoulder, elbow, wrist, 5-7
  left ones, 8-10 right hip, knee, ankle, 11-13 left ones, 14 r-eye, 15 l-eye, 16 r-ear,
  17 l-ear). Read into our ``coco17`` by dropping the neck and reordering
  (:data:`COCO17_FROM_COCO18`); written back with the neck missing.
* ``halpe26``: Halpe full-body, 26 points (RTMPose's default in Pose2Sim and Sports2D): the 17
  COCO points, Head, Neck, Hip, then the feet (left before right in each pair).
* ``coco133``: COCO-WholeBody, 133 points (body 17, feet 6, face 68, left and right hand 21
  each). Read into our ``coco23`` (body and feet): the face and hand points are dropped, and
  written back as 133 points with face and hands ``0, 0, 0``.
* ``coco17``, ``blazepose33``: the point count and order of our layouts, as they are.

A file with 25 points is ambiguous between ``body25`` and ``body25b``: pass ``layout``
(Pose2Sim data is ``body25b``); without it ``body25`` is assumed.

Only ``pose_keypoints_2d`` is read; other keys of a person (``face_keypoints_2d``,
``hand_left_keypoints_2d``, ``pose_keypoints_3d``, ... as Pose2Sim writes them) are ignored.
Confidences: RTMPose's SimCC scores are not normalised and reach about 1.1 (open-mmlab/mmpose
issues 2755, 3122), and Pose2Sim writes them unchanged (``save_to_openpose`` in
Pose2Sim/poseEstimation.py), so a c in (1, 2] is read as 1; c < 0 or c > 2 (another scale)
is refused. Pose2Sim also writes ``NaN`` for the points of people its tracker keeps but did not
see: a point with a NaN x, y or c is undetected, and a person with no detected point is dropped.

With several people in a frame, the subject is followed (:func:`follow_subject`, on the points
of our layout) and the bystanders dropped.

The frame rate is not in the files: :func:`video_beside` finds the video a folder was made from
(Pose2Sim, Sports2D and ``fgposer detect`` layouts) and :func:`video_fps` reads its rate.

TRC marker files (Pose2Sim's 3D output): :mod:`fgposer.io.trc`.
"""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from fgposer.body.keypoints import LAYOUTS
from fgposer.errors import FgposerError
from fgposer.recording import KeypointTrack

# Our coco17 keypoint k is OpenPose COCO-18 point COCO17_FROM_COCO18[k].
COCO17_FROM_COCO18 = np.array([0, 15, 14, 17, 16, 5, 2, 6, 3, 7, 4, 11, 8, 12, 9, 13, 10])
COCO18_NECK = 1
# Our coco23 keypoint k is COCO-WholeBody point COCO23_FROM_COCO133[k] (body, then feet).
COCO23_FROM_COCO133 = np.arange(23)
# Layout read into a track -> (number of points in the file, our layout name).
FILE_LAYOUTS: dict[str, tuple[int, str]] = {
    "body25": (25, "body25"),
    "body25b": (25, "body25b"),
    "coco18": (18, "coco17"),
    "coco17": (17, "coco17"),
    "blazepose33": (33, "blazepose33"),
    "halpe26": (26, "halpe26"),
    "coco133": (133, "coco23"),
}
# Layout assumed from the point count when none is given (25 is ambiguous, see module doc).
LAYOUT_FROM_COUNT = {25: "body25", 18: "coco18", 17: "coco17", 33: "blazepose33",
                     26: "halpe26", 133: "coco133"}
# Our keypoint k is file point OURS_FROM_FILE[layout][k], for the file layouts that differ.
OURS_FROM_FILE = {"coco18": COCO17_FROM_COCO18, "coco133": COCO23_FROM_COCO133}
# Confidences in (1, MAX_CONF] are read as 1 (RTMPose's unnormalised scores, module doc).
MAX_CONF = 2.0
# Video files looked for by video_beside, in order of preference.
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
# Sports2D 0.3 named its JSON folders <video stem>_<model>_json (detect_pose.py).
SPORTS2D_03_MODELS = ("BODY_25", "BODY_25B", "BODY_135", "BLAZEPOSE")
# Largest frame-to-frame change of the subject's keypoints, in box sizes (see follow_subject).
DEFAULT_MAX_JUMP = 1.0
DEFAULT_FPS = 60.0


class OpenPoseError(FgposerError):
    """A malformed OpenPose JSON or TRC file; the message names the file."""


# --------------------------------------------------------------------------- JSON reading


def frame_number(path: str | os.PathLike) -> int:
    """The frame number in a file's name: its last group of digits (before ``.json``)."""
    digits = re.findall(r"\d+", Path(path).name.removesuffix(".json"))
    if not digits:
        raise OpenPoseError(f"{path}: expected a frame number in the file name, found no digits")
    return int(digits[-1])


def _json_files(source: str | os.PathLike | Sequence[str | os.PathLike]) -> list[Path]:
    if isinstance(source, (str, os.PathLike)):
        folder = Path(source)
        if not folder.is_dir():
            raise OpenPoseError(f"{folder}: expected a folder of OpenPose .json files")
        files = list(folder.glob("*.json"))
        if not files:
            raise OpenPoseError(f"{folder}: expected OpenPose .json files, found none")
    else:
        files = [Path(f) for f in source]
        if not files:
            raise OpenPoseError("expected at least one OpenPose .json file, got an empty list")
    numbered = sorted((frame_number(f), f) for f in files)
    for (n0, f0), (n1, f1) in zip(numbered, numbered[1:], strict=False):
        if n0 == n1:
            raise OpenPoseError(f"{f1}: frame number {n1} already used by {f0}")
    return [f for _, f in numbered]


def _read_people(path: Path) -> list[np.ndarray]:
    """The people of one file: a list of (N, 3) arrays (x px, y px, c), N as in the file.

    Undetected points (c = 0 or any NaN) are ``0, 0, 0``, c above 1 is clipped to 1 (module
    doc) and people with no detected point are left out."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # ValueError: bad UTF-8 or JSON, a 4300-digit integer
        raise OpenPoseError(f"{path}: cannot read as JSON ({exc})") from None
    people = doc.get("people") if isinstance(doc, dict) else None
    if not isinstance(people, list):
        raise OpenPoseError(f"{path}: expected an object with a 'people' list")
    out = []
    for i, person in enumerate(people):
        values = person.get("pose_keypoints_2d") if isinstance(person, dict) else None
        if not isinstance(values, list) or len(values) % 3:
            raise OpenPoseError(
                f"{path}: people[{i}]: expected 'pose_keypoints_2d' as a list of "
                f"x, y, c triplets, got {values!r:.80}"
            )
        try:
            points = np.array(values, dtype=float).reshape(-1, 3)
        except (TypeError, ValueError, OverflowError):  # OverflowError: 1e400 as an integer
            raise OpenPoseError(
                f"{path}: people[{i}]: expected numbers in 'pose_keypoints_2d'"
            ) from None
        points[np.isnan(points).any(axis=1)] = 0.0
        c = points[:, 2]
        if not np.all(np.isfinite(points)) or np.any((c < 0) | (c > MAX_CONF)):
            raise OpenPoseError(
                f"{path}: people[{i}]: expected finite x, y (or NaN) and confidences in "
                f"[0, 1] (up to {MAX_CONF} read as 1)"
            )
        points[c > 1, 2] = 1.0
        points[c == 0] = 0.0
        if np.any(c > 0):
            out.append(points)
    return out


def _box_size(uv_px: np.ndarray, seen: np.ndarray) -> float:
    """Larger side (px) of the box around the seen keypoints; 0 if fewer than two."""
    if seen.sum() < 2:
        return 0.0
    extent = uv_px[seen].max(axis=0) - uv_px[seen].min(axis=0)
    return float(extent.max())


def follow_subject(
    people: Sequence[Sequence[np.ndarray]],
    initial_uv_px: ArrayLike | None = None,
    max_jump: float = DEFAULT_MAX_JUMP,
) -> list[int | None]:
    """Index of the subject among each frame's people (None where the subject is absent).

    ``people[f]`` lists frame f's people as (K, 3) arrays (u px, v px, c), c = 0 if unseen.
    In the first frame with anyone seen the subject is the person with the largest box (larger
    side of the box around its seen keypoints) or, given ``initial_uv_px`` (2,) px, the one
    whose box centre is nearest to it; a person with no seen keypoint is never chosen. In each
    later frame it is the person closest to the subject's last detection: median distance over
    the keypoints seen in both, divided by the last detection's box size. Nobody within
    ``max_jump`` box sizes (or no keypoint in common) means the subject is absent from that
    frame.
    """
    start = None if initial_uv_px is None else np.asarray(initial_uv_px, dtype=float)
    chosen: list[int | None] = []
    previous: np.ndarray | None = None
    for frame in people:
        pick = None
        if frame and previous is None:
            scores = []
            for p in frame:
                seen = p[:, 2] > 0
                if not seen.any():
                    scores.append(math.inf)
                elif start is None:
                    scores.append(-_box_size(p[:, :2], seen))
                else:
                    box = p[seen, :2]
                    centre = 0.5 * (box.min(axis=0) + box.max(axis=0))
                    scores.append(float(np.linalg.norm(centre - start)))
            if any(s < math.inf for s in scores):
                pick = int(np.argmin(scores))
        elif frame:
            seen_prev = previous[:, 2] > 0
            size = max(_box_size(previous[:, :2], seen_prev), 1.0)
            best = math.inf
            for i, p in enumerate(frame):
                common = seen_prev & (p[:, 2] > 0)
                if not common.any():
                    continue
                d = np.median(np.linalg.norm(p[common, :2] - previous[common, :2], axis=1))
                if d / size < best:
                    pick, best = i, d / size
            if best > max_jump:
                pick = None
        chosen.append(pick)
        if pick is not None:
            previous = frame[pick]
    return chosen


def read_openpose(
    source: str | os.PathLike | Sequence[str | os.PathLike],
    layout: str | None = None,
    fps: float = DEFAULT_FPS,
    initial_uv_px: ArrayLike | None = None,
    max_jump: float = DEFAULT_MAX_JUMP,
) -> KeypointTrack:
    """Read OpenPose JSON files (a folder, or a list of files) into the subject's track.

    ``layout`` is one of :data:`FILE_LAYOUTS` (``"body25"``, ``"body25b"``, ``"coco18"``,
    ``"halpe26"``, ``"coco133"``, ...) or None to tell it from the point count
    (:data:`LAYOUT_FROM_COUNT`; 25 points are BODY_25 or BODY_25B as :func:`tell_body25`
    finds). The track's layout is our one
    (``FILE_LAYOUTS[layout][1]``: coco18 -> coco17, coco133 -> coco23). Frames are ordered by
    the frame number n in the file names and timed ``t_s = n / fps`` (fps in Hz; see
    :func:`video_fps`). The subject is chosen and followed as in :func:`follow_subject`
    (``initial_uv_px`` (2,) px, ``max_jump`` in box sizes) on our layout's points. Returns a
    KeypointTrack (uv_px (F, K, 2) px, conf (F, K) in [0, 1]) with uv NaN and conf 0 where
    the point is undetected or the subject absent. Raises OpenPoseError naming the file.
    """
    if not (isinstance(fps, (int, float)) and fps > 0 and math.isfinite(fps)):
        raise OpenPoseError(f"fps: expected a positive frame rate in Hz, got {fps!r}")
    if layout is not None and layout not in FILE_LAYOUTS:
        raise OpenPoseError(
            f"layout: expected one of {', '.join(FILE_LAYOUTS)} or None, got {layout!r}"
        )
    files = _json_files(source)
    people = [_read_people(f) for f in files]
    inferred = layout is None
    n_points = FILE_LAYOUTS[layout][0] if layout is not None else None
    for path, frame in zip(files, people, strict=True):
        for i, p in enumerate(frame):
            if n_points is None:
                if len(p) not in LAYOUT_FROM_COUNT:
                    raise OpenPoseError(
                        f"{path}: people[{i}]: {len(p)} keypoints; expected one of "
                        f"{sorted(LAYOUT_FROM_COUNT)} (or pass layout)"
                    )
                layout, n_points = LAYOUT_FROM_COUNT[len(p)], len(p)
            elif len(p) != n_points:
                raise OpenPoseError(
                    f"{path}: people[{i}]: {len(p)} keypoints; expected {n_points} "
                    f"({layout or LAYOUT_FROM_COUNT[n_points]})"
                )
    if layout is None:
        raise OpenPoseError(
            f"{files[0].parent}: nobody in any of the {len(files)} files, so the layout "
            f"cannot be told from the point count; pass layout"
        )
    if layout == "body25" and inferred:
        layout = tell_body25(people)
    ours = FILE_LAYOUTS[layout][1]
    if layout in OURS_FROM_FILE:
        people = [[p[OURS_FROM_FILE[layout]] for p in frame] for frame in people]
    chosen = follow_subject(people, initial_uv_px, max_jump)
    uvc = np.zeros((len(files), LAYOUTS[ours].n, 3))
    for f, pick in enumerate(chosen):
        if pick is not None:
            uvc[f] = people[f][pick]
    conf = uvc[..., 2]
    uv_px = np.where((conf > 0)[..., None], uvc[..., :2], np.nan)
    t_s = np.array([frame_number(f) for f in files], dtype=float) / fps
    same = np.flatnonzero(np.diff(t_s) <= 0)  # frame numbers beyond 2**53 round together
    if same.size:
        i = int(same[0]) + 1
        raise OpenPoseError(f"{files[i]}: frame number {frame_number(files[i])} gives the time "
                            f"of {files[i - 1].name} ({float(t_s[i])!r} s at {fps} Hz); "
                            f"expected frame numbers below 2**53")
    return KeypointTrack(
        layout=ours, names=LAYOUTS[ours].names, t_s=t_s, uv_px=uv_px, conf=conf
    )


# BODY_25 and BODY_25B both have 25 points. Points 15 and 16 are the eyes in BODY_25 (the top
# of the person) and the ankles in BODY_25B (the bottom), points 11 and 14 the ankles in BODY_25
# and a hip and a knee in BODY_25B: the height of the first pair less that of the second, as a
# fraction of the person's height in the image, is about -0.9 for BODY_25 and +0.3 for BODY_25B
# (measured on the Pose2Sim demo's BODY_25B JSON and on simulated BODY_25 / BODY_25B tracks,
# 5-95 % ranges -0.97..-0.76 and +0.19..+0.47) for anyone upright.
BODY25B_MIN_HEIGHT_DIFF = 0.0


def tell_body25(people: list[list[np.ndarray]]) -> str:
    """"body25" or "body25b" for 25-point people (frames of (25, 3) arrays), from where
    points 11, 14, 15 and 16 sit on the person (see above); "body25", OpenPose's default, when
    the people do not tell (nobody upright, or too few points)."""
    diffs = []
    for frame in people:
        for p in frame:
            seen = p[:, 2] > 0
            if seen.sum() < 8:
                continue
            v = p[:, 1]
            top, bottom = v[seen].min(), v[seen].max()
            first = [k for k in (15, 16) if seen[k]]
            second = [k for k in (11, 14) if seen[k]]
            if bottom <= top or not first or not second:
                continue
            diffs.append((v[first].mean() - v[second].mean()) / (bottom - top))
    if not diffs:
        return "body25"
    median = float(np.median(diffs))
    return "body25b" if median > BODY25B_MIN_HEIGHT_DIFF else "body25"


# --------------------------------------------------------------------------- JSON writing


def write_openpose_json(
    track: KeypointTrack,
    folder: str | os.PathLike,
    stem: str,
    fps: float = DEFAULT_FPS,
    coco18: bool = True,
) -> list[Path]:
    """Write ``track`` as one OpenPose JSON per frame, ``{folder}/{stem}.{n:05d}.json``.

    The frame number is n = t_s * fps (fps in Hz), so :func:`read_openpose` with the same fps
    gives the times back; t_s must lie on that frame grid. A frame with no seen keypoint has
    no person; missing keypoints are written ``0, 0, 0``. A coco17 track is written as
    OpenPose COCO-18 (neck missing) unless ``coco18`` is False; a coco23 track as the 133
    COCO-WholeBody points with face and hands missing (read back as ``coco133``). Other
    layouts (body25, body25b, halpe26, blazepose33) are written in their own order. Returns
    the paths written.
    """
    n_float = np.asarray(track.t_s) * fps
    numbers = np.rint(n_float).astype(int)
    if np.any(np.abs(n_float - numbers) > 1e-3) or np.any(numbers < 0):
        raise FgposerError(
            f"t_s: expected non-negative times on the {fps} Hz frame grid (t_s * fps "
            f"integers), got e.g. t_s[0] * fps = {n_float[0]!r}"
        )
    uvc = np.concatenate([np.nan_to_num(track.uv_px), track.conf[..., None]], axis=-1)
    uvc[track.conf == 0] = 0.0
    file_layout = {"coco17": "coco18" if coco18 else None, "coco23": "coco133"}.get(track.layout)
    if file_layout is not None:
        out = np.zeros((len(uvc), FILE_LAYOUTS[file_layout][0], 3))
        out[:, OURS_FROM_FILE[file_layout]] = uvc
        uvc = out
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    paths = []
    for n, points in zip(numbers, uvc, strict=True):
        people = []
        if np.any(points[:, 2] > 0):
            people.append({"person_id": [-1], "pose_keypoints_2d": points.ravel().tolist()})
        path = root / f"{stem}.{n:05d}.json"
        path.write_text(json.dumps({"version": 1.3, "people": people}), encoding="utf-8")
        paths.append(path)
    return paths


# --------------------------------------------------------------------------- video


def _video_named(folder: Path, stem: str) -> Path | None:
    """The video file ``folder/stem.<suffix>`` (a suffix of VIDEO_SUFFIXES, any case)."""
    if not folder.is_dir():
        return None
    found = {p.suffix.lower(): p for p in folder.iterdir()
             if p.stem == stem and p.suffix.lower() in VIDEO_SUFFIXES and p.is_file()}
    return next((found[s] for s in VIDEO_SUFFIXES if s in found), None)


def _video_in_manifest(manifest: Path) -> Path | None:
    """The ``[meta] video`` of an ``fgposer detect`` recording, if that file exists."""
    try:
        doc = tomllib.loads(manifest.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:  # ValueError: bad UTF-8 or TOML, a 4300-digit integer
        raise OpenPoseError(f"{manifest}: cannot read as TOML ({exc})") from None
    meta = doc.get("meta")
    video = meta.get("video") if isinstance(meta, dict) else None
    if not isinstance(video, str) or not video:
        return None
    # detect stores the path as typed: relative to where it ran, unknown here
    path = Path(video)
    out = manifest.parent.parent
    candidates = [path] if path.is_absolute() else [Path.cwd() / path, out.parent / path,
                                                    out / path]
    return next((c for c in candidates if c.is_file()), None)


def video_beside(json_dir: str | os.PathLike) -> Path | None:
    """The video a folder of OpenPose JSON files was made from, or None if none is found.

    Layouts recognised:

    * Pose2Sim: ``<trial>/pose/<cam>_json/`` from ``<trial>/videos/<cam>.mp4``
      (``Pose2Sim/poseEstimation.py``: ``pose_dir = video.parents[1] / "pose"``).
    * Sports2D, found when the results were written beside the video (its default: both in the
      current folder): 0.3 wrote ``<dir>/<name>_<model>_json/`` (model BODY_25, BODY_25B,
      BODY_135 or BLAZEPOSE) from ``<dir>/<name>.mp4``; its experimental branch of late 2024
      ``<dir>/<name>_Sports2D/<name>_Sports2D_json/``. Released versions from 0.4 on write no
      JSON (a ``_px.trc`` instead).
    * ``fgposer detect``: ``OUT/openpose_json/`` from the video named by ``[meta] video`` in
      ``OUT/recording/recording.toml`` (a relative path is tried from the current folder, from
      OUT's parent and from OUT).

    Any of the suffixes in :data:`VIDEO_SUFFIXES` is accepted. Raises OpenPoseError if
    ``json_dir`` is not a folder or the recording manifest cannot be read.
    """
    folder = Path(json_dir)
    if not folder.is_dir():
        raise OpenPoseError(f"{folder}: expected a folder of OpenPose .json files")
    manifest = folder.parent / "recording" / "recording.toml"
    if folder.name == "openpose_json" and manifest.is_file():
        return _video_in_manifest(manifest)
    if not folder.name.endswith("_json"):
        return None
    stem = folder.name.removesuffix("_json")
    if folder.parent.name == "pose":
        return _video_named(folder.parent.parent / "videos", stem)
    if folder.parent.name.endswith("_Sports2D"):
        return _video_named(folder.parent.parent, folder.parent.name.removesuffix("_Sports2D"))
    for model in SPORTS2D_03_MODELS:
        if stem.endswith(f"_{model}"):
            return _video_named(folder.parent, stem.removesuffix(f"_{model}"))
    return None


def video_fps(path: str | os.PathLike) -> float:
    """The frame rate of a video file, Hz, as OpenCV reads it (``CAP_PROP_FPS``).

    Raises OpenPoseError naming the file when it is missing, cannot be opened, or gives no
    positive frame rate.
    """
    import cv2  # here, so that reading JSON files does not load OpenCV

    path = Path(path)
    if not path.is_file():
        raise OpenPoseError(f"{path}: expected a video file, found none")
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise OpenPoseError(f"{path}: cannot open as a video (OpenCV)")
        fps = float(capture.get(cv2.CAP_PROP_FPS))
    finally:
        capture.release()
    if not (math.isfinite(fps) and fps > 0):
        raise OpenPoseError(f"{path}: no frame rate in the video (OpenCV gives {fps}); pass fps")
    return fps

