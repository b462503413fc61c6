"""MediaPipe BlazePose (detector + GHUM landmarks) on ONNX Runtime, two-stage as in MediaPipe.

Pipeline per frame: when no region of interest (ROI) is tracked, the person detector runs on
the whole image letterboxed to 224x224 ([-1, 1] floats); its best detection's first two
keypoints c (hip centre) and e (a point beyond the head that encodes size and rotation) give
a square ROI of side 2 |e - c| 1.25 rotated by pi/2 - atan2(-(e_y - c_y), e_x - c_x). The ROI
is cropped to 256x256 ([0, 1] floats) with ``cv2.warpAffine``; the landmark model returns 39
landmarks (x, y, z, visibility, presence) in crop pixels, the last six auxiliary. The next
frame's ROI comes from auxiliary landmarks 33 (centre) and 34 (alignment point) by the same
formula; the detector reruns only when the pose-presence score drops below a threshold.
"""

from __future__ import annotations

import math
import os

import cv2
import numpy as np

from fgposer.body.keypoints import BLAZEPOSE33
from fgposer.detect.models import model_path
from fgposer.detect.movenet import check_frame, make_session

DETECTOR_SIZE = 224
LANDMARK_SIZE = 256
ROI_SCALE = 1.25


def ssd_anchors(input_size: int = DETECTOR_SIZE, strides: tuple[int, ...] = (8, 16, 32, 32, 32),
                anchors_per_layer: int = 2) -> np.ndarray:
    """SSD anchor centres as MediaPipe's pose_detection graph makes them (fixed anchor size).

    Layers that share a stride share one feature map; each contributes ``anchors_per_layer``
    anchors per cell (aspect ratio 1 and the interpolated scale), centres offset by 0.5 cell.

    Returns:
        (N, 2) anchor centres (x, y) normalised to the detector input (2254 for the defaults);
        anchor width and height are 1.
    """
    out = []
    layer = 0
    while layer < len(strides):
        last = layer
        while last < len(strides) and strides[last] == strides[layer]:
            last += 1
        n_per_cell = anchors_per_layer * (last - layer)
        cells = math.ceil(input_size / strides[layer])
        ys, xs = np.meshgrid((np.arange(cells) + 0.5) / cells, (np.arange(cells) + 0.5) / cells,
                             indexing="ij")
        centres = np.stack([xs.ravel(), ys.ravel()], axis=1)
        out.append(np.repeat(centres, n_per_cell, axis=0))
        layer = last
    return np.concatenate(out)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(np.asarray(x, np.float64), -100.0, 100.0)))


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """IoU of one (4,) box against (N, 4) boxes, all (x0, y0, x1, y1)."""
    lo = np.maximum(box[:2], boxes[:, :2])
    hi = np.minimum(box[2:], boxes[:, 2:])
    inter = np.prod(np.clip(hi - lo, 0.0, None), axis=1)
    area = np.prod(box[2:] - box[:2]) + np.prod(boxes[:, 2:] - boxes[:, :2], axis=1)
    return inter / np.maximum(area - inter, 1e-12)


def weighted_nms(boxes: np.ndarray, keypoints: np.ndarray, scores: np.ndarray,
                 iou_threshold: float = 0.3) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """MediaPipe's weighted non-maximum suppression.

    Args:
        boxes: (N, 4) (x0, y0, x1, y1); keypoints: (N, 4, 2); scores: (N,) in [0, 1].

    Returns:
        detections best first, each (box (4,), keypoints (4, 2), score): the score-weighted
        mean of every candidate overlapping the best remaining one by more than the threshold.
    """
    order = np.argsort(-scores)
    out = []
    while order.size:
        overlap = _iou(boxes[order[0]], boxes[order]) > iou_threshold
        group = order[overlap]
        w = scores[group] / scores[group].sum()
        out.append((w @ boxes[group], np.tensordot(w, keypoints[group], axes=1),
                    float(scores[order[0]])))
        order = order[~overlap]
    return out


def roi_from_points(c: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, float, float]:
    """A rotated square ROI from a centre point and an alignment point (MediaPipe's recipe).

    Args:
        c: (2,) centre (u, v), image pixels; e: (2,) alignment point, image pixels.

    Returns:
        centre (2,) px, side px (2 |e - c| 1.25) and rotation rad
        (pi/2 - atan2(-(e_v - c_v), e_u - c_u), wrapped to [-pi, pi)); a positive rotation
        turns the ROI's up direction towards +u.
    """
    side = 2.0 * float(np.linalg.norm(e - c)) * ROI_SCALE
    rotation = math.pi / 2 - math.atan2(-(e[1] - c[1]), e[0] - c[0])
    rotation = (rotation + math.pi) % (2 * math.pi) - math.pi
    return np.asarray(c, float), side, rotation


