"""``fgposer bench``: the benchmark suite (Table 1, the wide validation suite, or
TotalCapture); fgposer/bench.py and fgposer/bench_totalcapture.py compute."""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

from fgposer.cli.common import progress
from fgposer.errors import FgposerError


def add_parser(subparsers, parents) -> None:
    bench = subparsers.add_parser("bench", help="the benchmark suite: Table 1 on real motion")
    bench.add_argument("--suite", choices=("table1", "wide"), default="table1",
                       help="table1: the paper's Table 1 on the walks and data/bvh (default); "
                            "wide: the wide validation suite, run before any change to "
                            "calibration or the estimator (every clip of bvh/ and bvh-train/ "
                            "and 5 walks, 13 IMUs and sparse6, 3 noise seeds, fixed-lag, "
                            "full and imu-only; per-clip tables, the issue-24 targets and "
                            "figures in OUT/wide.md)")
    bench.add_argument("--seeds", metavar="A,B,C",
                       help="for --suite wide: the noise seeds (default 1,2,3)")
    bench.add_argument("--clips", metavar="PATTERN[,PATTERN]",
                       help="for --suite wide: only the clips and walks whose names match "
                            "(shell patterns, e.g. 'walk_*,walk1-*'; a short run)")
    bench.add_argument("--true-skeleton", action="store_true",
                       help="estimate with the simulator's own body instead of the one a "
                            "user's `fgposer run` builds (hides body-proportion errors; to "
                            "tell them apart)")
    bench.add_argument("--quick", action="store_true", help="a short walk, two clips, three "
                       "methods (a few minutes)")
    bench.add_argument("--data", default="../shared/data", metavar="DIR",
                       help="folder with bvh/ (default ../shared/data)")
    bench.add_argument("--cameras", default="1", metavar="N[,M]",
                       help="camera counts, e.g. 1,2,4 (the paper's Table 2 extension)")
    bench.add_argument("--figures", action="store_true",
                       help="also the sweeps and plots (IMUs, outliers, lag, per frame/joint)")
    bench.add_argument("--seed", type=int, default=1)
    bench.add_argument("--jobs", type=int, default=2,
                       help="parallel local processes (default 2; not with --scheduler)")
    bench.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the sequences on the Dask cluster whose scheduler is at "
                            "ADDRESS (tcp://HOST:8786) instead of local processes; every "
                            "worker needs fgposer and the files (--data, --config, -o) at the "
                            "same paths; pip install 'fgposer[dask]'")
    bench.add_argument("--scheduler-timeout", type=float, default=10.0, metavar="S",
                       help="seconds to wait for the scheduler, then for its first worker "
                            "(default 10)")
    bench.add_argument("--config", metavar="TOML", help="weights for every method")
    bench.add_argument("--sensors", metavar="LAYOUT",
                       help="the IMU layout of every sequence: a shipped name "
                            "(totalcapture13, sparse6) or a layout TOML (default "
                            "totalcapture13; --suite wide: layouts separated by commas, "
                            "default totalcapture13,sparse6)")
    bench.add_argument("--unit", metavar="UNIT",
                       help="the BVH clips' length unit: m, cm, mm, inch, cmu or metres per "
                            "unit (default: told from each figure's height)")
    tc = bench.add_argument_group(
        "TotalCapture", "the paper's Table 1 on the real dataset (under licence; see "
        "docs/real-data.md): --totalcapture DIR runs it instead of the simulated suite")
    tc.add_argument("--totalcapture", metavar="DIR",
                    help="the dataset's root, with S1/ ... S5/ and calibration.cal")
    tc.add_argument("--scenes", default="paper", choices=("paper", "standard"),
                    help="the paper's 15 scenes (its section 4.1; default) or the protocol's "
                         "walking2/acting3/freestyle3 of S1-S5")
    tc.add_argument("--camera", default="cam1", metavar="CAM",
                    help="the one camera used (default cam1)")
    tc.add_argument("--calibration", default="dataset", choices=("dataset", "hold"),
                    help="the dataset's IMU calibration (default), or ours from a still hold "
                         "at the start of each take")
    tc.add_argument("--align", default="start", choices=("start", "end"),
                    help="streams of different lengths start together (default; the "
                         "Toolbox) or end together (PNP)")
    tc.add_argument("--keypoints", metavar="DIR",
                    help="OpenPose JSON per scene, DIR/S1/walking2/cam1/*.json (default: "
                         "our detector on the scene's video, cached in OUT/cache)")
    tc.add_argument("--methods", metavar="A,B",
                    help="methods to run (default imu-only,full-w1,full,fixed-lag)")
    bench.add_argument("-o", "--output", default="bench-out", metavar="OUT")
    bench.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from contextlib import nullcontext
    from dataclasses import replace

    from fgposer.bench import dask_client, plot_sweeps, run_suite, suite, sweeps
    from fgposer.imu import load_sensor_layout
    from fgposer.pipeline import parse_unit

    if args.scheduler_timeout <= 0:
        raise FgposerError(f"--scheduler-timeout {args.scheduler_timeout}: expected seconds > 0")
    if args.suite == "wide":
        return _bench_wide(args)
    if args.totalcapture:
        return _bench_totalcapture(args)
    if args.seeds or args.clips:
        raise FgposerError("--seeds and --clips: for --suite wide only (the Table-1 suite "
                           "takes --seed)")
    args.sensors = args.sensors or "totalcapture13"
    out = Path(args.output)
    layout = load_sensor_layout(args.sensors)  # a bad name or file fails here, before any run
    unit_m = parse_unit(args.unit)
    counts = [int(c) for c in str(args.cameras).split(",")]
    where = (f"on the Dask cluster at {args.scheduler}" if args.scheduler
             else f"{args.jobs} processes")
    parts = [f"# fgposer bench{' --quick' if args.quick else ''}\n",
             f"Command: `fgposer bench {' '.join(sys.argv[2:])}`\n",
             f"Seed {args.seed}, realistic noise, {len(layout)} IMUs ({args.sensors} layout); "
             f"{platform.machine()} machine, {os.cpu_count()} cores, {where}.\n"]
    everything = {}
    with (dask_client(args.scheduler, args.scheduler_timeout) if args.scheduler
          else nullcontext()) as client:
        for n in counts:
            seqs = suite(args.data, quick=args.quick, cameras=n, seed=args.seed)
            if all(s.motion.startswith("walk:") for s in seqs):
                print(f"warning: no CMU clips in {Path(args.data) / 'bvh'}: the bench runs the "
                      f"procedural walks only (pass --data DIR with a bvh/ folder)",
                      file=sys.stderr)
            if args.config:
                seqs = [replace(s, weights=args.config) for s in seqs]
            seqs = [replace(s, sensors=args.sensors, true_skeleton=args.true_skeleton)
                    for s in seqs]
            if unit_m is not None:
                seqs = [s if s.motion.startswith("walk:") else replace(s, unit_m=unit_m)
                        for s in seqs]
            result = run_suite(seqs, out / "cache", jobs=args.jobs, executor=client,
                               progress=progress(f"bench, {n} camera(s)", "sequence"))
            everything[f"cameras_{n}"] = result.results
            parts.append(f"\n## {n} camera(s), {len(seqs)} sequences\n\n" + result.markdown())
        if args.figures:
            sweep_sets = sweeps(out / "sweeps", seed=args.seed,
                                seconds=15.0 if args.quick else 30.0)
            results = {key: run_suite(seqs, out / "cache", jobs=args.jobs, executor=client,
                                      progress=progress(f"sweep {key}", "sequence"))
                       for key, seqs in sweep_sets.items()}
            paths = plot_sweeps(results, out / "figures")
            parts.append("\n## Figures\n\n" + "\n".join(
                f"![{p.stem}](figures/{p.name})" for p in paths) + "\n")
            everything["sweeps"] = {k: r.results for k, r in results.items()}
    text = "\n".join(parts)
    (out / "tables.md").write_text(text)
    (out / "results.json").write_text(json.dumps(everything, indent=1))
    print(text)
    print(f"wrote {out}/tables.md, {out}/results.json" + (f" and {out}/figures/"
                                                          if args.figures else ""))
    return 0


