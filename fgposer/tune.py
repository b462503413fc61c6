"""``fgposer tune``: the paper tuned its weights with a Tree-structured Parzen Estimator on
scenes outside its test set (its Sec. 4.2). We do the same with Optuna's TPE sampler.

The tuning split is procedural walks with their own seeds, speeds and paths: disjoint from
every sequence ``fgposer bench`` reports (the bench's walks use seed 1 and its clips are the
CMU BVH files). The objective is the mean global MPJPE of the chosen method over the split.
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

# (table, key, low, high): searched log-uniformly, around the paper's values
SEARCH_SPACE = (
    ("rom", "lam", 1e-3, 1e-1),
    ("keypoints", "lam", 5e-5, 5e-3),
    ("contact", "lam", 5e-4, 5e-2),
    ("keypoints", "biweight_s_px", 40.0, 400.0),
)


def tuning_split(quick: bool = False) -> list[Sequence]:
    """Walks that no reported table contains: other seeds, speeds and paths."""
    seqs = [Sequence("tune-figure8-a", "walk:figure8:20", seed=101),
            Sequence("tune-circle-b", "walk:circle:20", seed=102),
            Sequence("tune-straight-c", "walk:straight:20", seed=103)]
    return seqs[:1] if quick else seqs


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

    def objective(trial) -> float:
        params = {f"{t}.{k}": trial.suggest_float(f"{t}.{k}", lo, hi, log=True)
                  for t, k, lo, hi in SEARCH_SPACE}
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


def write_weights(doc: dict, path: str | Path, note: str = "") -> Path:
    path = Path(path)
    header = f"# fgposer tune: {note}\n" if note else ""
    path.write_text(header + tomli_w.dumps(doc))
    return path
