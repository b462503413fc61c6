"""``fgposer bench``: the paper's Table 1 on our real-motion bench, from one command.

Every sequence (the procedural walks and every CMU clip in ../shared/data/bvh) is simulated
with a fixed seed and the realistic profile, 13 IMUs and N cameras, calibrated once and run
by every method: ``imu-only``, ``no-contact``, ``full-w1``, ``full`` and ``fixed-lag`` at lags
5, 10 and 20 (online and smoothed). Sequences run in parallel processes (gtsam holds the
GIL), and each (sequence, methods, config) result is cached as JSON, so a rerun after a
change recomputes only what the change touched.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

import fgposer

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

    def key(self) -> str:
        """Cache key: the spec, the weights file's content and fgposer's version."""
        spec = asdict(self)
        if self.weights:
            spec["weights_text"] = Path(self.weights).read_text()
        spec["version"] = fgposer.__version__
        return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()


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
    from fgposer.io.bvh import read_bvh
    from fgposer.sim.motion import prepend_tpose
    from fgposer.sim.retarget import retarget
    from fgposer.sim.walk import WalkParams, make_walk

    if seq.motion.startswith("walk:"):
        _, path, seconds = seq.motion.split(":")
        return make_walk(WalkParams(path=path, duration_s=float(seconds)))
    motion, _ = retarget(read_bvh(seq.motion, drop_lead_in=True))
    return prepend_tpose(motion)


def run_sequence(seq: Sequence) -> dict:
    """Simulate one sequence, calibrate once, run every method: a JSON-able result."""
    from fgposer.estimator.methods import load_method
    from fgposer.estimator.results import metrics
    from fgposer.estimator.run import Estimator
    from fgposer.imu import load_sensor_layout
    from fgposer.sim.cameras import cameras_for_motion
    from fgposer.sim.noise import load_noise_profile
    from fgposer.sim.simulate import simulate

    motion = _motion(seq)
    sim = simulate(motion, load_sensor_layout(seq.sensors),
                   cameras_for_motion(motion, seq.cameras), load_noise_profile(seq.noise),
                   seq.seed)
    out = {"sequence": seq.name, "duration_s": motion.duration_s, "methods": {}}
    calibration = None
    for name, lag in seq.methods:
        estimator = Estimator(sim.recording, load_method(name, config=seq.weights, lag=lag),
                              motion.skeleton, calibration)
        calibration = estimator.calibration
        label = name if lag is None else f"{name} L{lag}"
        out["methods"][label] = metrics(estimator.run(), sim.recording)
    out["clock_offset_ms"] = 1e3 * calibration.clock_offset_s
    return out


@dataclass
class BenchResult:
    results: list[dict] = field(default_factory=list)

    def table(self, key: str, label: str, digits: int = 1) -> str:
        """Markdown: rows = methods (and smoothed), columns = sequences and the mean."""
        names = [r["sequence"] for r in self.results]
        rows: dict[str, list[float]] = {}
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
        lines = [f"| {row} | " + " | ".join(f"{v:.{digits}f}" for v in vals)
                 + f" | {np.nanmean(vals):.{digits}f} |" for row, vals in rows.items()]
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
            "### Jitter (m/s^3)\n", self.table("jitter_m_s3", "method", 0),
            "### Speed (median over sequences)\n", self.speed_table()])


def run_suite(seqs: list[Sequence], cache_dir: str | Path, jobs: int = 2,
              progress: Callable[[int, int], None] | None = None) -> BenchResult:
    """Run (or read from the cache) every sequence, ``jobs`` processes at a time."""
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
        with ProcessPoolExecutor(max_workers=max(1, min(jobs, len(todo)))) as pool:
            futures = {pool.submit(run_sequence, seq): seq for seq in todo}
            for future in as_completed(futures):
                seq = futures[future]
                result = future.result()
                (cache / f"{seq.key()}.json").write_text(json.dumps(result, indent=1))
                results[seq.name] = result
                done += 1
                if progress:
                    progress(done, len(seqs))
    return BenchResult([results[s.name] for s in seqs])
