"""The rerun timeline, read back with rerun's own reader."""

from collections import defaultdict
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader

from fgposer import viz

PACKAGE = Path(__file__).resolve().parents[1] / "fgposer"


def read(path: Path):
    rows, timelines, static = defaultdict(int), set(), set()
    for chunk in RrdReader(path).stream():
        entity = chunk.entity_path
        if chunk.is_static:
            static.add(entity)
        else:
            rows[entity] += chunk.num_rows
            timelines |= set(chunk.timeline_names)
    return rows, timelines, static


def test_timeline_has_the_promised_entities_and_frames(estimates, tmp_path):
    rec, (full, fixed) = estimates
    path = viz.write_timeline(tmp_path / "timeline.rrd", rec, [full, fixed])
    rows, timelines, static = read(path)
    F = len(fixed.t_s)
    assert {"frame", "time"} <= timelines
    assert {"/world", "/world/floor", "/world/cam0"} <= static
    for method in ("full", "fixed-lag"):
        assert rows[f"/world/{method}/skeleton"] == F
        assert rows[f"/world/{method}/imus"] == F
        assert rows[f"/world/{method}/contacts"] == F
        assert rows[f"/world/{method}/ankle_targets"] == F
        for part in ("detections", "model", "outliers"):
            assert rows[f"/world/cam0/{method}/{part}"] == F
        assert rows[f"/plots/{method}/global_error_cm"] == F
        assert rows[f"/plots/{method}/solve_ms"] == F
        assert rows[f"/plots/{method}/cost/orientation"] == F
        assert rows[f"/plots/{method}/contact_confidence/left"] == F
        assert rows[f"/plots/{method}/lower_foot/right"] == F
    assert rows["/world/fixed-lag/smoothed"] == F and "/world/full/smoothed" not in rows
    assert rows["/world/truth/skeleton"] == F
    assert rows["/log/fixed-lag"] >= 1  # the flag changes as text entries


def test_only_viz_imports_rerun():
    importers = [p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py")
                 if "import rerun" in p.read_text() or "from rerun" in p.read_text()]
    assert importers == ["viz.py"]


def test_diagnostics_have_one_row_per_frame(estimates):
    _, (full, fixed) = estimates
    for est in (full, fixed):
        F = len(est.t_s)
        assert est.diagnostics["contact_confidence"].shape == (F, 2)
        assert est.diagnostics["biweight/cam0"].shape == (F, 17)
        assert np.isin(est.diagnostics["lower_foot"], (0.0, 1.0)).all()
