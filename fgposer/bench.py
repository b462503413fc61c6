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

import functools
import hashlib
import json
import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import fgposer
from fgposer.errors import FgposerError
from fgposer.flags import Flag
from fgposer.io.atomic import write_text_atomic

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
    # estimate with the simulator's own body (the old bench's shortcut, which hides every
    # body-proportion error) instead of the one a user's `fgposer run` builds
    true_skeleton: bool = False
    split: str = ""  # the wide suite's split ("bvh", "bvh-train", "walks") and clip name
    clip: str = ""

    def key(self) -> str:
        """Cache key: the spec, the files it reads (clip, weights, noise profile) by content,
        fgposer's version, its shipped configs and its source code."""
        spec = asdict(self)
        if not self.motion.startswith("walk:") and Path(self.motion).is_file():
            spec["motion_sha256"] = hashlib.sha256(Path(self.motion).read_bytes()).hexdigest()
        if self.weights:
            spec["weights_text"] = Path(self.weights).read_text()
        if not self.noise.isidentifier():  # a profile file: its content, not its name
            spec["noise_text"] = Path(self.noise).read_text() if Path(self.noise).is_file() \
                else self.noise
        spec["version"] = fgposer.__version__
        spec["configs"] = _configs_digest()  # shipped weights, presets, profiles, layouts
        spec["source"] = _source_digest()  # an edited estimator is a new result
        return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()


def _configs_digest() -> str:
    from fgposer.config import config_path

    root = config_path("factors.toml").parent
    digest = hashlib.sha256()  # the pose prior's npz too
    for path in sorted([*root.rglob("*.toml"), *root.rglob("*.npz")]):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


@functools.cache
def _source_digest() -> str:
    """The fgposer package's Python source (an editable install changes without a new
    version): a cached result stands only for the code that made it."""
    root = Path(fgposer.__file__).parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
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


# ------------------------------------------------------------------ the wide validation suite

WIDE_ROWS = (("fixed-lag", 10), ("full", None), ("imu-only", None))
WIDE_SENSORS = ("totalcapture13", "sparse6")
WIDE_SEEDS = (1, 2, 3)
WIDE_SPLITS = {"bvh": "data/bvh (reported)", "bvh-train": "bvh-train (the tuning split)",
               "walks": "procedural walks"}
# the five walks: path, seconds, height m, speed m/s, radius m, heading deg (the walk
# generator draws nothing at random; these stand for five walk seeds)
WIDE_WALKS = (("circle", 24, 1.62, 1.10, 2.0, 0), ("figure8", 28, 1.80, 1.30, 2.5, 90),
              ("circle", 20, 1.95, 1.50, 3.0, 200), ("figure8", 30, 1.55, 0.90, 1.8, 300),
              ("circle", 26, 1.72, 1.20, 2.2, 45))


def wide_walks() -> list[tuple[str, str]]:
    """(name, walk spec) of the wide suite's five procedural walks."""
    return [(f"walk{k}-{path}-{seconds}s",
             f"walk:{path}:{seconds}:height_m={height}:speed_m_s={speed}:radius_m={radius}"
             f":heading_deg={heading}")
            for k, (path, seconds, height, speed, radius, heading) in enumerate(WIDE_WALKS, 1)]


def wide_suite(data_dir: str | Path = "../shared/data", seeds=WIDE_SEEDS,
               sensors=WIDE_SENSORS, cameras: int = 1, clips: list[str] | None = None,
               true_skeleton: bool = False) -> list[Sequence]:
    """The wide validation suite (issue 24): every clip of ``<data_dir>/bvh`` and
    ``<data_dir>/bvh-train`` and the five walks, each for every sensor layout and noise seed,
    realistic noise, ``cameras`` cameras, run by fixed-lag (lag 10), ``full`` and
    ``imu-only`` with the body a user's run estimates with. ``clips``: shell patterns
    (fnmatch) of the clip and walk names to keep (all by default)."""
    from fnmatch import fnmatch

    found: list[tuple[str, str, str]] = []  # (split, clip, motion)
    for split in ("bvh", "bvh-train"):
        folder = Path(data_dir) / split
        if folder.is_dir():
            found += [(split, c.stem, str(c)) for c in sorted(folder.glob("*.bvh"))]
    found += [("walks", name, spec) for name, spec in wide_walks()]
    if clips:
        found = [f for f in found if any(fnmatch(f[1], pattern) for pattern in clips)]
    return [Sequence(f"{split}/{clip}/{layout}/seed{seed}", motion, seed, cameras,
                     sensors=layout, methods=WIDE_ROWS, true_skeleton=true_skeleton,
                     split=split, clip=clip)
            for split, clip, motion in found for layout in sensors for seed in seeds]


