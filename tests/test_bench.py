"""The benchmark runner: parallel sequences, the cache, and Table-1-shaped markdown."""

import json
import time

import pytest

from fgposer.bench import BenchResult, Sequence, run_suite, suite
from fgposer.errors import FgposerError


def test_tiny_suite_runs_caches_and_tabulates(tmp_path):
    seqs = [Sequence("walk-7s", "walk:straight:7", seed=2,
                     methods=(("imu-only", None), ("fixed-lag", 5))),
            Sequence("walk-circle-7s", "walk:circle:7", seed=2,
                     methods=(("imu-only", None), ("fixed-lag", 5)))]
    first = run_suite(seqs, tmp_path / "cache", jobs=2)
    assert [r["sequence"] for r in first.results] == ["walk-7s", "walk-circle-7s"]
    t0 = time.perf_counter()
    again = run_suite(seqs, tmp_path / "cache", jobs=2)
    assert time.perf_counter() - t0 < 2.0  # every result came from the cache
    assert again.results == first.results
    text = again.markdown()
    assert "| method | walk-7s | walk-circle-7s | mean |" in text
    assert "| fixed-lag L5 smoothed |" in text and "| imu-only |" in text
    assert "ms/frame median" in text
    jitter = text.split("### Jitter")[1].split("###")[0]
    assert "| truth |" in jitter  # the true motion's own jitter, the row to compare with
    contact = text.split("### Contact")[1].split("###")[0]
    assert "| fixed-lag L5 |" in contact and " / " in contact


def test_the_suite_covers_the_clips(bvh_dir):
    full = suite(bvh_dir.parent)
    names = [s.name for s in full]
    assert "walk-circle-60s" in names and "jumping_jacks_twists_bend_squats_cmu13_29" in names
    assert len(full) == 2 + len(list(bvh_dir.glob("*.bvh")))
    assert all(len(s.methods) == 7 for s in full)
    quick = suite(bvh_dir.parent, quick=True)
    assert len(quick) == 3 and all(len(s.methods) == 3 for s in quick)


def test_a_changed_spec_is_a_new_cache_entry():
    a = Sequence("x", "walk:circle:7")
    assert a.key() != Sequence("x", "walk:circle:7", seed=9).key()
    assert a.key() == Sequence("x", "walk:circle:7").key()
    assert BenchResult([]).speed_table().startswith("| method |")


def test_sweeps_are_specified_and_plotted(tmp_path):
    from fgposer.bench import IMU_COUNTS, LAGS, OUTLIER_RATES, plot_sweeps, sweeps
    from fgposer.sim.noise import load_noise_profile

    specs = sweeps(tmp_path, seed=3, seconds=10)
    assert [s.name for s in specs["imus"]] == [f"imus-{n}" for n in IMU_COUNTS] + ["imus-6"]
    for seq, rate in zip(specs["outliers"], OUTLIER_RATES, strict=True):
        assert load_noise_profile(seq.noise).keypoints.outlier_rate == rate
    assert specs["series"][0].series

    def doc(v):
        return {"online": {"global_mpjpe_cm": v}, "smoothed": {"global_mpjpe_cm": v - 1},
                "speed": {"ms_per_frame_median": v / 10}, "t_s": [0.0, 0.1],
                "per_frame_mpjpe_cm": [v, v + 1], "per_joint_mpjpe_cm": {"pelvis": v}}

    fake = {
        "series": BenchResult([{"methods": {"full": doc(5.0), "imu-only": doc(9.0)}}]),
        "imus": BenchResult([{"imus": n, "methods": {"full": doc(20.0 - n)}}
                             for n in (13, 12, 10, 8, 6)]),
        "outliers": BenchResult([{"methods": {"full": doc(5.0 + r)}} for r in OUTLIER_RATES]),
        "lag": BenchResult([{"methods": {f"fixed-lag L{L}": doc(5.0 + L) for L in LAGS}}]),
    }
    paths = plot_sweeps(fake, tmp_path / "figures")
    assert len(paths) == 5 and all(p.stat().st_size > 1000 for p in paths)


