"""A live camera: frames from ``cv2.VideoCapture``, keypoints detected in their own process.

``fgposer live --camera 0|URL|FILE``: a device index, a stream URL (``rtsp://``,
``http://``...) or a video file. The capture and the detector (``fgposer.detect``) run in a
child process, so the solver, which holds the GIL for its whole step, never makes the
camera wait, and the detector never waits for the solver. Each frame's detections come back
over a queue with two times, both on ``time.perf_counter()`` (CLOCK_MONOTONIC on Linux,
shared by the processes and by ``pylsl.local_clock()``):

- ``t_s``, the frame's time: the device's own timestamp when it gives one on that clock
  (V4L2 does), else the wall-clock time at which the frame was read; for a file, its
  nominal time (frame index / fps) from the moment playback started;
- ``arrival_s``, when the frame was read, before the detection: a pose's latency is
  measured from it, so it counts the detection, the queue and the solve.

A file plays at its own rate (``pace``), or as fast as the detector goes. A device runs at
its rate; when the detector is slower, the driver's buffer is kept at one frame so that
the newest frame is detected, not a queue of old ones.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import time
from pathlib import Path

import numpy as np

from fgposer.errors import FgposerError, MissingFileError

# nothing here imports the estimator (gtsam): the child process loads only this module,
# OpenCV and the detector

START_TIMEOUT_S = 30.0  # the child imports OpenCV and ONNX Runtime and opens the device
DEVICE_CLOCK_TOLERANCE_S = 1.0  # a device timestamp this close to perf_counter is on it
MIN_CONF = 0.05  # keypoints below this are missing (conf 0, uv NaN), as in detect_video


def parse_camera_spec(spec: str) -> int | str:
    """``"0"`` -> device 0; a URL (``scheme://...``) as it is; else a video file that must
    exist (MissingFileError)."""
    text = str(spec).strip()
    if text.isdigit():
        return int(text)
    if "://" in text:
        return text
    if not Path(text).is_file():
        raise MissingFileError(f"--camera {spec}: no such video file (expected a device "
                               f"index such as 0, a stream URL or a video file)")
    return text


def _worker(spec: int | str, model: str, models_dir: str | None, pace: bool,
            max_frames: int | None, out: mp.Queue, stop) -> None:
    """The child process: open the capture and the detector, then detect every frame read
    and put ("frame", index, t_s, arrival_s, uv_px, conf) on ``out``; ("opened", ...),
    ("end", frames) and ("error", message) say how it goes."""
    try:
        import cv2

        from fgposer.detect import make_detector

        detector = make_detector(model, models_dir)
        cap = cv2.VideoCapture(spec)
        if not cap.isOpened():
            out.put(("error", f"--camera {spec}: OpenCV cannot open it (no such device, an "
                              f"unreachable URL, or a codec it cannot read)"))
            return
        is_file = isinstance(spec, str) and "://" not in spec
        if not is_file:
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        ok, frame = cap.read()
        if not ok:
            out.put(("error", f"--camera {spec}: opened, but no frame could be read"))
            return
        if is_file and not fps > 0:
            out.put(("error", f"--camera {spec}: the file gives no frame rate"))
            return
        h, w = frame.shape[:2]
        out.put(("opened", fps, w, h, is_file))
        start = time.perf_counter()
        index, clock = 0, "wall"
        while not stop.is_set() and (max_frames is None or index < max_frames):
            if index:
                if is_file and pace:
                    delay = start + index / fps - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                ok, frame = cap.read()
                if not ok:
                    break
            arrival = time.perf_counter()
            if is_file:
                t = start + index / fps
            else:
                device = float(cap.get(cv2.CAP_PROP_POS_MSEC) or 0.0) / 1e3
                if abs(device - arrival) < DEVICE_CLOCK_TOLERANCE_S:
                    t, clock = device, "device"
                else:
                    t = arrival
            uv, conf = detector.detect(frame)
            uv, conf = np.array(uv, dtype=float), np.clip(np.array(conf, dtype=float), 0, 1)
            missing = (conf < MIN_CONF) | ~np.isfinite(uv).all(axis=-1)
            conf[missing], uv[missing] = 0.0, np.nan
            out.put(("frame", index, t, arrival, uv, conf, clock))
            index += 1
        out.put(("end", index))
    except KeyboardInterrupt:
        out.put(("end", -1))
    except Exception as err:  # noqa: BLE001 - sent to the parent, which reports it
        out.put(("error", f"--camera {spec}: {type(err).__name__}: {err}"))


class CameraSource:
    """Keypoints from a camera, detected in a child process (module docstring).

    Args:
        spec: a device index, URL or file (:func:`parse_camera_spec`).
        camera: the camera's name in the setup; its calibration's image size must be the
            capture's (``width_px``, ``height_px``), checked when the capture opens.
        model: a detector of ``fgposer.detect.DETECTORS``.
        pace: play a file at its rate (else as fast as the detector goes).
        max_frames: stop after this many frames.
    """

    def __init__(self, spec: int | str, camera, *, model: str = "movenet-lightning",
                 models_dir: str | None = None, pace: bool = True,
                 max_frames: int | None = None, start_timeout_s: float = START_TIMEOUT_S):
        from fgposer.detect import DETECTORS, find_models_dir

        if model not in DETECTORS:
            raise FgposerError(f"--model {model!r}: expected one of {', '.join(DETECTORS)}")
        find_models_dir(models_dir)  # a missing models folder: said here, not by the child
        self.spec, self.camera = spec, camera.name
        self.counts = {"frames": 0, "detected": 0}
        self.done = False
        self.clock = "wall"
        ctx = mp.get_context("spawn")  # never fork the solver's state into the child
        self._queue = ctx.Queue()
        self._stop = ctx.Event()
        self._proc = ctx.Process(target=_worker, name="fgposer-camera", daemon=True,
                                 args=(spec, model, None if models_dir is None
                                       else str(models_dir), pace, max_frames, self._queue,
                                       self._stop))
        self._proc.start()
        try:
            first = self._queue.get(timeout=start_timeout_s)
        except queue.Empty:
            self.close()
            raise FgposerError(f"--camera {spec}: nothing from the capture within "
                               f"{start_timeout_s:.0f} s") from None
        if first[0] == "error":
            self.close()
            raise FgposerError(first[1])
        _, self.fps, width, height, self.is_file = first
        if (width, height) != (camera.width_px, camera.height_px):
            self.close()
            raise FgposerError(
                f"--camera {spec}: the capture gives {width}x{height} frames, but camera "
                f"{camera.name!r} of the setup is calibrated for "
                f"{camera.width_px}x{camera.height_px}; calibrate this camera at this size")
        self.error: str | None = None

    def poll(self) -> list:
        """The frames detected since the last poll, as ``sources.Sample``s."""
        from fgposer.live.sources import Sample

        out = []
        while True:
            try:
                msg = self._queue.get_nowait()
            except queue.Empty:
                break
            if msg[0] == "frame":
                _, _, t, arrival, uv, conf, self.clock = msg
                self.counts["frames"] += 1
                self.counts["detected"] += int((conf > 0).any())
                out.append(Sample("keypoints", self.camera, t, uv, conf, arrival_s=arrival))
            elif msg[0] == "end":
                self.done = True
            else:  # the camera failed while running: the estimate goes on from the IMUs
                self.error, self.done = msg[1], True
        return out

    def close(self) -> None:
        self._stop.set()
        self._proc.join(timeout=3.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=1.0)

    def __enter__(self) -> CameraSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["CameraSource", "parse_camera_spec"]
