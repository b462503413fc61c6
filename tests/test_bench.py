"""The benchmark runner: parallel sequences, the cache, and Table-1-shaped markdown."""

import time

from fgposer.bench import BenchResult, Sequence, run_suite, suite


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
