"""Method presets (``configs/methods/*.toml``): which backend, which terms, which weights.

A preset names the backend ("per-frame" or "fixed-lag"), the solver ("lm" or "lbfgs" per
frame; "isam2" or "batch" for the window), the lag in frames, and ``[terms.<name>]`` tables
that override the shipped weights (configs/factors.toml), e.g. ``enabled = false``. A
``--config`` file (e.g. from ``fgposer tune``) overrides the preset's weights in turn.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from fgposer.config import config_path, load_toml
from fgposer.factors.weights import FactorWeights, factor_weights_from_dict

METHODS = ("imu-only", "no-contact", "full-w1", "full", "fixed-lag")
BACKENDS = {"per-frame": ("lm", "lbfgs"), "fixed-lag": ("isam2", "batch")}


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
    weights: FactorWeights = field(default_factory=FactorWeights)

    @property
    def temporal(self) -> bool:
        return self.backend == "fixed-lag"


def _merge(base: dict, override: dict) -> dict:
    out = {k: dict(v) for k, v in base.items()}
    for table, values in override.items():
        out.setdefault(table, {}).update(values)
    return out


def load_method(name_or_path: str | Path, config: str | Path | None = None,
                lag: int | None = None) -> MethodConfig:
    """A method preset by name (``full``) or path, with an optional weights file on top."""
    path = Path(name_or_path)
    if not path.suffix:
        if str(name_or_path) not in METHODS:
            raise ValueError(f"unknown method {name_or_path!r}; expected one of "
                             f"{', '.join(METHODS)} or a method TOML file")
        path = config_path(f"methods/{name_or_path}.toml")
    doc = load_toml(path)
    known = {"name", "backend", "solver", "lag", "max_iterations", "relative_tolerance",
             "relinearize_threshold", "updates_per_frame", "terms"}
    unknown = set(doc) - known
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)}; expected some of "
                         f"{sorted(known)}")
    backend = doc.get("backend", "per-frame")
    if backend not in BACKENDS:
        raise ValueError(f"{path}: backend: expected one of {list(BACKENDS)}, got {backend!r}")
    solver = doc.get("solver", BACKENDS[backend][0])
    if solver not in BACKENDS[backend]:
        raise ValueError(f"{path}: solver: expected one of {BACKENDS[backend]} for the "
                         f"{backend} backend, got {solver!r}")
    tables = _merge(load_toml(config_path("factors.toml")), doc.get("terms", {}))
    if config is not None:
        tables = _merge(tables, load_toml(config))
    weights = factor_weights_from_dict(tables, f"{path} [terms]")
    method = MethodConfig(
        name=str(doc.get("name", path.stem)), backend=backend, solver=solver,
        lag=int(doc.get("lag", 10)), max_iterations=int(doc.get("max_iterations", 20)),
        relative_tolerance=float(doc.get("relative_tolerance", 1e-3)),
        relinearize_threshold=float(doc.get("relinearize_threshold", 0.01)),
        updates_per_frame=int(doc.get("updates_per_frame", 2)), weights=weights)
    if lag is not None:
        method = replace(method, lag=int(lag))
    if method.lag < 1:
        raise ValueError(f"lag: expected at least 1 frame, got {method.lag}")
    return method