def _motion(seq: Sequence):
    return _loaded(seq)[0]


def _loaded(seq: Sequence):
    """(motion, the retarget's warnings: none for a walk) of a sequence (a BVH clip: see
    :func:`_clip_motion`)."""
    from fgposer.pipeline import load_motion

    if seq.motion.startswith("walk:"):
        return load_motion("walk", walk=walk_params(seq.motion))[0], ()
    stat = Path(seq.motion).stat()  # a changed file is loaded afresh
    return _clip_motion(seq.motion, seq.unit_m, stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=4)
def _clip_motion(path: str, unit_m: float | None, mtime_ns: int, size: int):
    """A BVH clip read and retargeted, kept for the next sequences of the same clip that
    this process runs (the wide suite runs each clip for 2 layouts x 3 seeds, back to back;
    retargeting is the slow part of a short clip). Motion beyond the range-of-motion table is
    let through (``beyond_rom``: the suite measures the estimator on every clip; its tables
    name those clips); any other refusal raises, and is not kept: it raises again."""
    from fgposer.pipeline import load_motion

    motion, report = load_motion(path, unit_m=unit_m, beyond_rom=True)
    return motion, tuple(report.warnings) if report is not None else ()


def walk_params(motion: str):
    """The ``WalkParams`` of a walk spec ``walk:<path>:<seconds>[:<field>=<value>...]``, e.g.
    ``walk:figure8:28:height_m=1.8:speed_m_s=1.3``; FgposerError naming the spec."""
    from dataclasses import fields

    from fgposer.sim.walk import WalkParams

    _, path, seconds, *extra = motion.split(":")
    names = {f.name for f in fields(WalkParams)} - {"path", "duration_s"}
    kwargs: dict[str, float] = {}
    for item in extra:
        name, _, value = item.partition("=")
        if name not in names:
            raise FgposerError(f"walk spec {motion!r}: {item!r}: expected <field>=<number>, "
                               f"field one of {', '.join(sorted(names))}")
        try:
            kwargs[name] = float(value)
        except ValueError:
            raise FgposerError(f"walk spec {motion!r}: {name}={value!r}: expected a number") \
                from None
    return WalkParams(path=path, duration_s=float(seconds), **kwargs)


def run_sequence(seq: Sequence) -> dict:
    """Simulate one sequence, calibrate once, run every method: a JSON-able result."""
    return _run_on_motion(seq, _motion(seq))


def run_sequence_recorded(seq: Sequence) -> dict:
    """:func:`run_sequence`, with a failure as its result instead of an exception: a clip
    the motion's loading refuses (an FgposerError from reading or retargeting it: the
    retargeter's self-check) is ``"status": "refused"``, any other exception on the way
    ``"status": "error"``; ``"reason"`` says what. A result that ran is ``"status": "ok"``."""
    import traceback

    t0 = time.perf_counter()
    try:
        motion, warnings = _loaded(seq)
    except FgposerError as err:
        return _failed(seq, "refused", str(err))
    except Exception as err:  # noqa: BLE001 - one clip's failure must not end the suite
        return _failed(seq, "error", f"{type(err).__name__}: {err}",
                       traceback.format_exc())
    try:
        out = _run_on_motion(seq, motion)
    except Exception as err:  # noqa: BLE001
        return _failed(seq, "error", f"{type(err).__name__}: {err}", traceback.format_exc())
    return {**out, "status": "ok", "wall_s": time.perf_counter() - t0,
            "motion_warnings": list(warnings)}


