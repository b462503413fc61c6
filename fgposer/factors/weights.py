"""Weights of every cost term, loaded from ``configs/factors.toml``.

Each term's weights dataclass lives in its module, beside its factors
(``fgposer/factors/<term>.py``); :class:`FactorWeights` gathers them by the terms of
:mod:`fgposer.factors.registry`, and this module keeps only what is no term's: the priors.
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
from fgposer.factors import registry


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
    keypoints term's weights; ``FactorWeights(keypoints=KeypointWeights(lam=1e-3))``
    (``KeypointWeights`` of ``fgposer.factors.keypoints``) overrides one term and keeps the
    defaults of the others."""

    terms: dict[str, Any]
    prior: PriorWeights

    def __init__(self, prior: PriorWeights | None = None, terms: Mapping | None = None,
                 **by_name: Any):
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