# ------------------------------------------------------------------ the wide validation suite


def test_the_wide_suite_lists_every_clip_both_sensor_sets_and_three_seeds(bvh_dir, tmp_path):
    from fgposer.bench import WIDE_ROWS, walk_params, wide_suite

    if not (bvh_dir.parent / "bvh-train").is_dir():
        pytest.skip(f"{bvh_dir.parent / 'bvh-train'} not found: the wide suite's tuning split")
    seqs = wide_suite(bvh_dir.parent)
    clips = {(s.split, s.clip) for s in seqs}
    assert len({c for c in clips if c[0] != "walks"}) == 42
    assert len({c for c in clips if c[0] == "bvh"}) == 9
    assert len({c for c in clips if c[0] == "walks"}) == 5
    assert len(seqs) == 47 * 2 * 3 and len({s.name for s in seqs}) == len(seqs)
    assert {s.sensors for s in seqs} == {"totalcapture13", "sparse6"}
    assert {s.seed for s in seqs} == {1, 2, 3}
    assert all(s.methods == WIDE_ROWS and s.cameras == 1 and s.noise == "realistic"
               and not s.true_skeleton for s in seqs)
    assert ("fixed-lag", 10) in WIDE_ROWS and ("full", None) in WIDE_ROWS
    walks = {s.motion for s in seqs if s.split == "walks"}
    params = [walk_params(w) for w in sorted(walks)]
    assert all(20 <= p.duration_s <= 30 for p in params)
    assert {p.path for p in params} == {"circle", "figure8"}
    assert len({(p.height_m, p.speed_m_s, p.heading_deg) for p in params}) == 5
    # a short run: patterns pick clips and walks; other seeds and layouts
    few = wide_suite(bvh_dir.parent, seeds=(7,), sensors=("sparse6",),
                     clips=["walk_cmu07_0*", "walk2-*"])
    assert sorted({s.clip for s in few}) == ["walk2-figure8-28s"] + [
        f"walk_cmu07_0{k}" for k in (1, 2, 6, 7, 8, 9)]
    assert {(s.seed, s.sensors) for s in few} == {(7, "sparse6")}
    # without the data: the walks alone
    assert {s.split for s in wide_suite(tmp_path)} == {"walks"}


def test_a_walk_spec_takes_the_walk_parameters_and_names_a_bad_one():
    from fgposer.bench import walk_params

    p = walk_params("walk:figure8:28:height_m=1.8:heading_deg=90")
    assert (p.path, p.duration_s, p.height_m, p.heading_deg) == ("figure8", 28.0, 1.8, 90.0)
    assert walk_params("walk:circle:20").height_m == 1.75
    with pytest.raises(FgposerError, match="'colour=red'.*field one of"):
        walk_params("walk:circle:20:colour=red")
    with pytest.raises(FgposerError, match="height_m='tall': expected a number"):
        walk_params("walk:circle:20:height_m=tall")


def _fake(split, clip, sensors, seed, fl, pf, orient=4.0, status="ok", reason=""):
    """A wide-suite result as run_sequence_recorded gives it (only what the tables read)."""
    head = {"sequence": f"{split}/{clip}/{sensors}/seed{seed}", "split": split, "clip": clip,
            "sensors": sensors, "seed": seed, "true_skeleton": False}
    if status != "ok":
        return {**head, "status": status, "reason": reason, "methods": {}}

    def doc(v, smoothed=True):
        part = {"global_mpjpe_cm": v, "root_aligned_mpjpe_cm": v / 4,
                "orientation_error_deg": orient, "global_mpjpe_true_body_cm": v + 0.5}
        return {"online": part, **({"smoothed": {**part, "global_mpjpe_cm": v - 1}}
                                   if smoothed else {}), "restarts_pct": 1.0}

    return {**head, "status": "ok", "wall_s": 2.0,
            "methods": {"fixed-lag L10": doc(fl), "full": doc(pf, False),
                        "imu-only": doc(3 * pf, False)}}


