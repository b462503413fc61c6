"""docs/extending.md's example term, added by adding it: one module-like object and one entry
in the registry give it weights (defaults, the weights files, a method preset), a cost per
frame, a frames.csv column and a place in the timeline's plots."""

from __future__ import annotations

import csv
from dataclasses import dataclass

import gtsam
import numpy as np
import pytest

from fgposer.estimator.methods import load_method
from fgposer.estimator.results import write_estimate
from fgposer.estimator.run import Estimator
from fgposer.factors import X, registry
from fgposer.factors.frame import custom_factor
from fgposer.factors.robust import robust_rows
from fgposer.factors.term import FrameContext, Term, one
from fgposer.factors.weights import FactorWeights, factor_weights_from_dict
from fgposer.imu import load_sensor_layout
from fgposer.sim.cameras import cameras_for_motion
from fgposer.sim.noise import load_noise_profile
from fgposer.sim.simulate import simulate
from fgposer.sim.walk import WalkParams, make_walk


@dataclass(frozen=True)
class PelvisHeightWeights:
    enabled: bool = False
    height_m: float = 0.95
    sigma_m: float = 0.05
    cauchy_k: float = 3.0


def pelvis_height_residual(T: np.ndarray, height_m: float):
    r = np.array([[T[2, 3] - height_m]])
    J = np.zeros((1, 1, 6))
    J[0, 0, 3:] = T[2, :3]
    return r, [J]


def _build(ctx: FrameContext) -> list:
    w = ctx.weights.pelvis_height
    if not w.enabled:
        return []

    def evaluate(values: gtsam.Values, linearize: bool):
        r, J = pelvis_height_residual(values.atPose3(X(ctx.f)).matrix(), w.height_m)
        return robust_rows(r, J if linearize else None, 1.0 / w.sigma_m, w.cauchy_k)

    return one(custom_factor([X(ctx.f)], [6], 1, evaluate, "pelvis height"))


TERM = Term("pelvis_height", PelvisHeightWeights, _build, "the pelvis near standing height")


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setattr(registry, "TERMS", registry.TERMS + (TERM,))
    return TERM


def test_residual_jacobian_is_the_numerical_one():
    rng = np.random.default_rng(3)
    T = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.normal(size=3))
    _, (J,) = pelvis_height_residual(T.matrix(), 0.9)
    numeric = np.zeros(6)
    for i in range(6):
        d = np.zeros(6)
        d[i] = 1e-6
        up = pelvis_height_residual(T.retract(d).matrix(), 0.9)[0]
        down = pelvis_height_residual(T.retract(-d).matrix(), 0.9)[0]
        numeric[i] = (up - down).item() / 2e-6
    np.testing.assert_allclose(J[0, 0], numeric, atol=1e-6)


def test_a_registered_term_has_weights_from_defaults_files_and_presets(registered, tmp_path):
    assert FactorWeights().pelvis_height == PelvisHeightWeights()
    weights = factor_weights_from_dict({"pelvis_height": {"enabled": True, "sigma_m": 0.02}})
    assert weights.pelvis_height == PelvisHeightWeights(enabled=True, sigma_m=0.02)
    assert weights.keypoints == FactorWeights().keypoints  # the others keep their defaults
    with pytest.raises(ValueError, match=r"bad.toml: \[pelvis_height\].*'sigma'"):
        factor_weights_from_dict({"pelvis_height": {"sigma": 0.02}}, "bad.toml")
    preset = tmp_path / "with-height.toml"
    preset.write_text('backend = "per-frame"\n[terms.pelvis_height]\nenabled = true\n')
    assert load_method(preset).weights.pelvis_height.enabled


def test_a_registered_term_is_built_costed_and_written(registered, tmp_path):
    walk = make_walk(WalkParams(duration_s=6.0))
    sim = simulate(walk, load_sensor_layout("sparse6"), cameras_for_motion(walk, 1),
                   load_noise_profile("clean"), 0)
    preset = tmp_path / "full-height.toml"
    preset.write_text('backend = "per-frame"\n[terms.pelvis_height]\nenabled = true\n'
                      'height_m = 0.5\nsigma_m = 0.01\n')
    est = Estimator(sim.recording, load_method(preset), walk.skeleton).run()
    assert list(est.costs)[-1] == "pelvis_height"
    assert (est.costs["pelvis_height"] > 0).all()
    # the pull towards 0.5 m is felt: the pelvis sits lower than without the term
    plain = Estimator(sim.recording, load_method("full"), walk.skeleton,
                      est.calibration).run()
    assert np.median(est.T_online[:, 2, 3]) < np.median(plain.T_online[:, 2, 3]) - 0.05
    write_estimate(est, sim.recording, tmp_path / "out")
    with (tmp_path / "out" / "frames.csv").open() as fh:
        header = next(csv.reader(fh))
    assert "cost_pelvis_height" in header
