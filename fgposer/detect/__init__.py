"""2D keypoint detection from video: MoveNet and BlazePose on ONNX Runtime (models never
downloaded; see :mod:`fgposer.detect.models` and tools/build_models.md)."""

from fgposer.detect.blazepose import BlazePose
from fgposer.detect.models import find_models_dir, model_path
from fgposer.detect.movenet import MoveNet
from fgposer.detect.video import detect_video

__all__ = ["BlazePose", "MoveNet", "detect_video", "find_models_dir", "model_path"]