def _fake_results():
    out = []
    for seed, (a, b) in zip((1, 2, 3), ((8.0, 20.0), (10.0, 22.0), (12.0, 24.0)), strict=True):
        out += [_fake("bvh", "clip_a", "totalcapture13", seed, a, b),
                _fake("bvh", "clip_a", "sparse6", seed, 2 * a, b)]
        out += [_fake("bvh", "clip_refused", lay, seed, 0, 0, status="refused",
                      reason="retarget: joint error 26.8 cm mean > 5 cm | spine\nmore")
                for lay in ("totalcapture13", "sparse6")]
        out.append(_fake("bvh", "clip_c", "totalcapture13", seed, 30.0, 25.0, orient=12.0))
        out.append(_fake("bvh", "clip_c", "sparse6", seed, 40.0, 50.0, orient=11.0)
                   if seed != 2 else _fake("bvh", "clip_c", "sparse6", seed, 0, 0,
                                           status="error", reason="RuntimeError: boom"))
        out += [_fake("bvh-train", "tune_d", lay, seed, 5.0, 9.0)
                for lay in ("totalcapture13", "sparse6")]
        out += [_fake("walks", "walk1-circle-24s", lay, seed, 6.0, 7.0)
                for lay in ("totalcapture13", "sparse6")]
    return out


def test_the_wide_tables_and_targets_from_a_results_list(tmp_path):
    from fgposer.bench import plot_wide, wide_cells, wide_markdown, wide_targets

    results = _fake_results()
    cells = wide_cells(results)
    a = cells["bvh"]["clip_a"]["totalcapture13"]
    assert a.value("fl") == pytest.approx(10.0) and a.value("fl_worst") == 12.0
    assert a.value("ratio") == pytest.approx(10.0 / 22.0)
    c6 = cells["bvh"]["clip_c"]["sparse6"]
    assert c6.seeds == [1, 3] and c6.failed == [(2, "error", "RuntimeError: boom")]
    assert c6.value("fl") == pytest.approx(40.0)

    text = wide_markdown(results, "# header\n")
    bvh = text.split("## data/bvh (reported): 3 clips")[1].split("\n\n")[1]
    assert "| clip | 13 IMUs: FL | 13 IMUs: FL worst seed | 13 IMUs: PF | 13 IMUs: FL/PF |" in bvh
    assert "6 IMUs: restarts % | notes |" in bvh
    row_a = next(line for line in bvh.splitlines() if line.startswith("| clip_a |"))
    assert row_a.startswith("| clip_a | 10.0 | 12.0 | 22.0 | 0.45 | 4.0 | 2.5 | 1.0 | 20.0 |")
    refused = next(line for line in bvh.splitlines() if line.startswith("| clip_refused |"))
    assert refused.startswith("| clip_refused | refused | refused |")
    # the reason, once, on one line, without the table's separator
    assert refused.endswith("| refused: retarget: joint error 26.8 cm mean > 5 cm / spine |")
    row_c = next(line for line in bvh.splitlines() if line.startswith("| clip_c |"))
    assert "| 40.0 |" in row_c and row_c.endswith("| 6 IMUs seed 2: error: RuntimeError: boom |")
    # mean, median and worst over the clips that ran (a and c)
    assert "| **mean** | 20.0 | 21.0 | 23.5 |" in bvh
    assert "| **worst clip** | 30.0 | 30.0 | 25.0 | 1.20 | 12.0 |" in bvh
    assert bvh.rstrip().endswith("| over 2 of 3 clips |")
    assert "## bvh-train (the tuning split): 1 clips" in text
    assert "## procedural walks: 1 clips" in text
    assert "| clip | 13 IMUs: FL smoothed | 13 IMUs: IMU-only | 13 IMUs: FL vs true body |" in text

    targets = {name: (measured, met) for name, measured, met in wide_targets(cells["bvh"])}
    assert targets["13 IMUs: fixed-lag global MPJPE, mean <= 10 cm"] == (
        "20.0 cm over 2 clips", "no")
    assert targets["13 IMUs: fixed-lag global MPJPE, worst clip <= 20 cm"] == (
        "30.0 cm (clip_c)", "no")
    assert targets["13 IMUs: fixed-lag no worse than per-frame on any clip"] == (
        "1 of 2 clips; worst FL/PF 1.20 (clip_c)", "no")
    assert targets["6 IMUs: fixed-lag no worse than per-frame on any clip"] == (
        "2 of 2 clips; worst FL/PF 0.91 (clip_a)", "yes")
    assert targets["13 IMUs: orientation error <= 10 deg on every clip"] == (
        "worst 12.0 deg (clip_c)", "no")
    assert targets["6 IMUs: fixed-lag mean <= 1.5x the 13 IMUs mean"] == (
        "30.0 / 20.0 cm = 1.50x over 2 clips", "yes")
    scored = targets["every clip scored (none refused, no sequence failed)"]
    assert scored == ("1 of 3; refused: clip_refused; errors: clip_c", "no")
    walks = {name: met for name, _, met in wide_targets(cells["walks"])}
    assert set(walks.values()) == {"yes"}
    assert "| target | data/bvh (reported) | met | bvh-train (the tuning split) | met |" in text

    paths = plot_wide(results, tmp_path / "figures")
    assert [p.name for p in paths] == ["wide_scatter.png", "wide_bars_bvh.png",
                                       "wide_bars_bvh-train.png", "wide_bars_walks.png"]
    assert all(p.stat().st_size > 5000 for p in paths)