def _bench_wide(args: argparse.Namespace) -> int:
    """``fgposer bench --suite wide``: the wide validation suite (fgposer.bench.wide_suite)."""
    from contextlib import nullcontext
    from dataclasses import replace

    from fgposer.bench import (
        WIDE_SEEDS,
        WIDE_SENSORS,
        dask_client,
        plot_wide,
        run_suite,
        wide_markdown,
        wide_suite,
    )
    from fgposer.imu import load_sensor_layout
    from fgposer.io.atomic import write_text_atomic
    from fgposer.pipeline import parse_unit

    for flag, value in (("--quick", args.quick), ("--figures", args.figures),
                        ("--totalcapture", args.totalcapture)):
        if value:
            raise FgposerError(f"{flag}: not with --suite wide (a short run: --clips and "
                               f"--seeds; its figures are always made)")
    if not str(args.cameras).isdigit() or int(args.cameras) < 1:
        raise FgposerError(f"--cameras {args.cameras}: --suite wide takes one camera count, "
                           f"e.g. 1")
    seeds = _int_list(args.seeds, "--seeds") if args.seeds else WIDE_SEEDS
    layouts = tuple(x.strip() for x in args.sensors.split(",")) if args.sensors \
        else WIDE_SENSORS
    for layout in layouts:  # a bad name or file fails here, before any run
        load_sensor_layout(layout)
    clips = [c.strip() for c in args.clips.split(",") if c.strip()] if args.clips else None
    unit_m = parse_unit(args.unit)
    seqs = wide_suite(args.data, seeds=seeds, sensors=layouts, cameras=int(args.cameras),
                      clips=clips, true_skeleton=args.true_skeleton)
    if not seqs:
        raise FgposerError(f"--clips {args.clips!r}: matches no clip of {args.data}/bvh, "
                           f"{args.data}/bvh-train or the walks")
    if not any(s.split != "walks" for s in seqs) and not clips:
        print(f"fgposer bench: warning: no BVH clips in {Path(args.data) / 'bvh'} or "
              f"{Path(args.data) / 'bvh-train'}: the wide suite runs the procedural walks only "
              f"(pass --data DIR)", file=sys.stderr)
    seqs = [replace(s, weights=args.config,
                    unit_m=unit_m if s.split != "walks" else None) for s in seqs]
    out = Path(args.output)
    where = (f"on the Dask cluster at {args.scheduler}" if args.scheduler
             else f"{args.jobs} processes")
    with (dask_client(args.scheduler, args.scheduler_timeout) if args.scheduler
          else nullcontext()) as client:
        result = run_suite(seqs, out / "cache", jobs=args.jobs, executor=client,
                           keep_going=True, progress=progress("bench wide", "sequence"))
    compute_s = sum(r.get("wall_s", 0.0) for r in result.results)
    body = ("the simulator's true body (--true-skeleton)" if args.true_skeleton
            else "the body a user's `fgposer run` estimates with")
    header = (f"# fgposer bench --suite wide\n\nCommand: `fgposer bench "
              f"{' '.join(sys.argv[2:])}`\n\n{len(seqs)} sequences: "
              f"{len({(s.split, s.clip) for s in seqs})} clips x {len(layouts)} sensor sets "
              f"({', '.join(layouts)}) x {len(seeds)} noise seeds ({', '.join(map(str, seeds))}); "
              f"realistic noise, {args.cameras} camera(s), {body}; methods fixed-lag (lag 10), "
              f"full (per-frame), imu-only. {platform.machine()} machine, {os.cpu_count()} "
              f"cores, {where}; the sequences run now took {compute_s / 60:.1f} min of "
              f"compute (cached ones count 0).\n")
    text = wide_markdown(result.results, header)
    paths = plot_wide(result.results, out / "figures")
    text += "\n## Figures\n\n" + "\n".join(f"![{p.stem}](figures/{p.name})"
                                            for p in paths) + "\n"
    write_text_atomic(out / "wide.md", text)
    write_text_atomic(out / "wide.json", json.dumps(result.results, indent=1))
    print(text)
    print(f"wrote {out}/wide.md, {out}/wide.json and {out}/figures/")
    return 0


