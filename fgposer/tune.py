"""``fgposer tune``: the paper tuned its weights with a Tree-structured Parzen Estimator on
scenes outside its test set (its Sec. 4.2). We do the same with Optuna's TPE sampler.

The tuning split is real motion that no reported table contains: CMU trials from
``bvh-train/`` (the iClone conversion of subjects 5 and 7: walks and dance; not the climbing
clips, whose feet hang in the air, nor the uneven terrain, whose floor is not a plane), with a
procedural walk of its own seed; without ``bvh-train/`` it falls back to three procedural
walks. ``fgposer bench`` reports ``bvh/`` and walks of seed 1, so the split is disjoint from
every reported sequence. The objective is the mean online global MPJPE of the chosen method.
A method with a window also searches its temporal terms' sigmas and the pose prior's weight.
The study lives in any Optuna storage (a local SQLite file by default), so several machines
can work on one study; the best weights are written as a TOML that ``fgposer run --config``
and ``fgposer bench --config`` take.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import tomli_w

from fgposer.bench import Sequence, run_sequence
from fgposer.factors import registry

TUNING_CLIPS = ("walk_cmu07_01", "slow_walk_cmu07_05", "brisk_walk_cmu07_12",
                "dance_sideways_steps_pirouette_cmu05_11", "dance_small_jetes_pirouette_cmu05_13",
                "dance_glissade_devant_glissade_derriere_cmu05_10")


def tuning_split(quick: bool = False, data_dir: str | Path = "../shared/data") -> list[Sequence]:
    """The tuning sequences: :data:`TUNING_CLIPS` from ``<data_dir>/bvh-train`` and a walk of
    its own seed, or (without bvh-train/) three procedural walks of other seeds, speeds and
    paths. ``quick``: two of them."""
    folder = Path(data_dir) / "bvh-train"
    clips = [folder / f"{name}.bvh" for name in TUNING_CLIPS]
    if all(c.is_file() for c in clips):
        seqs = [Sequence(f"tune-{c.stem}", str(c), seed=101) for c in clips]
        seqs.append(Sequence("tune-figure8-a", "walk:figure8:20", seed=101))
    else:
        seqs = [Sequence("tune-figure8-a", "walk:figure8:20", seed=101),
                Sequence("tune-circle-b", "walk:circle:20", seed=102),
                Sequence("tune-straight-c", "walk:straight:20", seed=103)]
    return seqs[:2] if quick else seqs


def search_space(method: str) -> tuple[tuple[str, str, float, float], ...]:
    """The weights searched for ``method``, (term, key, low, high) each, searched
    log-uniformly: what each term of the registry says it tunes (``Term.tuned``: the paper's
    lambdas, around its values), and the window's terms' too for a method with a window. The
    paper's weights come first, then the window's, each in the registry's order."""
    from fgposer.estimator.methods import load_method

    temporal = load_method(method).temporal
    tuned = [(term.name, t) for term in registry.terms() for t in term.tuned]
    return tuple((name, t.key, t.low, t.high)
                 for window in (False, True) if temporal or not window
                 for name, t in tuned if t.window == window)


def _weights_doc(params: dict[str, float]) -> dict:
    doc: dict[str, dict] = {}
    for name, value in params.items():
        table, key = name.split(".")
        doc.setdefault(table, {})[key] = float(value)
    return doc


def tune(method: str, split: list[Sequence], n_trials: int, storage: str,
         study_name: str, seed: int = 0, workdir: str | Path = ".",
         progress: Callable[[int, int], None] | None = None) -> tuple[dict, float, int]:
    """Run (or continue) the study; return (best weights doc, best mean MPJPE cm, trials)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    study = optuna.create_study(study_name=study_name, storage=storage, direction="minimize",
                                sampler=optuna.samplers.TPESampler(seed=seed),
                                load_if_exists=True)

    space = search_space(method)

    def objective(trial) -> float:
        params = {f"{t}.{k}": trial.suggest_float(f"{t}.{k}", lo, hi, log=True)
                  for t, k, lo, hi in space}
        path = workdir / f"trial-{trial.number}.toml"
        path.write_text(tomli_w.dumps(_weights_doc(params)))
        errors = []
        for seq in split:
            spec = Sequence(seq.name, seq.motion, seq.seed, seq.cameras, seq.sensors,
                            seq.noise, ((method, None),), str(path))
            result = run_sequence(spec)
            errors.append(result["methods"][method]["online"]["global_mpjpe_cm"])
        return float(np.mean(errors))

    done = [0]

    def callback(study, trial) -> None:
        done[0] += 1
        if progress:
            progress(done[0], n_trials)

    study.optimize(objective, n_trials=n_trials, callbacks=[callback])
    return _weights_doc(study.best_params), float(study.best_value), len(study.trials)


def plot_convergence(storage: str, study_name: str, path: str | Path) -> Path:
    """Each trial's objective and the best so far against the trial number, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna

    study = optuna.load_study(study_name=study_name, storage=storage)
    trials = [t for t in study.trials if t.value is not None]
    number = [t.number for t in trials]
    value = np.array([t.value for t in trials])
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    ax.plot(number, value, ".", color="0.6", label="trial")
    ax.plot(number, np.minimum.accumulate(value), "-", color="C0", label="best so far")
    ax.set(xlabel="trial", ylabel="mean online global MPJPE (cm)",
           title=f"TPE convergence: study {study_name!r}")
    ax.legend(loc="upper right", frameon=False)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def write_weights(doc: dict, path: str | Path, note: str = "") -> Path:
    path = Path(path)
    header = f"# fgposer tune: {note}\n" if note else ""
    path.write_text(header + tomli_w.dumps(doc))
    return path
