"""Run a single-person keypoint detector over a video file and return a KeypointTrack."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from fgposer.body.keypoints import KeypointLayout
from fgposer.errors import FgposerError, MissingFileError
from fgposer.recording import KeypointTrack


class Detector(Protocol):
    """What :func:`detect_video` needs: a layout and ``detect(frame_bgr) -> (uv_px, conf)``."""

    layout: KeypointLayout

    def detect(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


def detect_video(path: str | os.PathLike[str], detector: Detector,
                 progress: Callable[[int, int], object] | None = None,
                 max_frames: int | None = None, min_conf: float = 0.05) -> KeypointTrack:
    """Detect the person's keypoints in every frame of a video.

    Args:
        path: a video file OpenCV can read; frame times come from its fps.
        detector: a :class:`~fgposer.detect.movenet.MoveNet` (layout coco17) or
            :class:`~fgposer.detect.blazepose.BlazePose` (layout blazepose33); its tracking
            state is reset first when it has a ``reset`` method.
        progress: called as ``progress(frames_done, frames_total)`` after each frame
            (``frames_total`` is 0 when the container does not say).
        max_frames: stop after this many frames.
        min_conf: keypoints with a lower confidence are stored as missing (conf 0, NaN uv).

    Returns:
        a KeypointTrack with t_s (F,) = frame index / fps, s; uv_px (F, K, 2) in image pixels
        (u right, v down); conf (F, K).

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: OpenCV cannot open or decode it, or it reports no frame rate.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"video {path} not found")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise FgposerError(f"video {path}: OpenCV cannot open this file (not a video, or "
                             f"an unsupported codec)")
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        if not np.isfinite(fps) or fps <= 0:
            raise FgposerError(f"video {path}: no frame rate in the file (CAP_PROP_FPS = {fps})")
        total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        if max_frames is not None:
            total = min(total, max_frames) if total > 0 else max_frames
        if hasattr(detector, "reset"):
            detector.reset()
        uvs, confs = [], []
        while max_frames is None or len(uvs) < max_frames:
            ok, frame = cap.read()
            if not ok:
                break
            uv_px, conf = detector.detect(frame)
            uvs.append(np.asarray(uv_px, float))
            confs.append(np.asarray(conf, float))
            if progress is not None:
                progress(len(uvs), total)
    finally:
        cap.release()
    if not uvs:
        raise FgposerError(f"video {path}: no frame could be decoded")
    uv_px, conf = np.stack(uvs), np.clip(np.stack(confs), 0.0, 1.0)
    missing = (conf < min_conf) | ~np.isfinite(uv_px).all(axis=-1)
    conf[missing] = 0.0
    uv_px[missing] = np.nan
    layout = detector.layout
    return KeypointTrack(layout=layout.name, names=layout.names,
                         t_s=np.arange(len(uvs)) / fps, uv_px=uv_px, conf=conf,
                         video=str(path.resolve()), video_offset_s=0.0)
