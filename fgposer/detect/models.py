"""Where the ONNX keypoint models live: an explicit path, ``$FGPOSER_MODELS``, ../shared/models,
and last the package itself, which ships the default model (MoveNet Lightning, Apache-2.0,
``fgposer/detect/bundled/`` with its licence notice), so that ``pip install .`` then
``fgposer detect video.mp4`` works on a machine with nothing else.

Nothing is ever downloaded: a model that is not found raises a ``FileNotFoundError`` that
lists every place searched and points at ``tools/build_models.md``, which explains how to
build the files from registry packages with the standard converters
(``tools/models/make_models.sh``).
"""

from __future__ import annotations

import os
from pathlib import Path

from fgposer.errors import FgposerError, MissingFileError

ENV_VAR = "FGPOSER_MODELS"

# short name -> file name in the models folder
MODEL_FILES: dict[str, str] = {
    "movenet_lightning": "movenet_lightning.onnx",
    "movenet_thunder": "movenet_thunder.onnx",
    "pose_detection": "mp_pose_detection.onnx",
    "pose_landmark_full": "mp_pose_landmark_full.onnx",
    "pose_landmark_lite": "mp_pose_landmark_lite.onnx",
}

_REPO_ROOT = Path(__file__).resolve().parents[2]
BUNDLED_DIR = Path(__file__).resolve().parent / "bundled"  # the default model, shipped


def candidate_dirs(models_dir: str | os.PathLike[str] | None = None) -> list[Path]:
    """The model folders searched, in order of preference.

    Args:
        models_dir: an explicit folder; when given it is the only place searched.

    Returns:
        ``[models_dir]``, or ``[$FGPOSER_MODELS]`` when that variable is set, else
        ``./../shared/models`` (relative to the current directory) and
        ``<repository>/../shared/models``; then, unless ``models_dir`` is given, the
        package's :data:`BUNDLED_DIR` (which holds the default model only).
    """
    if models_dir is not None:
        return [Path(models_dir)]
    env = os.environ.get(ENV_VAR)
    if env:
        return [Path(env), BUNDLED_DIR]
    dirs = [Path.cwd().parent / "shared" / "models", _REPO_ROOT.parent / "shared" / "models",
            BUNDLED_DIR]
    out: list[Path] = []
    for d in dirs:
        if d.resolve() not in [o.resolve() for o in out]:
            out.append(d)
    return out


def find_models_dir(models_dir: str | os.PathLike[str] | None = None) -> Path:
    """The first existing folder of :func:`candidate_dirs`; ``FileNotFoundError`` if none."""
    dirs = candidate_dirs(models_dir)
    for d in dirs:
        if d.is_dir():
            return d
    raise MissingFileError(_not_found("the models folder", dirs))


def model_path(name: str, models_dir: str | os.PathLike[str] | None = None) -> Path:
    """The path of one model file.

    Args:
        name: a key of :data:`MODEL_FILES` (e.g. ``"movenet_lightning"``), or a path to an
            ``.onnx`` file, which is returned as is when it exists.
        models_dir: an explicit models folder (else ``$FGPOSER_MODELS``, else ../shared/models).

    Raises:
        FileNotFoundError: naming every location searched and the build instructions.
        ValueError: for an unknown model name.
    """
    as_path = Path(name)
    if as_path.suffix == ".onnx" or as_path.parent != Path("."):
        if as_path.is_file():
            return as_path
        raise MissingFileError(_not_found(f"model file {name!r}", [as_path]))
    if name not in MODEL_FILES:
        raise FgposerError(f"unknown model {name!r}; expected one of {sorted(MODEL_FILES)} "
                         f"or a path to an .onnx file")
    filename = MODEL_FILES[name]
    dirs = candidate_dirs(models_dir)
    for d in dirs:
        if (d / filename).is_file():
            return d / filename
    return _raise(f"model {filename}", [d / filename for d in dirs])


def _raise(what: str, looked: list[Path]) -> Path:
    raise MissingFileError(_not_found(what, looked))


def _not_found(what: str, looked: list[Path]) -> str:
    where = "\n".join(f"  - {p}" for p in looked)
    return (f"{what} not found; looked in:\n{where}\n"
            f"Set {ENV_VAR} to a folder holding the .onnx files, or pass the path explicitly. "
            f"fgposer never downloads models: build them once as described in "
            f"tools/build_models.md.")
