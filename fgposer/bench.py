"""``fgposer bench``: the paper's Table 1 on our real-motion bench, from one command.

Every sequence (the procedural walks and every CMU clip in ../shared/data/bvh) is simulated
with a fixed seed and the realistic profile, 13 IMUs and N cameras, calibrated once and run
by every method: ``imu-only``, ``no-contact``, ``full-w1``, ``full`` and ``fixed-lag`` at lags
5, 10 and 20 (online and smoothed). Sequences run in parallel processes (gtsam holds the
GIL), or on any ``concurrent.futures`` executor such as a Dask cluster's (:func:`dask_client`),
and each (sequence, methods, config) result is cached as JSON, so a rerun after a change
recomputes only what the change touched.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import fgposer
from fgposer.errors import FgposerError

if TYPE_CHECKING:
    from distributed import Client

METHOD_ROWS = (("imu-only", None), ("no-contact", None), ("full-w1", None), ("full", None),
               ("fixed-lag", 5), ("fixed-lag", 10), ("fixed-lag", 20))
QUICK_ROWS = (("imu-only", None), ("full", None), ("fixed-lag", 10))


@dataclass(frozen=True)
class Sequence:
    """One simulated sequence of the suite."""

    name: str
    motion: str  # "walk:<path>:<seconds>" or a BVH path
    seed: int = 1
    cameras: int = 1
    sensors: str = "totalcapture13"
    noise: str = "realistic"
    methods: tuple[tuple[str, int | None], ...] = METHOD_ROWS
    weights: str | None = None  # a weights TOML for every method (e.g. from fgposer tune)
    series: bool = False  # also keep per-frame and per-joint errors (for the plots)
    drop_sensors: tuple[str, ...] = ()  # sensors taken off the layout (fewer-IMU runs)
    unit_m: float | None = None  # metres per BVH length unit (None: told from the height)

    def key(self) -> str:
        """Cache key: the spec, the weights file's content and fgposer's version."""
        spec = asdict(self)
        if self.weights:
            spec["weights_text"] = Path(self.weights).read_text()
        if not self.noise.isidentifier():  # a profile file: its content, not its name
            spec["noise_text"] = Path(self.noise).read_text() if Path(self.noise).is_file() \
                else self.noise
        spec["version"] = fgposer.__version__
        spec["configs"] = _configs_digest()  # shipped weights, presets, profiles, layouts
        return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()


def _configs_digest() -> str:
    from fgposer.config import config_path

    root = config_path("factors.toml").parent
    digest = hashlib.sha256()  # the pose prior's npz too
    for path in sorted([*root.rglob("*.toml"), *root.rglob("*.npz")]):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def suite(data_dir: str | Path = "../shared/data", quick: bool = False, cameras: int = 1,
          seed: int = 1) -> list[Sequence]:
    """The benchmark's sequences: the walks and every BVH clip (``quick``: a short walk and
    two short clips, three methods)."""
    rows = QUICK_ROWS if quick else METHOD_ROWS
    if quick:
        seqs = [Sequence("walk-circle-20s", "walk:circle:20", seed, cameras, methods=rows)]
    else:
        seqs = [Sequence("walk-circle-60s", "walk:circle:60", seed, cameras, methods=rows),
                Sequence("walk-figure8-40s", "walk:figure8:40", seed, cameras, methods=rows)]
    folder = Path(data_dir) / "bvh"
    clips = sorted(folder.glob("*.bvh")) if folder.is_dir() else []
    if quick:
        clips = [c for c in clips if c.stem in ("walk_normal_cmu16_15", "run_jog_cmu16_36")]
    seqs += [Sequence(c.stem, str(c), seed, cameras, methods=rows) for c in clips]
    return seqs


def _motion(seq: Sequence):
    from fgposer.pipeline import load_motion
    from fgposer.sim.walk import WalkParams

    if seq.motion.startswith("walk:"):
        _, path, seconds = seq.motion.split(":")
        return load_motion("walk", walk=WalkParams(path=path, duration_s=float(seconds)))[0]
    return load_motion(seq.motion, unit_m=seq.unit_m)[0]


def run_sequence(seq: Sequence) -> dict:
    """Simulate one sequence, calibrate once, run every method: a JSON-able result."""
    from fgposer.estimator.methods import load_method
    from fgposer.estimator.results import metrics
    from fgposer.imu import load_sensor_layout
    from fgposer.pipeline import estimate_methods
    from fgposer.sim.cameras import cameras_for_motion
    from fgposer.sim.noise import load_noise_profile
    from fgposer.sim.simulate import simulate

    motion = _motion(seq)
    layout = load_sensor_layout(seq.sensors)
    if seq.drop_sensors:
        layout = layout.without(*seq.drop_sensors)
    sim = simulate(motion, layout, cameras_for_motion(motion, seq.cameras),
                   load_noise_profile(seq.noise), seq.seed)
    out = {"sequence": seq.name, "duration_s": motion.duration_s, "methods": {},
           "imus": len(layout)}
    methods = [load_method(name, config=seq.weights, lag=lag) for name, lag in seq.methods]
    estimates, calibration = estimate_methods(sim.recording, methods, motion.skeleton)
    for (name, lag), est in zip(seq.methods, estimates, strict=True):
        label = name if lag is None else f"{name} L{lag}"
        out["methods"][label] = doc = metrics(est, sim.recording)
        if seq.series:
            from fgposer.estimator.results import truth_frames
            from fgposer.metrics import evaluate

            idx = truth_frames(sim.recording, est.t_s)
            m = evaluate(motion.skeleton, est.T_online, est.q_online,
                         sim.recording.truth.T_world_pelvis[idx],
                         sim.recording.truth.joint_angles[idx],
                         list(sim.recording.sensor_segments().values()), 60.0)
            doc["per_frame_mpjpe_cm"] = np.round(m.per_frame_mpjpe_cm, 2).tolist()
            doc["per_joint_mpjpe_cm"] = {k: round(float(v), 2)
                                         for k, v in m.per_joint_mpjpe_cm.items()}
            doc["t_s"] = np.round(est.t_s, 4).tolist()
    out["clock_offset_ms"] = 1e3 * calibration.clock_offset_s
    return out


@dataclass
class BenchResult:
    results: list[dict] = field(default_factory=list)

    def table(self, key: str, label: str, digits: int = 1, truth: str | None = None) -> str:
        """Markdown: rows = methods (and smoothed), columns = sequences and the mean;
        ``truth``: a first row of the true motion's value of that key (e.g. its jitter)."""
        names = [r["sequence"] for r in self.results]
        rows: dict[str, list[float]] = {}
        if truth is not None:
            rows["truth"] = [float(next((d["online"].get(truth, np.nan)
                                         for d in r["methods"].values() if "online" in d),
                                        np.nan)) for r in self.results]
        for r in self.results:
            for method, doc in r["methods"].items():
                for part in ("online", "smoothed"):
                    if part not in doc:
                        continue
                    row = method if part == "online" else f"{method} smoothed"
                    rows.setdefault(row, [np.nan] * len(names))
                    rows[row][names.index(r["sequence"])] = doc[part][key]
        head = f"| {label} | " + " | ".join(names) + " | mean |\n"
        head += "| --- " * (len(names) + 2) + "|\n"
        lines = [f"| {row} | " + " | ".join(_cell(v, digits) for v in vals)
                 + f" | {_cell(np.nanmean(vals) if np.isfinite(vals).any() else np.nan, digits)}"
                 " |" for row, vals in rows.items()]
        return head + "\n".join(lines) + "\n"

    def contact_table(self) -> str:
        """Markdown: each method's contact state against the truth's contacts (the feet
        the window holds down; for the per-frame methods, the lower foot their
        ground-contact term acts on), precision / recall per sequence."""
        names = [r["sequence"] for r in self.results]
        rows: dict[str, list[str]] = {}
        means: dict[str, list[list[float]]] = {}
        for r in self.results:
            for method, doc in r["methods"].items():
                c = doc.get("contact")
                if c is None:
                    continue
                scores = c if method.startswith("fixed-lag") else c["paper"]
                rows.setdefault(method, ["-"] * len(names))
                rows[method][names.index(r["sequence"])] = (
                    f"{_cell(scores['precision'], 2)} / {_cell(scores['recall'], 2)}")
                means.setdefault(method, []).append(
                    [np.nan if scores[k] is None else scores[k] for k in ("precision",
                                                                          "recall")])
        head = "| method | " + " | ".join(names) + " | mean |\n" + "| --- " * (len(names) + 2) \
            + "|\n"
        lines = []
        for method, cells in rows.items():
            table = np.array(means[method])
            p, rc = (_cell(np.nanmean(col) if np.isfinite(col).any() else np.nan, 2)
                     for col in table.T)
            lines.append(f"| {method} | " + " | ".join(cells) + f" | {p} / {rc} |")
        return head + "\n".join(lines) + "\n"

    def speed_table(self) -> str:
        per: dict[str, list[tuple[float, float]]] = {}
        for r in self.results:
            for method, doc in r["methods"].items():
                s = doc["speed"]
                per.setdefault(method, []).append((s["ms_per_frame_median"],
                                                   s["ms_per_frame_p95"]))
        lines = ["| method | ms/frame median | ms/frame p95 | frames/s |",
                 "| --- | --- | --- | --- |"]
        for method, vals in per.items():
            med = float(np.median([v[0] for v in vals]))
            p95 = float(np.median([v[1] for v in vals]))
            lines.append(f"| {method} | {med:.2f} | {p95:.2f} | {1e3 / med:.0f} |")
        return "\n".join(lines) + "\n"

    def markdown(self) -> str:
        return "\n".join([
            "### Global MPJPE (cm, no alignment)\n", self.table("global_mpjpe_cm", "method"),
            "### Orientation error of the IMU bones (deg)\n",
            self.table("orientation_error_deg", "method", 2),
            "### Root-aligned MPJPE (cm)\n", self.table("root_aligned_mpjpe_cm", "method"),
            "### Jitter (m/s^3; truth: the true motion's own)\n",
            self.table("jitter_m_s3", "method", 0, truth="jitter_true_m_s3"),
            "### Contact against the truth's (precision / recall)\n", self.contact_table(),
            "### Speed (median over sequences)\n", self.speed_table()])