def test_a_refused_clip_and_an_error_are_results_and_the_suite_goes_on(tmp_path):
    from fgposer.bench import run_suite

    clip = tmp_path / "cut-short.bvh"  # the loader refuses it (an FgposerError)
    clip.write_text("HIERARCHY\nROOT Hips\n{\n}\n")
    seqs = [Sequence("cut", str(clip), split="bvh", clip="cut"),
            Sequence("gone", str(tmp_path / "no-such-clip.bvh"), split="bvh", clip="gone"),
            Sequence("bad-layout", "walk:circle:7", sensors="no-such-layout", split="walks",
                     clip="bad-layout")]
    got = run_suite(seqs, tmp_path / "cache", jobs=1, keep_going=True).results
    assert [r["status"] for r in got] == ["refused", "error", "error"]
    assert got[0]["reason"].startswith(f"{clip}:4: expected a MOTION section")
    assert got[1]["reason"].startswith("FileNotFoundError: ")
    assert got[2]["reason"].startswith("FgposerError: ") and "no-such-layout" in got[2]["reason"]
    assert "Traceback" in got[2]["traceback"]
    assert got[2]["clip"] == "bad-layout" and got[2]["sensors"] == "no-such-layout"
    # a refusal is kept in the cache, an error is run again next time
    cached = [json.loads(p.read_text()) for p in (tmp_path / "cache").glob("*.json")]
    assert [r["sequence"] for r in cached] == ["cut"]
    with pytest.raises(FgposerError, match="no-such-layout"):  # without keep_going: raises
        run_suite(seqs[2:], tmp_path / "cache", jobs=1)


def test_the_bench_estimates_with_the_users_body_unless_told(monkeypatch):
    import fgposer.pipeline
    from fgposer.bench import run_sequence

    seen = []

    def fake_estimate_methods(rec, methods, skeleton=None, *args, **kwargs):
        seen.append(skeleton)
        raise KeyboardInterrupt  # stop here: the skeleton is what this test looks at

    monkeypatch.setattr(fgposer.pipeline, "estimate_methods", fake_estimate_methods)
    for true_skeleton in (False, True):
        with pytest.raises(KeyboardInterrupt):
            run_sequence(Sequence("w", "walk:straight:7", true_skeleton=true_skeleton))
    assert seen[0] is None  # Estimator's own choice, as `fgposer run` makes it
    assert seen[1] is not None and seen[1].height_m == 1.75