def _failed(seq: Sequence, status: str, reason: str, trace: str | None = None) -> dict:
    out = {"sequence": seq.name, "status": status, "reason": reason, "methods": {},
           **_labels(seq)}
    if trace:
        out["traceback"] = trace
    return out


def _labels(seq: Sequence) -> dict:
    """What a wide-suite result is grouped by (its spec, in the result itself)."""
    return {"split": seq.split, "clip": seq.clip or seq.name, "sensors": seq.sensors,
            "seed": seq.seed, "true_skeleton": seq.true_skeleton}


def _run_on_motion(seq: Sequence, motion) -> dict:
    from fgposer.estimator.methods import load_method
    from fgposer.estimator.results import metrics
    from fgposer.imu import load_sensor_layout
    from fgposer.pipeline import estimate_methods
    from fgposer.sim.cameras import cameras_for_motion
    from fgposer.sim.noise import load_noise_profile
    from fgposer.sim.simulate import simulate

    layout = load_sensor_layout(seq.sensors)
    if seq.drop_sensors:
        layout = layout.without(*seq.drop_sensors)
    sim = simulate(motion, layout, cameras_for_motion(motion, seq.cameras),
                   load_noise_profile(seq.noise), seq.seed)
    out = {"sequence": seq.name, "duration_s": motion.duration_s, "methods": {},
           "imus": len(layout), **_labels(seq)}
    methods = [load_method(name, config=seq.weights, lag=lag) for name, lag in seq.methods]
    # the body a user's `fgposer run` estimates with (Estimator's choice for skeleton=None),
    # unless the spec asks for the simulator's own
    estimates, calibration = estimate_methods(
        sim.recording, methods, motion.skeleton if seq.true_skeleton else None)
    for (name, lag), est in zip(seq.methods, estimates, strict=True):
        label = name if lag is None else f"{name} L{lag}"
        out["methods"][label] = doc = metrics(est, sim.recording)
        doc["restarts_pct"] = 100.0 * float(np.mean((est.flags & Flag.RESTARTED) != 0))
        for part, T, q in (("online", est.T_online, est.q_online),
                           ("smoothed", est.T_smoothed, est.q_smoothed)):
            if T is not None and part in doc:
                doc[part]["global_mpjpe_true_body_cm"] = true_body_mpjpe_cm(
                    est.skeleton, est.t_s, T, q, sim.recording)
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
    out["skeleton_height_m"] = estimates[0].skeleton.height_m
    return out


