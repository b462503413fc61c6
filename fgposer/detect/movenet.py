"""MoveNet SinglePose (Lightning / Thunder v4) on ONNX Runtime, with a tracking crop.

The model sees a square crop resized to 192 (Lightning) or 256 (Thunder) pixels, int32 RGB
0-255, and returns (y, x, score) per COCO-17 keypoint normalised to that square. The first
frame (or any frame after the person is lost) uses the whole image padded to a square; later
frames crop a square around the previous frame's confident keypoints, so that a small person
in a wide frame still fills the model's input.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from fgposer.body.keypoints import COCO17
from fgposer.detect.models import model_path
from fgposer.errors import FgposerError

_INPUT_SIZE = {"lightning": 192, "thunder": 256}


def make_session(path: Path, intra_op_num_threads: int = 1):
    """An ONNX Runtime CPU session for the model at ``path``."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(intra_op_num_threads)
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


def square_crop(image: np.ndarray, box_xyxy: np.ndarray, size: int) -> tuple[np.ndarray, float,
                                                                                np.ndarray]:
    """Crop ``box_xyxy`` from ``image``, pad it (zeros) to a centred square, resize to ``size``.

    Args:
        image: (H, W, 3) uint8 image.
        box_xyxy: (4,) crop box (x0, y0, x1, y1) in image pixels, inside the image.
        size: side of the output square, px.

    Returns:
        crop (size, size, 3) uint8, scale (crop px per image px) and origin (2,) (u, v) of the
        crop's top-left corner in image pixels, so that ``uv_image = origin + uv_crop / scale``.
    """
    h, w = image.shape[:2]
    x0, y0, x1, y1 = (int(round(v)) for v in box_xyxy)
    x0, y0 = max(0, min(x0, w - 1)), max(0, min(y0, h - 1))
    x1, y1 = max(x0 + 1, min(x1, w)), max(y0 + 1, min(y1, h))
    bw, bh = x1 - x0, y1 - y0
    side = max(bw, bh)
    canvas = np.zeros((side, side, 3), np.uint8)
    ox, oy = (side - bw) // 2, (side - bh) // 2
    canvas[oy:oy + bh, ox:ox + bw] = image[y0:y1, x0:x1]
    interp = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
    crop = cv2.resize(canvas, (size, size), interpolation=interp)
    return crop, size / side, np.array([x0 - ox, y0 - oy], float)


