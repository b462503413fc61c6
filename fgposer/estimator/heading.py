"""Which way the subject faces in the IMU world during the calibration hold.

The calibration (``fgposer.estimator.calibration``) needs psi, the angle about vertical of
the subject's forward axis in the IMU world during the hold: the hold fixes every other
degree of freedom of the mountings, but not this one (any rotation about vertical can move
from the heading into the mountings). Every source at hand is read, and the most reliable
one decides (:func:`choose_heading`), in this order:

1. **the camera** (``fgposer.estimator.camera_heading``): the motion after the hold seen in
   the image scores every yaw of the IMU world against the camera's; used when its cost
   curve has a clear minimum (margin at least ``MIN_CAMERA_MARGIN``, uncertainty at most
   ``MAX_CAMERA_SIGMA_DEG``). It then overrules everything else, loudly when a given axis
   is more than ``MAX_DISAGREEMENT_DEG`` off (the axis is probably wrong);
2. **an axis of the reference sensor known to point forward** (OpenSense's
   ``base_heading_axis``: e.g. ``"-z"`` for a sensor strapped on the sacrum with its z axis
   pointing backward): psi is the direction of that axis projected on the floor;
3. **walking**: the direction of the first steps after the hold (``fgposer.estimator.gait``),
   used only when the steps agree: forward by the knees' flexion (a backward-looking
   pattern is refused, never turned round) and spread at most ``MAX_WALKING_SPREAD_DEG``;
4. **the layout's convention**: a reference strapped with its axes along the pelvis (x
   forward, z up), accepted only when its z axis is within ``MAX_ASSUMED_TILT_DEG`` of
   vertical, and then with a warning.

Otherwise the calibration refuses: the heading cannot be told. The choice and why, and how
far each other source is from it and why it was not used, go into the report
(``heading_source``, ``heading_reason``, ``heading_candidates``); a source not used that
disagrees by more than ``MAX_DISAGREEMENT_DEG`` is a warning that says which one decided.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from fgposer.errors import FgposerError
from fgposer.estimator import gait
from fgposer.geometry import yaw_of

# a heading axis must point at least this far from vertical (deg) to give a direction
MIN_AXIS_ELEVATION_DEG = 30.0
# the layout's convention (x forward, z up) is assumed only for a reference this upright
MAX_ASSUMED_TILT_DEG = 30.0
MAX_DISAGREEMENT_DEG = 30.0  # a source not used further than this from the choice: a warning
MAX_WALKING_SPREAD_DEG = 25.0  # single-step headings spread wider than this: walking not used
# walking counts as forward when at least this share of its steps flex the knee against the
# direction of travel (backward walking is forward walking played backward: the knee then
# flexes along it), as backward when at most 1 - this share do
MIN_FORWARD_SHARE = 0.75
# the camera decides when the best yaw's cost is this many times below the best yaw more
# than camera_heading.MARGIN_AWAY_DEG away (measured on simulated walks, realistic noise:
# 2.5-2.7 with 13 IMUs, 1.24-1.26 with sparse6; a take without motion after the hold: 1.0)
MIN_CAMERA_MARGIN = 1.1
MAX_CAMERA_SIGMA_DEG = 5.0

_AXIS_RE = re.compile(r"^([+-]?)([xyzXYZ])$")


def parse_axis(spec: str) -> np.ndarray:
    """A sensor axis written ``x``, ``+y``, ``-z`` -> its unit vector (3,); ValueError else."""
    match = _AXIS_RE.match(str(spec).strip())
    if not match:
        raise FgposerError(f"heading axis {spec!r}: expected one of x, y, z with an optional "
                         f"sign, e.g. -z (the sensor axis that points forward)")
    axis = np.zeros(3)
    axis["xyz".index(match.group(2).lower())] = -1.0 if match.group(1) == "-" else 1.0
    return axis


def axis_heading(R_imuworld_ref: np.ndarray, axis_spec: str) -> float:
    """psi (rad) of the sensor axis ``axis_spec`` projected on the floor, from the
    reference's mean hold orientation (3, 3); ValueError if the axis is near vertical."""
    v = R_imuworld_ref @ parse_axis(axis_spec)
    elevation = float(np.rad2deg(np.arccos(np.clip(np.hypot(v[0], v[1]), 0.0, 1.0))))
    if elevation > 90.0 - MIN_AXIS_ELEVATION_DEG:
        raise FgposerError(
            f"heading axis {axis_spec}: during the hold it points {elevation:.0f} deg from "
            f"the floor plane, too close to vertical to tell which way the subject faces; "
            f"give the sensor axis that points forward")
    return float(np.arctan2(v[1], v[0]))