def _int_list(text: str, flag: str) -> tuple[int, ...]:
    try:
        values = tuple(int(x) for x in text.split(","))
    except ValueError:
        values = ()
    if not values or len(set(values)) != len(values):
        raise FgposerError(f"{flag} {text!r}: expected distinct integers separated by commas, "
                           f"e.g. 1,2,3")
    return values


def _bench_totalcapture(args: argparse.Namespace) -> int:
    from fgposer.bench_totalcapture import DEFAULT_METHODS, bench_totalcapture
    from fgposer.estimator.methods import load_method

    methods = tuple(m.strip() for m in (args.methods or ",".join(DEFAULT_METHODS)).split(","))
    if not all(methods):
        raise FgposerError(f"--methods {args.methods!r}: expected method names separated by "
                           f"commas, e.g. {','.join(DEFAULT_METHODS)}")
    for m in methods:  # a bad name or --config fails here, before any scene is read
        load_method(m, config=args.config)
    text, _ = bench_totalcapture(
        args.totalcapture, args.output, scenes=args.scenes, camera=args.camera,
        calibration=args.calibration, align=args.align, keypoints_dir=args.keypoints,
        methods=methods, config=args.config, progress=progress("detect", "frame"),
        say=lambda line: print(line, file=sys.stderr))
    print(text)
    print(f"wrote {args.output}/tables.md, {args.output}/results.json")
    return 0
