"""Which way the subject faces in the IMU world during the calibration hold.

The calibration (``fgposer.estimator.calibration``) needs psi, the angle about vertical of
the subject's forward axis in the IMU world during the hold: the hold fixes every other
degree of freedom of the mountings, but not this one (any rotation about vertical can move
from the heading into the mountings). It comes, first found, from

1. **an axis of the reference sensor known to point forward** (OpenSense's
   ``base_heading_axis``: e.g. ``"-z"`` for a sensor strapped on the sacrum with its z axis
   pointing backward): psi is the direction of that axis projected on the floor;
2. **walking**: the direction of the first steps after the hold (``fgposer.estimator.gait``),
   assuming the subject walks forward;
3. **the layout's convention**: a reference strapped with its axes along the pelvis (x
   forward, z up), accepted only when its z axis is within ``MAX_ASSUMED_TILT_DEG`` of
   vertical, and then with a warning.

Otherwise the calibration refuses: the heading cannot be told. When two of these are at
hand they are compared, and a disagreement beyond ``MAX_DISAGREEMENT_DEG`` is reported.
"""

from __future__ import annotations

import re

import numpy as np

from fgposer.errors import FgposerError
from fgposer.estimator import gait
from fgposer.geometry import yaw_of
from fgposer.recording import ImuStream

# a heading axis must point at least this far from vertical (deg) to give a direction
MIN_AXIS_ELEVATION_DEG = 30.0
# the layout's convention (x forward, z up) is assumed only for a reference this upright
MAX_ASSUMED_TILT_DEG = 30.0
MAX_DISAGREEMENT_DEG = 30.0  # two heading sources further apart than this: a warning
MAX_WALKING_SPREAD_DEG = 25.0  # single-step headings spread wider than this: a warning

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


def _angle_deg(a: float, b: float) -> float:
    return float(abs(np.rad2deg(np.angle(np.exp(1j * (a - b))))))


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


def subject_heading(imus: dict[str, ImuStream], reference: str,
                    R_imuworld_hold: dict[str, np.ndarray], hold_end_imu_s: float,
                    axis_spec: str | None = None) -> tuple[float, dict, list[str]]:
    """psi (rad), how it was found, and warnings (module docstring).

    Args:
        imus: the streams; reference: the sensor on the pelvis;
        R_imuworld_hold: sensor -> (3, 3) mean orientation over the hold;
        hold_end_imu_s: the hold's end, IMU clock (walking is looked for after it);
        axis_spec: the reference's forward axis (``"-z"``), if known.

    Returns:
        psi_rad; a report (``heading_source``: "axis <spec>", "walking" or "assumed x
        forward", ``heading_imuworld_deg``, and for walking ``walking_steps``,
        ``walking_spread_deg``, ``walking_method``, ``walking_window_s``); warnings.
    """
    R_ref = R_imuworld_hold[reference]
    warnings: list[str] = []
    walk = gait.walking_heading(imus, reference, R_ref, hold_end_imu_s)
    report: dict = {}
    if walk is not None:
        report.update({"walking_steps": walk.steps, "walking_spread_deg": walk.spread_deg,
                       "walking_method": walk.method,
                       "walking_window_s": [walk.window_s[0], walk.window_s[1]],
                       "walking_heading_deg": float(np.rad2deg(walk.psi_rad))})
    tilt = float(np.rad2deg(np.arccos(np.clip(R_ref[2, 2], -1.0, 1.0))))
    if axis_spec is not None:
        psi, source = axis_heading(R_ref, axis_spec), f"axis {axis_spec} of {reference}"
    elif walk is not None:
        psi, source = walk.psi_rad, "walking"
        if walk.spread_deg > MAX_WALKING_SPREAD_DEG:
            warnings.append(
                f"the heading from walking rests on {walk.steps} steps whose directions "
                f"spread {walk.spread_deg:.0f} deg; give the reference sensor's forward "
                f"axis (--heading-axis) if the subject did not walk straight ahead")
    elif tilt <= MAX_ASSUMED_TILT_DEG:
        psi = float(yaw_of(R_ref))
        source = "assumed x forward"
        warnings.append(
            f"the subject's heading assumes the {reference} sensor is strapped x forward, "
            f"z up (no heading axis given and no walking found to check it)")
    else:
        raise FgposerError(
            f"cannot tell which way the subject faces: the {reference} sensor is not strapped "
            f"z up (its z axis is {tilt:.0f} deg from vertical), no heading axis was given "
            f"and no walking was found after the hold; pass --heading-axis (the sensor axis "
            f"that points forward, e.g. -z) or record a few steps of walking")
    if walk is not None and source != "walking":
        gap = _angle_deg(psi, walk.psi_rad)
        report["heading_vs_walking_deg"] = gap
        if gap > MAX_DISAGREEMENT_DEG:
            warnings.append(
                f"the heading from {source} and from walking ({walk.steps} steps) differ by "
                f"{gap:.0f} deg: is the heading axis right, did the subject walk forward?")
    report.update({"heading_source": source,
                   "heading_imuworld_deg": float(np.rad2deg(psi)),
                   "reference_tilt_deg": tilt})
    return psi, report, warnings