def _wrap_deg(a_rad: float) -> float:
    return float(np.rad2deg(np.angle(np.exp(1j * a_rad))))


@dataclass(frozen=True)
class HeadingChoice:
    """The heading decided, and how: ``psi_rad``, ``source`` ("camera", "axis <spec> of
    <reference>", "walking", "assumed x forward"), ``reason`` (one line for the user), a
    ``report`` for calibration.json and ``warnings``."""

    psi_rad: float
    source: str
    reason: str
    report: dict
    warnings: list[str]


def walking_verdict(walk: gait.WalkingHeading) -> str | None:
    """Why walking cannot give the heading, or None when its steps agree (forward, small
    spread)."""
    problems = []
    if walk.spread_deg > MAX_WALKING_SPREAD_DEG:
        problems.append(f"its {walk.steps} steps spread {walk.spread_deg:.0f} deg "
                        f"(at most {MAX_WALKING_SPREAD_DEG:g})")
    if walk.forward_share is not None and walk.forward_share < MIN_FORWARD_SHARE:
        pattern = ("a backward-looking pattern" if walk.forward_share <= 1 - MIN_FORWARD_SHARE
                   else "a mixed pattern")
        problems.append(f"the knees flex along the direction of travel in "
                        f"{100 * (1 - walk.forward_share):.0f}% of the steps ({pattern}: not "
                        f"forward walking)")
    return "; ".join(problems) or None