def test_the_true_body_score_counts_a_limb_length_error():
    from types import SimpleNamespace

    from fgposer.bench import true_body_mpjpe_cm
    from fgposer.body import Skeleton, forward_kinematics
    from fgposer.recording import GroundTruth
    from fgposer.sim.walk import WalkParams, make_walk

    motion = make_walk(WalkParams(duration_s=7))
    body = Skeleton.from_height(1.75, segment_scale={"l_thigh": 1.1, "r_thigh": 1.1})
    pose = forward_kinematics(body, motion.T_world_pelvis, motion.q)
    rec = SimpleNamespace(truth=GroundTruth(motion.t_s, motion.T_world_pelvis, motion.q,
                                            pose.p_world_joint, body.joint_names))
    args = (motion.t_s, motion.T_world_pelvis, motion.q, rec)
    assert true_body_mpjpe_cm(body, *args) == pytest.approx(0.0, abs=1e-9)
    # the right angles on a body with the height's thighs: the knees and below are off
    off = true_body_mpjpe_cm(motion.skeleton, *args)
    assert 0.5 < off < 5.0


def test_bench_suite_wide_runs_its_sequences_and_writes_the_report(tmp_path, monkeypatch,
                                                                    capsys):
    import fgposer.bench
    from fgposer.cli import main

    ran = {}

    def fake_run_suite(seqs, cache_dir, jobs=2, progress=None, executor=None,
                       keep_going=False):
        ran.update(seqs=seqs, jobs=jobs, keep_going=keep_going)
        return BenchResult(_fake_results())

    monkeypatch.setattr(fgposer.bench, "run_suite", fake_run_suite)
    out = tmp_path / "wide"
    code = main(["bench", "--suite", "wide", "--seeds", "4,5", "--sensors", "sparse6",
                 "--clips", "walk1-*,walk2-*", "--data", str(tmp_path), "--jobs", "1",
                 "-o", str(out)])
    assert code == 0
    seqs = ran["seqs"]
    assert ran["keep_going"] and ran["jobs"] == 1
    assert [s.clip for s in seqs] == ["walk1-circle-24s"] * 2 + ["walk2-figure8-28s"] * 2
    assert {(s.seed, s.sensors, s.true_skeleton) for s in seqs} == {(4, "sparse6", False),
                                                                  (5, "sparse6", False)}
    text = (out / "wide.md").read_text()
    assert text.startswith("# fgposer bench --suite wide")
    assert "## Issue-24 targets" in text and "| clip_refused | refused |" in text
    assert (out / "figures" / "wide_scatter.png").is_file()
    assert "![wide_scatter](figures/wide_scatter.png)" in text
    assert len(json.loads((out / "wide.json").read_text())) == len(_fake_results())
    assert "## Issue-24 targets" in capsys.readouterr().out
    # --true-skeleton reaches the sequences
    assert main(["bench", "--suite", "wide", "--true-skeleton", "--clips", "walk1-*",
                 "--data", str(tmp_path), "-o", str(out)]) == 0
    assert all(s.true_skeleton for s in ran["seqs"]) and len(ran["seqs"]) == 2 * 3


def test_bench_suite_wide_mistakes_are_one_line(tmp_path, capsys):
    from fgposer.cli import main

    for argv, expected in (
            (["--suite", "wide", "--quick"], "--quick: not with --suite wide"),
            (["--suite", "wide", "--seeds", "1,x"], "--seeds '1,x': expected distinct integers"),
            (["--suite", "wide", "--clips", "nothing-*"], "--clips 'nothing-*': matches no"),
            (["--suite", "wide", "--cameras", "1,2"], "--cameras 1,2: --suite wide takes one"),
            (["--suite", "wide", "--sensors", "no-such"], "no-such"),
            (["--seeds", "1,2"], "--seeds and --clips: for --suite wide only")):
        code = main(["bench", *argv, "--data", str(tmp_path), "-o", str(tmp_path / "o")])
        err = capsys.readouterr().err.strip()
        assert code == 2, argv
        assert err.startswith("fgposer bench: error: ") and expected in err, err
        assert "\n" not in err
    assert not (tmp_path / "o").exists()
