"""2D keypoint detection from video: MoveNet and BlazePose on ONNX Runtime (models never
downloaded; see :mod:`fgposer.detect.models` and tools/build_models.md)."""

from fgposer.detect.blazepose import BlazePose
from fgposer.detect.models import find_models_dir, model_path
from fgposer.detect.movenet import MoveNet
from fgposer.detect.video import detect_video

# the detectors `fgposer detect --model` offers: name -> factory(models_dir)
DETECTORS = {
    "movenet-lightning": lambda models_dir=None: MoveNet("lightning", models_dir=models_dir),
    "movenet-thunder": lambda models_dir=None: MoveNet("thunder", models_dir=models_dir),
    "blazepose-full": lambda models_dir=None: BlazePose("full", models_dir=models_dir),
    "blazepose-lite": lambda models_dir=None: BlazePose("lite", models_dir=models_dir),
}

# the keypoint layout each gives (fgposer.body.keypoints.LAYOUTS)
DETECTOR_LAYOUTS = {"movenet-lightning": "coco17", "movenet-thunder": "coco17",
                    "blazepose-full": "blazepose33", "blazepose-lite": "blazepose33"}


def make_detector(name: str, models_dir=None):
    """The detector called ``name`` (:data:`DETECTORS`); FgposerError listing them else."""
    from fgposer.errors import FgposerError

    if name not in DETECTORS:
        raise FgposerError(f"--model {name!r}: expected one of {', '.join(DETECTORS)}")
    return DETECTORS[name](models_dir)


__all__ = ["DETECTORS", "DETECTOR_LAYOUTS", "BlazePose", "MoveNet", "detect_video",
           "find_models_dir", "make_detector", "model_path"]
