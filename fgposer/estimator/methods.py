"""Method presets (``configs/methods/*.toml``): which backend, which terms, which weights.

A preset names the backend ("per-frame" or "fixed-lag"), the solver ("lm" or "lbfgs" per
frame; "isam2" or "batch" for the window), the lag in frames, and ``[terms.<name>]`` tables
that override the shipped weights (configs/factors.toml), e.g. ``enabled = false``. A
``--config`` file (e.g. from ``fgposer tune``) overrides the preset's weights in turn.

The presets are the files found in configs/methods/ (:func:`available_methods`): a new preset
is a new file there, nothing else to change.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from fgposer.config import available_configs, load_config, shipped_config
from fgposer.errors import FgposerError
from fgposer.factors.weights import FactorWeights, factor_weights_from_dict, load_factor_weights

BACKENDS = {"per-frame": ("lm", "lbfgs"), "fixed-lag": ("isam2", "batch")}


def available_methods() -> list[str]:
    """Names of the shipped method presets (``configs/methods/*.toml``), sorted."""
    return available_configs("methods")


METHODS = tuple(available_methods())  # the shipped presets, found when this module loads


@dataclass(frozen=True)
class MethodConfig:
    name: str
    backend: str = "per-frame"
    solver: str = "lm"
    lag: int = 10
    max_iterations: int = 20  # per-frame LM / L-BFGS iterations per frame
    relative_tolerance: float = 1e-3  # per-frame LM: stop below this relative cost change
    relinearize_threshold: float = 0.01  # iSAM2
    updates_per_frame: int = 2  # iSAM2 update() calls per new frame
    # the window's correction of the IMU world's heading (fgposer.factors.imu_world_yaw):
    # its prior sigma at the window's start (0: none) and its random walk per sqrt(s)
    imu_world_yaw_sigma_deg: float = 0.0
    imu_world_yaw_drift_deg_per_sqrt_s: float = 0.0
    weights: FactorWeights = field(default_factory=FactorWeights)

    @property
    def temporal(self) -> bool:
        return self.backend == "fixed-lag"


def load_method(name_or_path: str | Path, config: str | Path | None = None,
                lag: int | None = None) -> MethodConfig:
    """A method preset by name (``full``) or path, with an optional weights file on top.

    Weights: the shipped configs/factors.toml, then the preset's ``[terms.<name>]`` tables,
    then ``config`` (tables as in factors.toml). Every file is read strictly: an unknown key,
    a wrong kind or a bad value raises ConfigError naming that file, its table and the key.
    """
    path = shipped_config("methods", name_or_path, "method")
    top = load_config(path)
    defaults = MethodConfig(name="")
    name = top.get("name", str, path.stem)
    backend = top.get("backend", str, defaults.backend, choices=BACKENDS)
    solver = top.get("solver", str, BACKENDS[backend][0])
    if solver not in BACKENDS[backend]:
        allowed = ", ".join(repr(s) for s in BACKENDS[backend])
        top.fail("solver", f"expected one of {allowed} for the {backend} backend, got "
                           f"{solver!r}")
    file_lag = top.get("lag", int, defaults.lag, minimum=1)
    max_iterations = top.get("max_iterations", int, defaults.max_iterations, minimum=1)
    relative_tolerance = top.get("relative_tolerance", float, defaults.relative_tolerance,
                                 minimum=0)
    relinearize_threshold = top.get("relinearize_threshold", float,
                                    defaults.relinearize_threshold, minimum=0)
    updates_per_frame = top.get("updates_per_frame", int, defaults.updates_per_frame,
                                minimum=1)
    yaw_sigma = top.get("imu_world_yaw_sigma_deg", float, defaults.imu_world_yaw_sigma_deg,
                        minimum=0)
    yaw_drift = top.get("imu_world_yaw_drift_deg_per_sqrt_s", float,
                        defaults.imu_world_yaw_drift_deg_per_sqrt_s, minimum=0)
    terms = top.table("terms", None)
    top.finish()
    weights = load_factor_weights()
    if terms is not None:
        weights = factor_weights_from_dict(terms, base=weights)
    if config is not None:
        weights = load_factor_weights(config, base=weights)
    method = MethodConfig(
        name=name, backend=backend, solver=solver, lag=file_lag, max_iterations=max_iterations,
        relative_tolerance=relative_tolerance, relinearize_threshold=relinearize_threshold,
        updates_per_frame=updates_per_frame, imu_world_yaw_sigma_deg=yaw_sigma,
        imu_world_yaw_drift_deg_per_sqrt_s=yaw_drift, weights=weights)
    if lag is not None:
        method = replace(method, lag=int(lag))
    if method.lag < 1:
        raise FgposerError(f"lag: expected at least 1 frame, got {method.lag}")
    return method