def _cell(value, digits: int) -> str:
    """A table cell: the number, or "-" where there is none."""
    return "-" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def _for_worker(seq: Sequence) -> Sequence:
    """The sequence with every file it names as an absolute path: a worker resolves relative
    paths against its own working folder (a Dask worker's is wherever it was started)."""
    def absolute(path: str) -> str:
        return str(Path(path).resolve())

    return replace(seq,
                   motion=seq.motion if seq.motion.startswith("walk:") else absolute(seq.motion),
                   weights=absolute(seq.weights) if seq.weights else None,
                   noise=absolute(seq.noise) if Path(seq.noise).suffix else seq.noise)


def run_suite(seqs: list[Sequence], cache_dir: str | Path, jobs: int = 2,
              progress: Callable[[int, int], None] | None = None,
              executor: Executor | Client | None = None) -> BenchResult:
    """Run (or read from the cache) every sequence, ``jobs`` local processes at a time, or on
    ``executor``: any ``concurrent.futures.Executor``, or a ``dask.distributed.Client`` (run
    through its ``get_executor()``). The caller keeps ``executor`` open and closes it.

    A sequence's result does not depend on what runs it; its files (BVH clip, weights, noise
    profile) are passed as absolute paths, which must hold on every worker."""
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict] = {}
    todo = []
    for seq in seqs:
        path = cache / f"{seq.key()}.json"
        if path.is_file():
            results[seq.name] = json.loads(path.read_text())
        else:
            todo.append(seq)
    done = len(results)
    if progress:
        progress(done, len(seqs))
    if todo:
        with ExitStack() as stack:
            if executor is None:
                executor = stack.enter_context(
                    ProcessPoolExecutor(max_workers=max(1, min(jobs, len(todo)))))
            elif hasattr(executor, "get_executor"):  # a dask.distributed Client
                # pure=False: a fresh task per call, never a result the cluster still holds
                # for an equal spec whose files have changed since
                executor = executor.get_executor(pure=False)
            futures = {executor.submit(run_sequence, _for_worker(seq)): seq for seq in todo}
            for future in as_completed(futures):
                seq = futures[future]
                result = future.result()
                (cache / f"{seq.key()}.json").write_text(json.dumps(result, indent=1))
                results[seq.name] = result
                done += 1
                if progress:
                    progress(done, len(seqs))
    return BenchResult([results[s.name] for s in seqs])


