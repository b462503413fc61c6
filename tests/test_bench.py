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