def true_body_mpjpe_cm(skeleton, t_s: np.ndarray, T: np.ndarray, q: np.ndarray,
                       rec) -> float:
    """Global MPJPE (cm, no alignment, the 16 evaluation joints) of an estimate (frames at
    ``t_s``, on ``skeleton``) against the truth's own joint positions, the simulated body's:
    ``metrics`` puts the true joint angles on the estimator's body, so a limb the estimator
    has too long or too short counts there only through the angles; here it counts whole."""
    from fgposer.body import forward_kinematics
    from fgposer.estimator.results import truth_frames
    from fgposer.metrics import eval_joint_indices

    truth = rec.truth
    joints = eval_joint_indices(skeleton)
    columns = [truth.joint_names.index(skeleton.joint_names[j]) for j in joints]
    frames = truth_frames(rec, t_s)
    total = 0.0
    for a in range(0, len(T), 4096):  # forward kinematics in blocks, as the metrics do
        b = min(a + 4096, len(T))
        p = forward_kinematics(skeleton, T[a:b], q[a:b]).p_world_joint[:, joints]
        total += float(np.linalg.norm(
            p - truth.joint_positions_world[frames[a:b]][:, columns], axis=-1).sum())
    return 100.0 * total / (len(T) * len(joints))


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
              executor: Executor | Client | None = None,
              keep_going: bool = False) -> BenchResult:
    """Run (or read from the cache) every sequence, ``jobs`` local processes at a time, or on
    ``executor``: any ``concurrent.futures.Executor``, or a ``dask.distributed.Client`` (run
    through its ``get_executor()``). The caller keeps ``executor`` open and closes it.

    A sequence's result does not depend on what runs it; its files (BVH clip, weights, noise
    profile) are passed as absolute paths, which must hold on every worker.

    ``keep_going``: a sequence that fails is a result saying so (:func:`run_sequence_recorded`;
    also a worker that dies), and the others go on; a refusal is cached (the same clip is
    refused again), an error is not (it is run again next time). Otherwise the first
    failure raises."""
    cache = Path(cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict] = {}
    todo = []
    keys = {seq.name: seq.key() for seq in seqs}  # once: the files they read may change
    for seq in seqs:
        path = cache / f"{keys[seq.name]}.json"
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
            run = run_sequence_recorded if keep_going else run_sequence
            futures = {executor.submit(run, _for_worker(seq)): seq for seq in todo}
            for future in as_completed(futures):
                seq = futures[future]
                try:
                    result = future.result()
                except Exception as err:  # the worker died, or the executor failed it
                    if not keep_going:
                        raise
                    result = _failed(seq, "error", f"{type(err).__name__}: {err}")
                if result.get("status") != "error":
                    write_text_atomic(cache / f"{keys[seq.name]}.json",
                                      json.dumps(result, indent=1))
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


# ------------------------------------------------------------- the wide suite's tables and figure

LAYOUT_LABELS = {"totalcapture13": "13 IMUs", "sparse6": "6 IMUs"}
WIDE_FL, WIDE_PF, WIDE_IMU = "fixed-lag L10", "full", "imu-only"
# the issue-24 targets: 13-IMU fixed-lag mean and worst clip (cm), orientation error (deg),
# sparse6's mean against the 13-IMU mean
TARGET_MEAN_CM, TARGET_WORST_CM, TARGET_ORIENT_DEG, TARGET_SPARSE_RATIO = 10.0, 20.0, 10.0, 1.5


@dataclass
class WideCell:
    """One clip with one sensor layout, over its noise seeds: the values of the seeds that
    ran (lists, seed order) and the seeds that did not (seed, status, reason)."""

    seeds: list[int] = field(default_factory=list)
    fl: list[float] = field(default_factory=list)  # fixed-lag online global MPJPE, cm
    fl_smoothed: list[float] = field(default_factory=list)
    pf: list[float] = field(default_factory=list)  # per-frame (full) global MPJPE, cm
    imu_only: list[float] = field(default_factory=list)
    orient: list[float] = field(default_factory=list)  # fixed-lag online, deg
    root_aligned: list[float] = field(default_factory=list)  # fixed-lag online, cm
    restarts: list[float] = field(default_factory=list)  # fixed-lag, % of frames
    true_body: list[float] = field(default_factory=list)  # fixed-lag online, cm
    failed: list[tuple[int, str, str]] = field(default_factory=list)
    motion_warnings: list[str] = field(default_factory=list)  # the retarget's, once each

    def value(self, column: str) -> float:
        """A column's value for the clip: the mean over the seeds that ran (``fl_worst``:
        the worst seed; ``ratio``: fixed-lag's mean over per-frame's); NaN without one."""
        if column == "fl_worst":
            return max(self.fl) if self.fl else np.nan
        if column == "ratio":
            return self.value("fl") / self.value("pf") if self.fl and self.pf else np.nan
        vals = getattr(self, column)
        return float(np.mean(vals)) if vals else np.nan


def _method(result: dict, label: str) -> dict:
    return result["methods"].get(label) or {}