def choose_heading(reference: str, R_imuworld_ref: np.ndarray, axis_spec: str | None,
                   walk: gait.WalkingHeading | None, camera_psi_rad: float | None = None,
                   camera: dict | None = None) -> HeadingChoice:
    """Decide psi (module docstring) from the sources at hand.

    Args:
        reference: the sensor on the pelvis; R_imuworld_ref: (3, 3) its mean hold
            orientation.
        axis_spec: its forward axis, if given ("-z"); FgposerError if near vertical.
        walk: the walking heading (``gait.walking_heading``), if any steps were found.
        camera_psi_rad: psi implied by the camera's heading (the hold's yaw in the camera
            world minus the IMU world's yaw there), None without one; camera: its report
            (``CameraHeading.report()``: ``camera_margin``, ``camera_sigma_deg``, ...).
    """
    tilt = float(np.rad2deg(np.arccos(np.clip(R_imuworld_ref[2, 2], -1.0, 1.0))))
    report: dict = {"reference_tilt_deg": tilt}
    candidates: dict[str, dict] = {}
    usable: list[tuple[str, float, str]] = []  # (source, psi, reason) in order of trust

    if camera is not None and camera_psi_rad is not None:
        report.update(camera)
        margin, sigma = camera["camera_margin"], camera["camera_sigma_deg"]
        clear = margin >= MIN_CAMERA_MARGIN and sigma is not None \
            and sigma <= MAX_CAMERA_SIGMA_DEG
        spread = "no curvature" if sigma is None else f"+-{sigma:.1f} deg"
        why = f"motion in the image, margin {margin:.2f}x, {spread}"
        candidates["camera"] = {"psi_deg": _wrap_deg(camera_psi_rad), "clear": bool(clear)}
        if clear:
            usable.append(("camera", camera_psi_rad, why))
        else:
            candidates["camera"]["not_used"] = (
                f"no clear minimum ({why}; needs a margin of {MIN_CAMERA_MARGIN:g}x and "
                f"+-{MAX_CAMERA_SIGMA_DEG:g} deg: too little motion after the hold?)")
    if axis_spec is not None:
        psi_axis = axis_heading(R_imuworld_ref, axis_spec)
        source = f"axis {axis_spec} of {reference}"
        candidates[source] = {"psi_deg": _wrap_deg(psi_axis)}
        usable.append((source, psi_axis, "given"))
    if walk is not None:
        report.update({"walking_steps": walk.steps, "walking_spread_deg": walk.spread_deg,
                       "walking_method": walk.method,
                       "walking_window_s": [walk.window_s[0], walk.window_s[1]],
                       "walking_heading_deg": float(np.rad2deg(walk.psi_rad)),
                       "walking_forward_share": walk.forward_share})
        candidates["walking"] = {"psi_deg": _wrap_deg(walk.psi_rad)}
        refused = walking_verdict(walk)
        if refused is None:
            forward = ("" if walk.forward_share is None else
                       f", {100 * walk.forward_share:.0f}% forward")
            usable.append(("walking", walk.psi_rad,
                           f"{walk.steps} steps ({walk.method}), spread "
                           f"{walk.spread_deg:.0f} deg{forward}"))
        else:
            candidates["walking"]["not_used"] = refused
    if tilt <= MAX_ASSUMED_TILT_DEG:
        candidates["assumed x forward"] = {"psi_deg": _wrap_deg(yaw_of(R_imuworld_ref))}
        usable.append(("assumed x forward", float(yaw_of(R_imuworld_ref)),
                       f"the {reference} sensor strapped x forward, z up"))
    else:
        candidates["assumed x forward"] = {
            "not_used": f"the {reference} sensor's z axis is {tilt:.0f} deg from vertical"}
    if not usable:
        reasons = "; ".join(f"{k}: {v['not_used']}" for k, v in candidates.items()
                            if "not_used" in v)
        raise FgposerError(
            f"cannot tell which way the subject faces: the {reference} sensor is not strapped "
            f"z up (its z axis is {tilt:.0f} deg from vertical), no heading axis was given "
            f"and no usable walking or camera heading was found after the hold ({reasons}); "
            f"pass --heading-axis (the sensor axis that points forward, e.g. -z) or record a "
            f"few steps of walking in view of the camera")
    source, psi, why = usable[0]
    warnings: list[str] = []
    others = []
    for name, entry in candidates.items():
        if name == source or "psi_deg" not in entry:
            continue
        gap = abs(_wrap_deg(np.deg2rad(entry["psi_deg"]) - psi))
        entry["deg_from_choice"] = gap
        if "not_used" not in entry:
            entry["not_used"] = f"{source} decides"
        others.append(f"{name} {gap:.0f} deg off, not used: {entry['not_used']}")
        if gap > MAX_DISAGREEMENT_DEG and name != "assumed x forward":
            if source == "camera" and name.startswith("axis"):
                warnings.append(
                    f"the given heading axis ({name}) points {gap:.0f} deg from the heading "
                    f"the camera sees (margin {camera['camera_margin']:.2f}x): the axis is "
                    f"probably wrong; the camera's heading is used")
            else:
                warnings.append(f"heading from {source} ({why}); {name} is {gap:.0f} deg "
                                f"off and not used: {entry['not_used']}")
    if source == "assumed x forward":
        warnings.append(
            f"the subject's heading assumes the {reference} sensor is strapped x forward, "
            f"z up (no heading axis given, no clear camera heading and no agreeing walking "
            f"to check it)")
    reason = f"{source} ({why})" + "".join(f"; {o}" for o in others)
    report.update({"heading_source": source, "heading_reason": reason,
                   "heading_imuworld_deg": float(np.rad2deg(psi)),
                   "heading_candidates": candidates})
    if "walking" in candidates and source != "walking" and "deg_from_choice" in \
            candidates["walking"]:
        report["heading_vs_walking_deg"] = candidates["walking"]["deg_from_choice"]
    return HeadingChoice(psi, source, reason, report, warnings)