def _fgposer_version() -> str:
    return fgposer.__version__


def dask_client(address: str, timeout_s: float = 10.0) -> Client:
    """A ``dask.distributed.Client`` on the running scheduler at ``address``
    (``tcp://HOST:8786``), for :func:`run_suite`; use it in a ``with`` (or close it).

    Returns once a worker has joined and every worker runs this fgposer version (a result
    from another version would enter the cache under this one's key). FgposerError, in one
    line, if dask is not installed, nothing answers within ``timeout_s`` seconds, no worker
    joins within ``timeout_s`` more, or a worker lacks fgposer or runs another version."""
    try:
        from distributed import Client
    except ModuleNotFoundError:
        raise FgposerError("a Dask cluster needs dask.distributed: "
                           "pip install 'fgposer[dask]'") from None
    try:
        client = Client(address, timeout=timeout_s)
    except (OSError, ValueError) as err:  # nothing listening; a malformed address
        raise FgposerError(f"Dask scheduler {address!r}: {err}; expected a running "
                           f"`dask scheduler` at an address like tcp://HOST:8786") from None
    try:
        _check_workers(client, address, timeout_s)
    except BaseException:
        client.close()
        raise
    return client


def _check_workers(client: Client, address: str, timeout_s: float) -> None:
    try:
        client.wait_for_workers(1, timeout=timeout_s)
    except TimeoutError:
        raise FgposerError(f"Dask scheduler {address!r}: no worker joined within "
                           f"{timeout_s:g} s; expected `dask worker {address}` running on at "
                           f"least one machine") from None
    for worker, got in client.run(_fgposer_version, on_error="return").items():
        if got != fgposer.__version__:
            found = f"fgposer {got}" if isinstance(got, str) else f"no fgposer ({got})"
            raise FgposerError(f"Dask worker {worker}: {found}; expected fgposer "
                               f"{fgposer.__version__}, as on this machine")