def wide_cells(results: list[dict]) -> dict[str, dict[str, dict[str, WideCell]]]:
    """The wide suite's results grouped: split -> clip -> sensor layout -> :class:`WideCell`
    (splits, clips and layouts in the order the results come)."""
    out: dict[str, dict[str, dict[str, WideCell]]] = {}
    for r in results:
        cell = out.setdefault(r["split"], {}).setdefault(r["clip"], {}).setdefault(
            r["sensors"], WideCell())
        if r.get("status", "ok") != "ok":
            cell.failed.append((r["seed"], r["status"], r["reason"]))
            continue
        fl, pf, imu = (_method(r, m) for m in (WIDE_FL, WIDE_PF, WIDE_IMU))
        cell.seeds.append(r["seed"])
        cell.motion_warnings += [w for w in r.get("motion_warnings", [])
                                 if w not in cell.motion_warnings]
        if fl:
            cell.fl.append(fl["online"]["global_mpjpe_cm"])
            cell.orient.append(fl["online"]["orientation_error_deg"])
            cell.root_aligned.append(fl["online"]["root_aligned_mpjpe_cm"])
            cell.restarts.append(fl.get("restarts_pct", np.nan))
            cell.true_body.append(fl["online"].get("global_mpjpe_true_body_cm", np.nan))
            if "smoothed" in fl:
                cell.fl_smoothed.append(fl["smoothed"]["global_mpjpe_cm"])
        if pf:
            cell.pf.append(pf["online"]["global_mpjpe_cm"])
        if imu:
            cell.imu_only.append(imu["online"]["global_mpjpe_cm"])
    return out


def _layout_label(layout: str) -> str:
    return LAYOUT_LABELS.get(layout, layout)


def _reason(text: str, limit: int = 160) -> str:
    """A failure's reason for a table cell: its first line, cut short, no '|'."""
    line = text.strip().splitlines()[0] if text.strip() else "?"
    line = line.replace("|", "/")
    return line if len(line) <= limit else line[:limit - 3] + "..."


MAIN_COLUMNS = (("fl", "FL", 1), ("fl_worst", "FL worst seed", 1), ("pf", "PF", 1),
                ("ratio", "FL/PF", 2), ("orient", "orient. deg", 1),
                ("root_aligned", "root-al.", 1), ("restarts", "restarts %", 1))
MORE_COLUMNS = (("fl_smoothed", "FL smoothed", 1), ("imu_only", "IMU-only", 1),
                ("true_body", "FL vs true body", 1))


def _notes(by_layout: dict[str, WideCell]) -> str:
    beyond = next((w for c in by_layout.values() for w in c.motion_warnings), None)
    text = _notes_failed(by_layout)
    if beyond is None:
        return text
    # "the motion goes beyond the range-of-motion table (configs/rom.toml) by more than
    # 20 deg: r_ankle_dorsiflexion 54 deg, ..." (retarget.check_retarget)
    return "; ".join(t for t in (f"truth {_reason(beyond.replace('the motion goes ', ''))}",
                                 text) if t)


def _notes_failed(by_layout: dict[str, WideCell]) -> str:
    notes: dict[str, list[str]] = {}
    for layout, cell in by_layout.items():
        for seed, status, reason in cell.failed:
            notes.setdefault(f"{status}: {_reason(reason)}", []).append(
                f"{_layout_label(layout)} seed {seed}")
    if not notes:
        return ""
    every = sum(len(c.failed) + len(c.seeds) for c in by_layout.values())
    return "; ".join(text if len(where) == every else f"{', '.join(where)}: {text}"
                     for text, where in notes.items())


