"""fgposer: online 3D human motion capture from body-worn IMUs and one camera.

The public API (imported on first use, so that ``import fgposer`` stays light)::

    import fgposer

    rec = fgposer.load_recording("rec")                     # or fgposer.import_recording(...)
    est = fgposer.Estimator(rec, fgposer.load_method("fixed-lag")).run()
    est.T_online, est.q_online, est.flags                    # per frame

Everything else is reachable through its module; the names below are the stable ones.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fgposer")
except PackageNotFoundError:  # a source checkout that is not installed
    __version__ = "0+unknown"

# public name -> the module that defines it
_API = {
    "FgposerError": "fgposer.errors",
    "Recording": "fgposer.recording", "ImuStream": "fgposer.recording",
    "KeypointTrack": "fgposer.recording", "Subject": "fgposer.recording",
    "GroundTruth": "fgposer.recording",
    "load_recording": "fgposer.recording", "save_recording": "fgposer.recording",
    "import_recording": "fgposer.io.importer",
    "read_openpose": "fgposer.io.openpose", "read_bvh": "fgposer.io.bvh",
    "read_cameras": "fgposer.io.calibration_toml",
    "Camera": "fgposer.camera", "Skeleton": "fgposer.body",
    "load_method": "fgposer.estimator.methods", "MethodConfig": "fgposer.estimator.methods",
    "calibrate": "fgposer.estimator.calibration",
    "Estimator": "fgposer.estimator.run", "Estimate": "fgposer.estimator.run",
    "Flag": "fgposer.flags",
    "metrics": "fgposer.estimator.results", "write_estimate": "fgposer.estimator.results",
    "estimate_methods": "fgposer.pipeline", "load_motion": "fgposer.pipeline",
    "simulate": "fgposer.sim.simulate", "save_simulation": "fgposer.sim.simulate",
    "load_sensor_layout": "fgposer.imu", "load_noise_profile": "fgposer.sim.noise",
    "cameras_for_motion": "fgposer.sim.cameras",
    "write_timeline": "fgposer.viz", "TimelineStream": "fgposer.viz",
    "OnlineEstimator": "fgposer.live.online", "LiveState": "fgposer.live.online",
    "replay": "fgposer.live.replay",
}
__all__ = ["__version__", *_API]


def __getattr__(name: str):
    if name in _API:
        value = getattr(import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fgposer' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