class MoveNet:
    """MoveNet SinglePose v4 keypoint detector for one person, COCO-17 order.

    Args:
        model: ``"lightning"``, ``"thunder"`` or a path to a MoveNet ``.onnx`` file (its input
            size is read from the model).
        models_dir: the models folder (else ``$FGPOSER_MODELS``, else ../shared/models).
        intra_op_num_threads: ONNX Runtime threads per call.
        track: crop around the previous frame's keypoints (call :meth:`reset` between videos).
        track_conf: keypoints above this score define the next frame's crop.
        track_min_keypoints: fewer confident keypoints than this -> the next frame uses the
            whole image.
        init_conf: on a whole-image pass, keypoints above this score define a crop that is
            run again at once (a small person is weak in the whole image).
        crop_scale: the crop's side is this many times the confident keypoints' box's long side.
    """

    layout = COCO17

    def __init__(self, model: str | os.PathLike[str] = "lightning", *,
                 models_dir: str | os.PathLike[str] | None = None,
                 intra_op_num_threads: int = 1, track: bool = True, track_conf: float = 0.3,
                 track_min_keypoints: int = 5, init_conf: float = 0.15,
                 crop_scale: float = 1.7) -> None:
        name = str(model)
        key = f"movenet_{name}" if name in _INPUT_SIZE else name
        self.path = model_path(key, models_dir)
        self._session = make_session(self.path, intra_op_num_threads)
        inp = self._session.get_inputs()[0]
        self._input_name = inp.name
        self.input_size = int(inp.shape[1]) if isinstance(inp.shape[1], int) else \
            _INPUT_SIZE.get(name, 192)
        self.track = track
        self.track_conf = float(track_conf)
        self.track_min_keypoints = int(track_min_keypoints)
        self.init_conf = float(init_conf)
        self.crop_scale = float(crop_scale)
        self._box_xyxy: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the tracking crop: the next frame uses the whole image."""
        self._box_xyxy = None

    def infer(self, frame_bgr: np.ndarray, box_xyxy: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """Run the model once on a crop (default: the whole image), without tracking.

        Args:
            frame_bgr: (H, W, 3) uint8 BGR image.
            box_xyxy: (4,) crop box in image pixels, or None for the whole image.

        Returns:
            uv_px (17, 2) (u right, v down) in full-image pixels and conf (17,) in [0, 1]
            (the model's score, also for low-score keypoints).
        """
        h, w = frame_bgr.shape[:2]
        box = np.array([0.0, 0.0, w, h]) if box_xyxy is None else np.asarray(box_xyxy, float)
        crop, scale, origin = square_crop(frame_bgr, box, self.input_size)
        rgb = cv2.cvtColor(crop, cv2.COLOR_BGR2RGB).astype(np.int32)[None]
        out = self._session.run(None, {self._input_name: rgb})[0].reshape(17, 3)
        uv_crop = out[:, [1, 0]] * self.input_size
        uv_px = origin + uv_crop / scale
        conf = np.clip(out[:, 2], 0.0, 1.0).astype(float)
        return uv_px, conf

    def detect(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Detect the person's 17 keypoints in one video frame (tracking across calls).

        Args:
            frame_bgr: (H, W, 3) uint8 BGR image (OpenCV's order).

        Returns:
            uv_px (17, 2) in full-image pixels (u right, v down), COCO-17 order
            (``COCO17.names``), and conf (17,) in [0, 1].
        """
        check_frame(frame_bgr)
        if not self.track:
            return self.infer(frame_bgr)
        hw = frame_bgr.shape[:2]
        if self._box_xyxy is None:
            # whole image first; a person found there is refined at once in its own crop
            uv_px, conf = self.infer(frame_bgr)
            box = self._next_box(uv_px, conf, hw, self.init_conf)
            if box is not None:
                uv_px, conf = self.infer(frame_bgr, box)
        else:
            uv_px, conf = self.infer(frame_bgr, self._box_xyxy)
        self._box_xyxy = self._next_box(uv_px, conf, hw, self.track_conf)
        return uv_px, conf

    def _next_box(self, uv_px: np.ndarray, conf: np.ndarray, hw: tuple[int, int],
                  min_conf: float) -> np.ndarray | None:
        good = conf > min_conf
        if good.sum() < self.track_min_keypoints:
            return None
        h, w = hw
        lo, hi = uv_px[good].min(axis=0), uv_px[good].max(axis=0)
        centre = 0.5 * (lo + hi)
        side = self.crop_scale * max(hi - lo) + 0.05 * max(h, w)
        half = 0.5 * side
        box = np.array([centre[0] - half, centre[1] - half, centre[0] + half, centre[1] + half])
        box = np.clip(box, [0, 0, 0, 0], [w, h, w, h])
        if box[2] - box[0] < 8 or box[3] - box[1] < 8:
            return None
        return box


def check_frame(frame_bgr: np.ndarray) -> None:
    """Raise ValueError unless ``frame_bgr`` is an (H, W, 3) uint8 image (BGR, as OpenCV
    reads video frames); the detectors (MoveNet, BlazePose) check their input with it."""
    if not isinstance(frame_bgr, np.ndarray) or frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
        shape = getattr(frame_bgr, "shape", None)
        raise FgposerError(f"frame_bgr: expected an (H, W, 3) uint8 BGR image, got shape {shape}")
    if frame_bgr.dtype != np.uint8:
        raise FgposerError(f"frame_bgr: expected dtype uint8, got {frame_bgr.dtype}")
