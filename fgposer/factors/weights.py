"""Weights of every cost term, loaded from ``configs/factors.toml``.

The paper's per-frame cost (Eq. 2) is E = E_O + lambda_ROM E_ROM + lambda_P E_P + lambda_G E_G
with Cauchy losses log(1 + x) inside E_ROM, E_P and E_G. The paper does not say in which
units its angles, pixels and metres enter those logs, so each robust term has an explicit
``scale`` (the unit its residual is measured in inside the log); the lambdas default to the
paper's TPE-tuned values (lambda_ROM = 0.01, lambda_P = 5e-4, lambda_G = 5e-3; its Sec. 4.2).
The window's temporal terms (beyond the paper) have Gaussian sigmas and a Cauchy k.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fgposer.config import ConfigTable, config_path, dataclass_from_table, load_config


@dataclass(frozen=True)
class OrientationWeights:
    """E_O (Eq. 3): lambda * sum_i |R_meas_i - R_i|_F^2 (no robust loss, as in the paper)."""

    enabled: bool = True
    lam: float = 1.0


@dataclass(frozen=True)
class RomWeights:
    """E_ROM (Eqs. 4-5): lambda * sum_dof log(1 + (violation / scale)^2)."""

    enabled: bool = True
    lam: float = 0.01
    scale_deg: float = 1.0


@dataclass(frozen=True)
class KeypointWeights:
    """E_P (Eqs. 6-8): lambda * sum_k log(1 + w_k c_k |uv_meas - uv|^2 / scale^2), and the
    adaptive biweight w_k = exp(-d^2 / (2 s^2 kappa^2)) if d < beta s kappa else 0."""

    enabled: bool = True
    lam: float = 5e-4
    scale_px: float = 1.0
    adaptive: bool = True  # False: w_k = 1 (the paper's F(full, w_p = 1))
    biweight_s_px: float = 140.0
    biweight_beta: float = 2.0
    min_conf: float = 0.05  # detections below this confidence are dropped


@dataclass(frozen=True)
class ContactWeights:
    """E_G (Eq. 9): lambda * sum_g log(1 + c_g w_g delta_g |p_ankle - P_g|^2 / scale^2), with
    c_g = min(1, beta_G / (|a_g| + eps)) from the foot IMU's gravity-free acceleration."""

    enabled: bool = True
    lam: float = 5e-3
    scale_m: float = 0.01
    beta_g_m_s2: float = 5.0
    epsilon_m_s2: float = 1e-6
    min_ray_angle_deg: float = 2.0  # rays closer to horizontal than this are dropped


@dataclass(frozen=True)
class SmoothnessWeights:
    """Joint-angle second difference (q[t+1] - 2 q[t] + q[t-1]) / dt^2 ~ N(0, sigma^2)."""

    enabled: bool = True
    sigma_rad_s2: float = 400.0


@dataclass(frozen=True)
class ImuAccelerationWeights:
    """Sensor position second difference = R_world_sensor f + g, Cauchy per sensor."""

    enabled: bool = True
    sigma_m_s2: float = 2.0
    cauchy_k: float = 2.0
    # which sensors' accelerations enter: "pelvis" (the root alone: a factor on three root
    # poses, no forward kinematics), "trunk" (pelvis and spine) or "all"
    sensors: str = "trunk"

    def __post_init__(self) -> None:
        if self.sensors not in ACCELERATION_SENSORS:
            raise ValueError(f"sensors: expected one of {', '.join(ACCELERATION_SENSORS)}, "
                             f"got {self.sensors!r}")


ACCELERATION_SENSORS = ("pelvis", "trunk", "all")


@dataclass(frozen=True)
class PosePriorWeights:
    """lam/2 |U_k^T (q - mu_k) / scale|^2, the mixture's most likely component k (see
    fgposer.body.pose_prior); ``file`` a prior file, empty for the shipped one."""

    enabled: bool = False
    lam: float = 1.0
    scale: float = 1.0
    file: str = ""

    def __post_init__(self) -> None:
        if self.file and not Path(self.file).is_file():
            raise ValueError(f"file: no pose prior file {self.file!r} (expected a .npz "
                             f"written by tools/fit_pose_prior.py, or \"\" for the shipped one)")
        if self.scale <= 0:
            raise ValueError(f"scale: expected a factor > 0, got {self.scale}")


