"""fgposer tune: Optuna's TPE on a tuning split, a resumable study, a config run can take."""

import pytest

from fgposer.bench import Sequence
from fgposer.estimator.methods import load_method

optuna = pytest.importorskip("optuna", reason="fgposer tune needs optuna (the tune extra)")


@pytest.mark.slow  # three Optuna trials, each a bench run of a 6 s walk: ~30 s
def test_two_trials_write_weights_that_run_takes(tmp_path):
    from fgposer.tune import tune, write_weights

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
    from fgposer.tune import plot_convergence

    png = plot_convergence(storage, "t", tmp_path / "convergence.png")
    assert png.stat().st_size > 1000


def test_the_split_is_real_motion_disjoint_from_everything_reported(bvh_dir, tmp_path):
    from fgposer.bench import suite
    from fgposer.tune import TUNING_CLIPS, search_space, tuning_split

    reported = suite(bvh_dir.parent)
    reported_names = {s.name for s in reported}
    reported_files = {s.motion for s in reported if not s.motion.startswith("walk:")}
    split = tuning_split(data_dir=bvh_dir.parent)
    assert all(s.seed != 1 for s in split)
    assert not reported_names & {s.name for s in split}
    assert not reported_files & {s.motion for s in split}
    if (bvh_dir.parent / "bvh-train").is_dir():
        clips = [s for s in split if not s.motion.startswith("walk:")]
        assert [c.motion.split("/")[-1][:-4] for c in clips] == list(TUNING_CLIPS)
        assert all("/bvh-train/" in c.motion for c in clips)
    # without bvh-train/: procedural walks of their own seeds
    walks = tuning_split(data_dir=tmp_path)
    assert walks and all(s.motion.startswith("walk:") and s.seed != 1 for s in walks)
    assert len(tuning_split(quick=True, data_dir=tmp_path)) == 2
    # a window also searches its own terms
    assert {t for t, *_ in search_space("fixed-lag")} >= {"smoothness", "pose_prior"}
    assert {t for t, *_ in search_space("full")} == {"rom", "keypoints", "contact"}