def roi_image_A_crop(centre: np.ndarray, side: float, rotation: float,
                     size: int = LANDMARK_SIZE) -> np.ndarray:
    """The (2, 3) affine map from crop pixels to image pixels of a rotated square ROI."""
    s = side / size
    cos, sin = math.cos(rotation) * s, math.sin(rotation) * s
    lin = np.array([[cos, -sin], [sin, cos]])
    return np.hstack([lin, (centre - lin @ np.array([size / 2, size / 2]))[:, None]])


class BlazePose:
    """BlazePose GHUM 33-landmark detector for one person, tracked across video frames.

    Args:
        landmarks: ``"full"``, ``"lite"`` or a path to a landmark ``.onnx`` model.
        detector: ``"pose_detection"`` or a path to the detector ``.onnx`` model.
        models_dir: the models folder (else ``$FGPOSER_MODELS``, else ../shared/models).
        intra_op_num_threads: ONNX Runtime threads per call.
        min_detection_score: detector candidates below this score are dropped.
        min_presence: the landmark model's pose-presence score below which tracking is lost
            (the detector reruns on the same frame).
        tile_below: below this whole-image detection score, a wide image is also searched
            in square tiles (see :meth:`find_person`).
        track: reuse the previous frame's landmarks for the ROI (call :meth:`reset` between
            videos).
    """

    layout = BLAZEPOSE33

    def __init__(self, landmarks: str | os.PathLike[str] = "full", *,
                 detector: str | os.PathLike[str] = "pose_detection",
                 models_dir: str | os.PathLike[str] | None = None,
                 intra_op_num_threads: int = 1, min_detection_score: float = 0.5,
                 min_presence: float = 0.5, tile_below: float = 0.8,
                 track: bool = True) -> None:
        name = str(landmarks)
        key = f"pose_landmark_{name}" if name in ("full", "lite") else name
        self.landmark_path = model_path(key, models_dir)
        self.detector_path = model_path(str(detector), models_dir)
        self._det = make_session(self.detector_path, intra_op_num_threads)
        self._lmk = make_session(self.landmark_path, intra_op_num_threads)
        self._det_input = self._det.get_inputs()[0].name
        self._lmk_input = self._lmk.get_inputs()[0].name
        self._anchors = ssd_anchors()
        self.min_detection_score = float(min_detection_score)
        self.min_presence = float(min_presence)
        self.tile_below = float(tile_below)
        self.track = track
        self._roi: tuple[np.ndarray, float, float] | None = None
        self.detector_runs = 0
        self.last_presence = 0.0

    def reset(self) -> None:
        """Forget the tracked ROI: the next frame runs the detector."""
        self._roi = None

    def find_person(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, float] | None:
        """The best person detection on the whole image or, in a wide image, on a square tile.

        A person that fills little of a wide frame is tiny once letterboxed to 224 px, so
        when the whole image gives no confident detection (score < ``tile_below``) the
        detector also runs on overlapping squares of side min(H, W) along the long axis.

        Returns:
            (box (4,) px, keypoints (4, 2) px, score) in full-image pixels, or None.
        """
        found = self.detect_person(frame_bgr)
        best = found[0] if found else None
        h, w = frame_bgr.shape[:2]
        if (best is None or best[2] < self.tile_below) and max(h, w) > 1.2 * min(h, w):
            side, long = min(h, w), max(h, w)
            n = math.ceil(long / side) + 1
            for start in np.linspace(0, long - side, n).round().astype(int):
                tile = frame_bgr[:, start:start + side] if w > h else \
                    frame_bgr[start:start + side]
                found = self.detect_person(np.ascontiguousarray(tile))
                if found and (best is None or found[0][2] > best[2]):
                    offset = np.array([start, 0.0] if w > h else [0.0, start])
                    box, kp, score = found[0]
                    best = (box + np.tile(offset, 2), kp + offset, score)
        return best

    def detect_person(self, frame_bgr: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """Run the person detector once on the whole (letterboxed) image.

        Args:
            frame_bgr: (H, W, 3) uint8 BGR image.

        Returns:
            detections best first, each (box (4,) (u0, v0, u1, v1) px, keypoints (4, 2)
            (u, v) px, score in [0, 1]); keypoint 0 is the hip centre, 1 the full-body
            alignment point, 2 the shoulder centre, 3 the upper-body alignment point.
        """
        h, w = frame_bgr.shape[:2]
        scale = DETECTOR_SIZE / max(h, w)
        nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
        pad = np.array([(DETECTOR_SIZE - nw) // 2, (DETECTOR_SIZE - nh) // 2], float)
        rgb = cv2.cvtColor(cv2.resize(frame_bgr, (nw, nh), interpolation=cv2.INTER_AREA),
                           cv2.COLOR_BGR2RGB)
        inp = np.zeros((DETECTOR_SIZE, DETECTOR_SIZE, 3), np.float32)
        inp[int(pad[1]):int(pad[1]) + nh, int(pad[0]):int(pad[0]) + nw] = rgb / 127.5 - 1.0
        raw, logits = self._det.run(None, {self._det_input: inp[None]})
        self.detector_runs += 1
        raw, scores = raw[0], _sigmoid(logits[0, :, 0])
        keep = scores >= self.min_detection_score
        if not keep.any():
            return []
        raw, scores, anchors = raw[keep], scores[keep], self._anchors[keep]
        # offsets relative to the anchor centre, in detector-input pixels (scale 224)
        centre = anchors + raw[:, 0:2] / DETECTOR_SIZE
        half = 0.5 * raw[:, 2:4] / DETECTOR_SIZE
        boxes = np.hstack([centre - half, centre + half])
        kps = anchors[:, None, :] + raw[:, 4:12].reshape(-1, 4, 2) / DETECTOR_SIZE

        def to_image(p: np.ndarray) -> np.ndarray:
            return (p * DETECTOR_SIZE - pad) / scale

        out = []
        for box, kp, score in weighted_nms(boxes, kps, scores):
            out.append((to_image(box.reshape(2, 2)).ravel(), to_image(kp), score))
        return out

    def landmarks_in_roi(self, frame_bgr: np.ndarray, roi: tuple[np.ndarray, float, float]
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Run the landmark model on one rotated ROI.

        Returns:
            uv_px (39, 2) in image pixels, visibility (39,) and presence (39,) in [0, 1]
            (sigmoid of the model's logits), and the pose-presence score in [0, 1] (the
            model's ``Identity_1``).
        """
        image_A_crop = roi_image_A_crop(*roi)
        crop = cv2.warpAffine(frame_bgr, image_A_crop, (LANDMARK_SIZE, LANDMARK_SIZE),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
        inp = cv2.cvtColor(crop, cv2.COLOR_BGR2RGB).astype(np.float32)[None] / 255.0
        raw, flag = self._lmk.run(["Identity", "Identity_1"], {self._lmk_input: inp})
        lm = raw.reshape(-1, 5)
        uv_px = lm[:, :2] @ image_A_crop[:, :2].T + image_A_crop[:, 2]
        # the converted model's pose flag is already a probability (about 3e-5 on a black crop)
        presence_pose = float(np.clip(flag.ravel()[0], 0.0, 1.0))
        return uv_px, _sigmoid(lm[:, 3]), _sigmoid(lm[:, 4]), presence_pose

    def detect(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Detect the person's 33 landmarks in one video frame (tracking across calls).

        Args:
            frame_bgr: (H, W, 3) uint8 BGR image (OpenCV's order).

        Returns:
            uv_px (33, 2) in full-image pixels (u right, v down), blazepose33 order
            (``BLAZEPOSE33.names``), and conf (33,) in [0, 1] = the landmark's visibility
            (sigmoid). With no person found, uv_px is NaN and conf 0.
        """
        check_frame(frame_bgr)
        result = None
        if self.track and self._roi is not None:
            result = self.landmarks_in_roi(frame_bgr, self._roi)
            if result[3] < self.min_presence:
                result = None
        if result is None:
            detection = self.find_person(frame_bgr)
            if detection is not None:
                _, kp, _ = detection
                result = self.landmarks_in_roi(frame_bgr, roi_from_points(kp[0], kp[1]))
                if result[3] < self.min_presence:
                    result = None
        if result is None:
            self._roi = None
            self.last_presence = 0.0
            return np.full((33, 2), np.nan), np.zeros(33)
        uv_px, visibility, _, self.last_presence = result
        self._roi = _roi_from_landmarks(uv_px) if self.track else None
        return uv_px[:33].copy(), visibility[:33].astype(float)


def _roi_from_landmarks(uv_px: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The next frame's ROI from landmarks (K, 2) px: auxiliary 33/34 when present."""
    if len(uv_px) >= 35:
        return roi_from_points(uv_px[33], uv_px[34])
    hips = 0.5 * (uv_px[BLAZEPOSE33.index("left_hip")] + uv_px[BLAZEPOSE33.index("right_hip")])
    shoulders = 0.5 * (uv_px[BLAZEPOSE33.index("left_shoulder")]
                       + uv_px[BLAZEPOSE33.index("right_shoulder")])
    # the full-body alignment point lies about 1.9 torso lengths above the hip centre... use
    # the body's extent instead, which needs no such constant
    centre, _, rotation = roi_from_points(hips, shoulders)
    extent = float(np.max(np.ptp(uv_px[:33], axis=0)))
    return centre, extent * ROI_SCALE, rotation