@dataclass(frozen=True)
class StationaryContactWeights:
    """A sole point in contact does not move between frames (sigma per frame), Cauchy."""

    enabled: bool = True
    sigma_m: float = 0.003
    cauchy_k: float = 3.0


@dataclass(frozen=True)
class FloorWeights:
    """A sole point in contact is at z = 0 (sigma), Cauchy."""

    enabled: bool = True
    sigma_m: float = 0.01
    cauchy_k: float = 3.0


@dataclass(frozen=True)
class AnchorWeights:
    """IMU-only reference: the contact foot's sole point held at the previous estimate."""

    enabled: bool = False
    sigma_m: float = 0.005
    cauchy_k: float = 3.0


@dataclass(frozen=True)
class PriorWeights:
    """Weak regularisers that keep every solve well posed (not cost terms of the paper):
    each frame's root and joint angles near the prediction (per-frame backend), and the
    root's frame-to-frame motion (fixed-lag backend)."""

    root_sigma_rad: float = 1.0
    root_sigma_m: float = 1.0
    angles_sigma_rad: float = 1.0


@dataclass(frozen=True, init=False)
class FactorWeights:
    """Every cost term's weights, by term name (the terms of ``fgposer.factors.registry``,
    each with its weights dataclass and its defaults), and the priors. ``W.keypoints`` is the
    keypoints term's weights; ``FactorWeights(keypoints=KeypointWeights(lam=1e-3))`` overrides
    one term and keeps the defaults of the others."""

    terms: dict[str, Any]
    prior: PriorWeights

    def __init__(self, prior: PriorWeights | None = None, terms: Mapping | None = None,
                 **by_name: Any):
        from fgposer.factors import registry  # the terms import this module

        known = {t.name: t.weights for t in registry.terms()}
        given = {**(terms or {}), **by_name}
        unknown = sorted(set(given) - set(known))
        if unknown:
            raise TypeError(f"FactorWeights: no cost term {', '.join(unknown)}; the terms are "
                            f"{', '.join(known)}")
        object.__setattr__(self, "terms", {name: given[name] if name in given else cls()
                                           for name, cls in known.items()})
        object.__setattr__(self, "prior", prior if prior is not None else PriorWeights())

    def __getattr__(self, name: str) -> Any:
        terms = self.__dict__.get("terms")
        if terms is not None and name in terms:
            return terms[name]
        raise AttributeError(f"FactorWeights has no term {name!r}")


def factor_weights_from_dict(doc: Mapping | ConfigTable, where: str = "factor weights",
                             base: FactorWeights | None = None) -> FactorWeights:
    """FactorWeights from a dict of tables (as in configs/factors.toml: one ``[<term>]`` table
    per term of the registry, and ``[prior]``), or from a
    :class:`~fgposer.config.ConfigTable` (e.g. a preset's ``[terms]``). Keys left out keep
    ``base``'s values (default: the dataclass defaults). Unknown tables or keys, a wrong kind or
    a negative number raise ConfigError naming ``where`` (the file), the table and the key."""
    from fgposer.factors import registry

    table = doc if isinstance(doc, ConfigTable) else ConfigTable(doc, where)
    base = base if base is not None else FactorWeights()
    terms = dict(base.terms)
    for term in registry.terms():
        sub = table.table(term.name, None)
        if sub is not None:
            terms[term.name] = dataclass_from_table(term.weights, sub, base=terms[term.name])
    sub = table.table("prior", None)
    prior = dataclass_from_table(PriorWeights, sub, base=base.prior) if sub is not None \
        else base.prior
    table.finish()
    return FactorWeights(prior=prior, terms=terms)


def load_factor_weights(path: str | Path | None = None,
                        base: FactorWeights | None = None) -> FactorWeights:
    """Load weights from a TOML file (the shipped configs/factors.toml by default); keys the
    file leaves out keep ``base``'s values (default: the dataclass defaults)."""
    path = Path(path) if path is not None else config_path("factors.toml")
    return factor_weights_from_dict(load_config(path), base=base)
