"""The jobs the commands, the benchmark, the demo and the tools share: load a motion to
simulate, calibrate once and run each method, write the outputs whole.

The CLI only parses arguments and prints; what it runs is here.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

from fgposer.body import Skeleton
from fgposer.errors import FgposerError
from fgposer.estimator.calibration import Calibration
from fgposer.estimator.methods import MethodConfig
from fgposer.estimator.results import write_estimate
from fgposer.estimator.run import Estimate, Estimator
from fgposer.io.atomic import check_target, staged_directory
from fgposer.recording import Recording

RUN_MARKER = "frames.csv"  # what every run output holds (and a folder of other files does not)
COMPARE_MARKER = "timeline.rrd"


def load_motion(source: str = "walk", mapping: str | os.PathLike | None = None,
                walk=None, unit_m: float | None = None,
                template: str | os.PathLike | None = None, beyond_rom: bool = False):
    """A motion to simulate: the procedural walk (``source = "walk"``, ``walk`` its
    ``WalkParams``) or a BVH file retargeted to our skeleton, with the calibration protocol
    (the still hold, the foot stamp) in front. ``unit_m``: metres per BVH length unit (None:
    told from the figure's height); ``template``: where to write a joint-mapping template
    when the BVH's names are not matched or the retarget refuses (``retarget``'s self-check;
    ``beyond_rom`` lets motion beyond the range-of-motion table through, with a warning in
    the report). Returns (motion, retarget report or None)."""
    from fgposer.io.bvh import read_bvh
    from fgposer.sim.protocol import prepend_tpose
    from fgposer.sim.retarget import load_mapping, retarget
    from fgposer.sim.walk import WalkParams, make_walk

    if source == "walk":
        return make_walk(walk or WalkParams()), None
    bvh = read_bvh(source, unit_m=unit_m, drop_lead_in=True)
    motion, report = retarget(bvh, load_mapping(mapping) if mapping else None,
                              template=template, beyond_rom=beyond_rom)
    return prepend_tpose(motion), report


def parse_unit(text: str | None, flag: str = "--unit") -> float | None:
    """A BVH length unit: a name of ``fgposer.io.bvh.UNIT_CANDIDATES_M`` (m, cm, mm, inch,
    cmu) or metres per file unit as a number; None for None. FgposerError naming ``flag``."""
    from fgposer.io.bvh import UNIT_CANDIDATES_M

    if text is None:
        return None
    if text in UNIT_CANDIDATES_M:
        return UNIT_CANDIDATES_M[text]
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (0 < value < float("inf")):
        raise FgposerError(f"{flag} {text!r}: expected {', '.join(UNIT_CANDIDATES_M)} or metres "
                           f"per file unit (a positive number, e.g. 0.0254)")
    return value


def estimate_methods(
    rec: Recording,
    methods: Sequence[MethodConfig],
    skeleton: Skeleton | None = None,
    calibration: Calibration | None = None,
    *,
    clock_offset_s: float | None = None,
    reference: str | None = None,
    pose: str | None = None,
    heading_axis: str | None = None,
    progress: Callable[[str], Callable[[int, int], None] | None] | None = None,
    on_calibrated: Callable[[Calibration], None] | None = None,
    uncertainty: bool = False,
) -> tuple[list[Estimate], Calibration]:
    """Calibrate once (unless ``calibration`` is given) and run every method on ``rec``.

    ``progress(method name)`` gives each run's progress callback; ``on_calibrated`` is told
    the calibration before the first run (to print it); ``uncertainty``: each estimate's
    root covariance too (``Estimate.root_cov``, slower). Returns the estimates, in order, and
    the calibration they share. An interrupt (Ctrl-C, SIGTERM) stops the method being run:
    its estimate is the frames done (``Estimate.partial``) and the later methods are not run.
    """
    estimates = []
    for method in methods:
        estimator = Estimator(rec, method, skeleton, calibration, clock_offset_s,
                              reference=reference, pose=pose, heading_axis=heading_axis,
                              uncertainty=uncertainty)
        if calibration is None and on_calibrated is not None:
            on_calibrated(estimator.calibration)
        calibration = estimator.calibration
        estimates.append(estimator.run(progress(method.name) if progress else None))
        if estimates[-1].partial:
            break
    return estimates, calibration


def write_run(out: str | os.PathLike, rec: Recording, est: Estimate,
              timeline: bool = True, connect: str | None = None,
              exports: Sequence[str] = (), unit: str = "cm", overwrite: bool = True) -> dict:
    """One method's outputs (poses, frames.csv, calibration.json, metrics.json, and
    timeline.rrd unless ``timeline`` is False) written whole to ``out``, replacing an earlier
    run there; ``connect``: a rerun viewer's URL (``viz.viewer_url``) that gets the timeline
    as it is written; ``exports``: formats of ``fgposer.export`` (``bvh``, ``trc``, ...)
    written beside them (BVH lengths in ``unit``); an earlier run output at ``out`` is
    replaced whole only with ``overwrite``. Returns the metrics document."""
    from fgposer import viz
    from fgposer.export import export_estimate

    with staged_directory(out, RUN_MARKER, "an fgposer run output", overwrite) as stage:
        doc = write_estimate(est, rec, stage)
        if exports:
            export_estimate(est, stage, tuple(exports), unit)
        if timeline:
            viz.write_timeline(stage / "timeline.rrd", rec, [est], connect=connect)
    if not timeline and connect:
        viz.write_timeline(None, rec, [est], connect=connect)  # the viewer only
    return doc


def write_comparison(out: str | os.PathLike, rec: Recording, estimates: Sequence[Estimate],
                     extras: Callable[[Path], None] | None = None,
                     what: str = "an fgposer compare output",
                     connect: str | None = None, overwrite: bool = True) -> list[dict]:
    """Several methods' outputs, one folder each (``out/<method>/``), and one timeline with
    them side by side (``out/timeline.rrd``), written whole. ``extras(stage)`` may add files
    (the demo's recording). Returns each method's metrics."""
    from fgposer import viz

    with staged_directory(out, COMPARE_MARKER, what, overwrite) as stage:
        if extras is not None:
            extras(stage)
        docs = [write_estimate(est, rec, stage / est.method) for est in estimates]
        viz.write_timeline(stage / "timeline.rrd", rec, list(estimates), connect=connect)
    return docs


def check_output(path: str | os.PathLike, marker: str, what: str,
                 overwrite: bool = True) -> None:
    """Refuse, before any work, an output folder that cannot be written, holds other files
    than an earlier output of this kind, or holds one and ``overwrite`` is not given
    (``staged_directory`` would refuse it only at the end)."""
    check_target(path, marker, what, overwrite)


__all__ = ["check_output", "estimate_methods", "load_motion", "parse_unit", "write_comparison",
           "write_run"]