def wide_table(clips: dict[str, dict[str, WideCell]], layouts: list[str],
               columns=MAIN_COLUMNS) -> str:
    """Markdown: rows = clips, for each layout ``columns`` (see :data:`MAIN_COLUMNS`); then the
    mean, median and worst (largest) clip of every column over the clips that have it."""
    head = ["clip"] + [f"{_layout_label(lay)}: {label}" for lay in layouts
                       for _, label, _ in columns] + ["notes"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    table = np.full((len(clips), len(layouts) * len(columns)), np.nan)
    for i, (clip, by_layout) in enumerate(clips.items()):
        cells = []
        for j, lay in enumerate(layouts):
            cell = by_layout.get(lay)
            for k, (key, _, digits) in enumerate(columns):
                value = cell.value(key) if cell is not None else np.nan
                table[i, j * len(columns) + k] = value
                if cell is not None and not cell.seeds and cell.failed:
                    cells.append(cell.failed[0][1])  # "refused" / "error"
                else:
                    cells.append(_cell(value, digits))
        lines.append(f"| {clip} | " + " | ".join(cells) + f" | {_notes(by_layout)} |")
    digits = [d for _ in layouts for _, _, d in columns]
    for name, fn in (("mean", np.nanmean), ("median", np.nanmedian), ("worst clip", np.nanmax)):
        vals = [fn(col) if np.isfinite(col).any() else np.nan for col in table.T]
        scored = int(np.isfinite(table[:, 0]).sum()) if len(table) else 0
        lines.append(f"| **{name}** | " + " | ".join(_cell(v, d) for v, d in
                                                      zip(vals, digits, strict=True))
                     + f" | over {scored} of {len(clips)} clips |")
    return "\n".join(lines) + "\n"


def _worst(clips: dict[str, dict[str, WideCell]], layout: str, column: str):
    """(value, clip) of the largest ``column`` over the clips, or (nan, None)."""
    vals = [(c[layout].value(column), clip) for clip, c in clips.items() if layout in c]
    vals = [v for v in vals if np.isfinite(v[0])]
    return max(vals) if vals else (np.nan, None)


def wide_targets(clips: dict[str, dict[str, WideCell]], dense: str = "totalcapture13",
                 sparse: str = "sparse6") -> list[tuple[str, str, str]]:
    """The issue-24 targets on one split: [(target, measured, met)], met "yes", "no" or "-"
    (nothing measured). Every clip that ran counts; a refused or failed clip is named in the
    last row."""
    rows = []

    def fl_means(layout):
        return {clip: c[layout].value("fl") for clip, c in clips.items()
                if layout in c and np.isfinite(c[layout].value("fl"))}

    def met(ok):
        return "-" if ok is None else ("yes" if ok else "no")

    dense_fl = fl_means(dense)
    mean = float(np.mean(list(dense_fl.values()))) if dense_fl else np.nan
    rows.append((f"{_layout_label(dense)}: fixed-lag global MPJPE, mean <= "
                 f"{TARGET_MEAN_CM:g} cm", f"{_cell(mean, 1)} cm over {len(dense_fl)} clips",
                 met(None if not dense_fl else mean <= TARGET_MEAN_CM)))
    worst, where = _worst(clips, dense, "fl")
    rows.append((f"{_layout_label(dense)}: fixed-lag global MPJPE, worst clip <= "
                 f"{TARGET_WORST_CM:g} cm", f"{_cell(worst, 1)} cm ({where})" if where else "-",
                 met(None if where is None else worst <= TARGET_WORST_CM)))
    for layout in (dense, sparse):
        ratios = {clip: c[layout].value("ratio") for clip, c in clips.items() if layout in c}
        ratios = {k: v for k, v in ratios.items() if np.isfinite(v)}
        if ratios:
            worse = [k for k, v in ratios.items() if v > 1.0]
            r, clip = max((v, k) for k, v in ratios.items())
            text = (f"{len(ratios) - len(worse)} of {len(ratios)} clips; worst FL/PF "
                    f"{r:.2f} ({clip})")
        rows.append((f"{_layout_label(layout)}: fixed-lag no worse than per-frame on any clip",
                     text if ratios else "-", met(not worse if ratios else None)))
        worst, where = _worst(clips, layout, "orient")
        rows.append((f"{_layout_label(layout)}: orientation error <= {TARGET_ORIENT_DEG:g} "
                     f"deg on every clip", f"worst {_cell(worst, 1)} deg ({where})"
                     if where else "-",
                     met(None if where is None else worst <= TARGET_ORIENT_DEG)))
    sparse_fl = fl_means(sparse)
    both = sorted(set(dense_fl) & set(sparse_fl))
    if both:
        a = float(np.mean([sparse_fl[c] for c in both]))
        b = float(np.mean([dense_fl[c] for c in both]))
        rows.append((f"{_layout_label(sparse)}: fixed-lag mean <= {TARGET_SPARSE_RATIO:g}x "
                     f"the {_layout_label(dense)} mean",
                     f"{a:.1f} / {b:.1f} cm = {a / b:.2f}x over {len(both)} clips",
                     met(a / b <= TARGET_SPARSE_RATIO)))
    else:
        rows.append((f"{_layout_label(sparse)}: fixed-lag mean <= {TARGET_SPARSE_RATIO:g}x "
                     f"the {_layout_label(dense)} mean", "-", "-"))
    refused = sorted({clip for clip, c in clips.items()
                      if any(s == "refused" for cell in c.values() for _, s, _ in cell.failed)})
    errored = sorted({clip for clip, c in clips.items()
                      if any(s == "error" for cell in c.values() for _, s, _ in cell.failed)})
    rows.append(("every clip scored (none refused, no sequence failed)",
                 f"{len(clips) - len(set(refused) | set(errored))} of {len(clips)}"
                 + (f"; refused: {', '.join(refused)}" if refused else "")
                 + (f"; errors: {', '.join(errored)}" if errored else ""),
                 met(not refused and not errored)))
    return rows


def wide_markdown(results: list[dict], header: str = "") -> str:
    """The wide suite's report: the issue-24 targets per split, then per split the clip
    table (:data:`MAIN_COLUMNS`) and the other methods' (:data:`MORE_COLUMNS`)."""
    groups = wide_cells(results)
    splits = [s for s in WIDE_SPLITS if s in groups] + [s for s in groups if s not in WIDE_SPLITS]
    layouts = list(dict.fromkeys(r["sensors"] for r in results))
    dense = "totalcapture13" if "totalcapture13" in layouts else (layouts[0] if layouts else "")
    sparse = "sparse6" if "sparse6" in layouts else ""
    parts = [header] if header else []
    targets = {s: wide_targets(groups[s], dense, sparse) for s in splits}
    head = ["target"] + [x for s in splits for x in (f"{WIDE_SPLITS.get(s, s)}", "met")]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for i, (name, _, _) in enumerate(targets[splits[0]] if splits else []):
        lines.append(f"| {name} | " + " | ".join(f"{targets[s][i][1]} | {targets[s][i][2]}"
                                                 for s in splits) + " |")
    parts.append("## Issue-24 targets\n\n" + "\n".join(lines) + "\n\n"
                 "The targets are scored on the reported split (data/bvh); bvh-train is the "
                 "tuning split and is shown for reference only.\n")
    parts.append(
        "Columns, for each sensor set: FL = fixed-lag (lag 10) online global MPJPE, cm, no "
        "alignment, mean over the noise seeds; FL worst seed = the largest of them; PF = "
        "per-frame (`full`); FL/PF = their ratio; orient. = fixed-lag's orientation error of "
        "the IMU bones; root-al. = its root-aligned MPJPE; restarts = the share of frames the "
        "divergence guard restarted. The second table: fixed-lag smoothed, IMU-only, and "
        "fixed-lag against the true body's own joint positions (the scores above put the "
        "true joint angles on the estimator's body, so a limb length error shows only "
        "there).\n")
    for s in splits:
        clips = groups[s]
        parts.append(f"## {WIDE_SPLITS.get(s, s)}: {len(clips)} clips\n\n"
                     + wide_table(clips, layouts) + "\n"
                     + wide_table(clips, layouts, MORE_COLUMNS))
    return "\n".join(parts)


def plot_wide(results: list[dict], out: str | Path) -> list[Path]:
    """PNG figures of the wide suite: fixed-lag against per-frame global MPJPE, one panel per
    split and sensor set (a point per clip, the diagonal where they tie, log axes), and per
    split the clips' fixed-lag and per-frame errors as bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = wide_cells(results)
    splits = [s for s in WIDE_SPLITS if s in groups] + [s for s in groups if s not in WIDE_SPLITS]
    layouts = list(dict.fromkeys(r["sensors"] for r in results))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    if not splits or not layouts:
        return paths
    fig, axes = plt.subplots(len(layouts), len(splits), figsize=(4.2 * len(splits),
                                                                 4.0 * len(layouts)),
                             squeeze=False)
    for i, lay in enumerate(layouts):
        for j, s in enumerate(splits):
            ax = axes[i, j]
            pts = [(c[lay].value("pf"), c[lay].value("fl"), clip)
                   for clip, c in groups[s].items() if lay in c]
            pts = [p for p in pts if np.isfinite(p[0]) and np.isfinite(p[1])]
            ax.set(title=f"{WIDE_SPLITS.get(s, s)}, {_layout_label(lay)}",
                   xlabel="per-frame global MPJPE (cm)", ylabel="fixed-lag global MPJPE (cm)")
            if not pts:
                ax.text(0.5, 0.5, "no clip scored", ha="center", transform=ax.transAxes)
                continue
            x, y = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
            lo, hi = 0.8 * min(x.min(), y.min()), 1.25 * max(x.max(), y.max())
            ax.plot([lo, hi], [lo, hi], color="0.6", lw=1, label="equal")
            ax.axhline(TARGET_WORST_CM, color="C3", lw=0.8, ls=":",
                       label=f"{TARGET_WORST_CM:g} cm")
            ax.scatter(x, y, s=18, color=["C3" if b > a else "C0" for a, b in zip(x, y,
                                                                                   strict=True)])
            for a, b, clip in sorted(pts, key=lambda p: -p[1])[:3]:  # the three worst named
                ax.annotate(clip[:24], (a, b), fontsize=6, xytext=(3, 3),
                            textcoords="offset points")
            ax.set(xscale="log", yscale="log", xlim=(lo, hi), ylim=(lo, hi))
            ticks = [t for t in (1, 2, 5, 10, 15, 20, 30, 50, 100, 200, 500, 1000)
                     if lo <= t <= hi]
            ax.minorticks_off()
            ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
            ax.set_yticks(ticks, [f"{t:g}" for t in ticks])
            ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("Wide suite: fixed-lag against per-frame, a point per clip "
                 "(red: fixed-lag worse)")
    fig.tight_layout()
    path = out / "wide_scatter.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    paths.append(path)
    for s in splits:
        clips = list(groups[s])
        fig, ax = plt.subplots(figsize=(9, 2.2 + 0.28 * len(clips) * len(layouts)))
        width = 0.8 / (2 * len(layouts))
        for i, lay in enumerate(layouts):
            for k, (key, name) in enumerate((("fl", "fixed-lag"), ("pf", "per-frame"))):
                vals = [groups[s][c][lay].value(key) if lay in groups[s][c] else np.nan
                        for c in clips]
                ax.barh(np.arange(len(clips)) + (2 * i + k) * width, np.nan_to_num(vals),
                        width, label=f"{name}, {_layout_label(lay)}",
                        color=f"C{2 * i + k}")
        for y, clip in enumerate(clips):  # a clip with no score says why
            cells = groups[s][clip].values()
            if not any(c.seeds for c in cells):
                status = next((f[1] for c in cells for f in c.failed), "no result")
                ax.text(0.2, y + 0.4 - width / 2, status, va="center", fontsize=7,
                        color="C3")
        ax.set_yticks(np.arange(len(clips)) + 0.4 - width / 2, clips, fontsize=7)
        ax.invert_yaxis()
        ax.axvline(TARGET_WORST_CM, color="k", lw=0.8, ls=":")
        ax.set(xlabel="global MPJPE (cm), mean over seeds")
        ax.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=4,
                  frameon=False)
        ax.set_title(f"{WIDE_SPLITS.get(s, s)}: global MPJPE per clip (dotted: "
                     f"{TARGET_WORST_CM:g} cm)", pad=22)
        fig.tight_layout()
        path = out / f"wide_bars_{s}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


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