# --------------------------------------------------------------------------- sweeps and plots

IMU_COUNTS = {13: (), 12: ("head",), 10: ("head", "l_upper_arm", "r_upper_arm"),
              8: ("head", "l_upper_arm", "r_upper_arm", "l_thigh", "r_thigh")}
OUTLIER_RATES = (0.0, 0.05, 0.1, 0.2, 0.3)
LAGS = (1, 2, 5, 10, 20)


def sweeps(workdir: str | Path, seed: int = 1, seconds: float = 30.0) -> dict[str, list]:
    """The figure sweeps on a procedural walk: the number of IMUs (13/12/10/8 from the
    TotalCapture layout, the paper's Fig. 4b, and the sparse 6), the keypoint outlier rate,
    and the lag; plus one run with per-frame and per-joint series (Figs. 3a and 4a)."""
    from fgposer.config import config_path, load_toml

    walk = f"walk:circle:{seconds:g}"
    rows = (("imu-only", None), ("full", None), ("fixed-lag", 10))
    out: dict[str, list] = {
        "series": [Sequence(f"series-{seconds:g}s", walk, seed, methods=rows, series=True)],
        "imus": [Sequence(f"imus-{n}", walk, seed, methods=rows[1:], drop_sensors=drop)
                 for n, drop in IMU_COUNTS.items()]
        + [Sequence("imus-6", walk, seed, sensors="sparse6", methods=rows[1:])],
        "lag": [Sequence("lag", walk, seed, methods=tuple(("fixed-lag", L) for L in LAGS))],
    }
    base = load_toml(config_path("noise/realistic.toml"))
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    out["outliers"] = []
    for rate in OUTLIER_RATES:
        doc = {**base, "name": f"realistic-outliers-{rate:g}",
               "keypoints": {**base["keypoints"], "outlier_rate": rate}}
        import tomli_w

        path = workdir / f"noise-outliers-{rate:g}.toml"
        path.write_text(tomli_w.dumps(doc))
        out["outliers"].append(Sequence(f"outliers-{rate:g}", walk, seed, noise=str(path),
                                        methods=(("full-w1", None),) + rows[1:]))
    return out


