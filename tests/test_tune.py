"""fgposer tune: Optuna's TPE on a tuning split, a resumable study, a config run can take."""

import pytest

from fgposer.bench import Sequence
from fgposer.estimator.methods import load_method

optuna = pytest.importorskip("optuna", reason="fgposer tune needs optuna (the tune extra)")


def test_two_trials_write_weights_that_run_takes(tmp_path):
    from fgposer.tune import tune, tuning_split, write_weights

    split = [Sequence("tiny", "walk:circle:6", seed=7)]
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    best, value, trials = tune("full", split, 2, storage, "t", seed=0, workdir=tmp_path)
    assert trials == 2 and value > 0
    assert set(best) == {"rom", "keypoints", "contact"}
    path = write_weights(best, tmp_path / "best.toml", "test")
    method = load_method("full", config=path)
    assert method.weights.keypoints.lam == pytest.approx(best["keypoints"]["lam"])
    # the study resumes where it stopped
    _, _, trials = tune("full", split, 1, storage, "t", seed=0, workdir=tmp_path)
    assert trials == 3
    # the tuning split never reuses a reported sequence
    reported = {"walk-circle-60s", "walk-figure8-40s"}
    assert not reported & {s.name for s in tuning_split()}
    assert all(s.seed != 1 for s in tuning_split())