def plot_sweeps(results: dict[str, BenchResult], out: str | Path) -> list[Path]:
    """PNG figures: error over time (Fig. 3a), per joint (Fig. 4a), against the number of
    IMUs (Fig. 4b), against the outlier rate, and error and ms per frame against the lag."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        paths.append(out / name)

    series = results["series"].results[0]["methods"]
    fig, ax = plt.subplots(figsize=(8, 3.2))
    for label, doc in series.items():
        ax.plot(doc["t_s"], doc["per_frame_mpjpe_cm"], label=label, lw=1)
    ax.set(xlabel="time (s)", ylabel="global MPJPE (cm)", yscale="log",
           title="Per-frame error (cf. the paper's Fig. 3a)")
    ax.legend()
    save(fig, "error_over_time.png")

    fig, ax = plt.subplots(figsize=(8, 3.5))
    joints = list(next(iter(series.values()))["per_joint_mpjpe_cm"])
    width = 0.8 / len(series)
    for i, (label, doc) in enumerate(series.items()):
        ax.bar(np.arange(len(joints)) + i * width, [doc["per_joint_mpjpe_cm"][j] for j in joints],
               width, label=label)
    ax.set_xticks(np.arange(len(joints)) + 0.4 - width / 2, joints, rotation=60, fontsize=7)
    ax.set(ylabel="MPJPE (cm)", title="Per-joint error (cf. Fig. 4a)")
    ax.legend()
    save(fig, "error_per_joint.png")

    def sweep_plot(key, xs, xlabel, name, title):
        fig, ax = plt.subplots(figsize=(5, 3.2))
        by_method: dict[str, list] = {}
        for r in results[key].results:
            for label, doc in r["methods"].items():
                by_method.setdefault(label, []).append(doc["online"]["global_mpjpe_cm"])
        for label, ys in by_method.items():
            ax.plot(xs, ys, "o-", label=label)
        ax.set(xlabel=xlabel, ylabel="global MPJPE (cm)", title=title)
        ax.legend()
        save(fig, name)

    sweep_plot("imus", [r["imus"] for r in results["imus"].results], "IMUs",
               "error_vs_imus.png", "Error against the number of IMUs (cf. Fig. 4b)")
    sweep_plot("outliers", list(OUTLIER_RATES), "keypoint outlier rate",
               "error_vs_outliers.png", "Error against keypoint outliers")

    lag = results["lag"].results[0]["methods"]
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(LAGS, [lag[f"fixed-lag L{L}"]["online"]["global_mpjpe_cm"] for L in LAGS], "o-",
            label="online")
    ax.plot(LAGS, [lag[f"fixed-lag L{L}"]["smoothed"]["global_mpjpe_cm"] for L in LAGS], "s-",
            label="smoothed")
    ax.set(xlabel="lag (frames)", ylabel="global MPJPE (cm)", title="Fixed-lag: the lag")
    ax2 = ax.twinx()
    ax2.plot(LAGS, [lag[f"fixed-lag L{L}"]["speed"]["ms_per_frame_median"] for L in LAGS],
             "k--", label="ms/frame")
    ax2.set_ylabel("ms per frame (median)")
    ax.legend(loc="upper left")
    save(fig, "lag.png")
    return paths
