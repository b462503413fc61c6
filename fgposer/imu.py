"""IMU sensor layouts: which sensor sits on which body segment.

Shipped layouts live in ``configs/sensors/`` (``totalcapture13``, ``sparse6``); a layout file
is TOML with a ``name`` and a list of ``[[sensor]]`` tables, each with ``name`` and
``segment`` (a joint name or an anatomical alias from :mod:`fgposer.body.segments`).

Where a sensor sits on its bone: the placement tables (``LIMB_PLACEMENTS``,
``TIP_LANDMARKS``, ``TRUNK_PLACEMENTS``, ``TRUNK_JITTER_M``), shared by the simulator
(``fgposer.sim.imu.sensor_placement`` draws around them) and the estimator
(:func:`nominal_sensor_position`, their centre).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgposer.body import Skeleton
from fgposer.body.segments import canonical_segment
from fgposer.config import available_configs, load_config, shipped_config
from fgposer.errors import FgposerError
from fgposer.geometry import exp_so3


@dataclass(frozen=True)
class SensorLayout:
    """Sensor name -> canonical segment (joint) name, in the file's order.

    ``reference`` names the sensor strapped with its axes along its bone's axes (x forward,
    y left, z up in the T-pose), e.g. the pelvis sensor on the sacrum: the T-pose calibration
    takes the subject's heading in the IMU world from it (every other mounting is free).
    """

    name: str
    segments: dict[str, str]
    reference: str | None = None

    def __len__(self) -> int:
        return len(self.segments)

    def without(self, *sensors: str) -> SensorLayout:
        """The layout with some sensors removed (e.g. for the fewer-IMUs experiments)."""
        unknown = set(sensors) - set(self.segments)
        if unknown:
            raise FgposerError(f"layout {self.name}: no sensor(s) {sorted(unknown)}")
        kept = {s: seg for s, seg in self.segments.items() if s not in sensors}
        reference = self.reference if self.reference in kept else None
        return SensorLayout(f"{self.name}-minus-{len(sensors)}", kept, reference)


def available_sensor_layouts() -> list[str]:
    """Names of the shipped sensor layouts (``configs/sensors/*.toml``), sorted."""
    return available_configs("sensors")


def load_sensor_layout(name_or_path: str | Path) -> SensorLayout:
    """Load a shipped layout by name (see :func:`available_sensor_layouts`) or a layout file
    by path. ConfigError naming the file and the ``[[sensor]]`` entry for an unknown key, a
    missing or wrong value, a duplicate sensor or segment, or an unknown segment."""
    path = shipped_config("sensors", name_or_path, "sensor layout")
    top = load_config(path)
    name = top.get("name", str, path.stem)
    reference = top.get("reference", str, None, expected="the name of one of the sensors")
    top.expect("sensor")
    top.finish()
    segments: dict[str, str] = {}
    for entry in top.tables("sensor", required=True):
        sensor = entry.get("name", str, expected="the sensor's name (a string)")
        segment = entry.get("segment", str, expected="a body segment name")
        entry.finish()
        if sensor in segments:
            entry.fail("name", f"duplicate sensor {sensor!r}")
        entry.label = f"[[sensor]] {sensor!r}"
        try:
            segments[sensor] = canonical_segment(segment)
        except ValueError as err:
            entry.fail("segment", str(err))
        other = [s for s, seg in segments.items() if seg == segments[sensor] and s != sensor]
        if other:
            entry.fail("segment", f"sensor {other[0]!r} is on {segments[sensor]!r} already; "
                                  f"expected one sensor per segment")
    if reference is not None and reference not in segments:
        top.fail("reference", f"expected one of the sensors {list(segments)}, got "
                              f"{reference!r}")
    return SensorLayout(name, segments, reference)


# --------------------------------------------------------------------------- placement
# Shared by the simulator (which jitters around it) and the estimator (which needs a sensor's
# position on its bone for the acceleration term and cannot calibrate it from a T-pose).
# Where a sensor sits on each bone, for the left side and the midline, in the bone frame at
# rest (x forward, y left, z up; T-pose with arms along +-y, palms down). The right side is
# the mirror image (y -> -y). Each entry: (nominal outward surface normal, distance from the
# bone axis (min, max) in m, azimuth jitter about the bone axis in deg).
#
# Limb sensors sit halfway to the child joint (or, for hand and toes, which have none, to the
# landmark at their tip), 4-6 cm from the bone axis on the surface where straps usually go:
# upper arm lateral (up in the T-pose), forearm dorsal (up, palm down), thigh lateral, shank
# front (the tibia's flat anteromedial face lies within the jitter), foot dorsum; hand, toes
# and foot are thin, so their distance is smaller.
LIMB_PLACEMENTS: dict[str, tuple[tuple[float, float, float], tuple[float, float], float]] = {
    "neck": ((-1.0, 0.0, 0.0), (0.04, 0.06), 30.0),  # back of the neck
    "l_clavicle": ((0.0, 0.0, 1.0), (0.04, 0.06), 30.0),  # top of the shoulder girdle
    "l_shoulder": ((0.0, 0.0, 1.0), (0.04, 0.06), 45.0),  # upper arm, lateral
    "l_elbow": ((0.0, 0.0, 1.0), (0.04, 0.06), 30.0),  # forearm, dorsal
    "l_wrist": ((0.0, 0.0, 1.0), (0.015, 0.025), 20.0),  # back of the hand
    "l_hip": ((0.0, 1.0, 0.0), (0.04, 0.06), 45.0),  # thigh, lateral
    "l_knee": ((1.0, 0.0, 0.0), (0.04, 0.06), 45.0),  # shank, front
    "l_ankle": ((0.0, 0.0, 1.0), (0.02, 0.035), 20.0),  # foot dorsum
    "l_toe": ((0.0, 0.0, 1.0), (0.01, 0.02), 20.0),  # top of the toes
}
TIP_LANDMARKS = {"l_wrist": "l_index", "l_toe": "l_foot_index"}  # bones without a child joint
# Trunk sensors: halfway to the midline child joint, then this far (fraction of height, our
# estimate) along the surface normal, jittered +-TRUNK_JITTER_M in the surface plane.
# Pelvis on the sacrum: ~11 cm behind the hip centres (the PSIS, from a ~16 cm ASIS-PSIS
# depth with the hip centres ~5 cm behind the ASIS, Harrington et al. 2007, J. Biomech.
# 40:595-602) plus ~1 cm of soft tissue; lumbar and thoracic back; sternum front of chest.
TRUNK_PLACEMENTS: dict[str, tuple[tuple[float, float, float], float]] = {
    "pelvis": ((-1.0, 0.0, 0.0), 0.070),
    "spine1": ((-1.0, 0.0, 0.0), 0.060),
    "spine2": ((-1.0, 0.0, 0.0), 0.060),
    "spine3": ((1.0, 0.0, 0.0), 0.060),  # sternum
}
TRUNK_JITTER_M = 0.01


def sensor_position(skeleton: Skeleton, segment: str,
                    rng: np.random.Generator | None = None) -> np.ndarray:
    """Where a sensor sits on ``segment``'s bone (3,) m, bone frame, by the tables above.

    Without ``rng``: the nominal place, the centre of the ranges (head: the ``head_top``
    landmark; trunk: halfway to the midline child joint, out along the surface normal; limb:
    halfway along the bone, the middle distance out along the nominal normal). With ``rng``:
    a place drawn around it, as the simulator mounts its sensors: head and trunk +-
    ``TRUNK_JITTER_M`` in the surface plane (two uniform draws), a limb's azimuth about the
    bone axis within +- the table's jitter, then its distance from the axis within the
    table's range (one uniform draw each, in that order).
    """
    j = skeleton.joint_index(segment)
    name = skeleton.joint_names[j]
    side = name[:2] if name[:2] in ("l_", "r_") else ""
    key = "l_" + name[2:] if side else name
    mirror = np.array([1.0, -1.0, 1.0]) if side == "r_" else np.ones(3)
    children = np.flatnonzero(skeleton.parents == j)
    if name == "head":
        top = np.array(skeleton.landmarks["head_top"][1], dtype=float)
        if rng is None:
            return top
        return top + np.array([*rng.uniform(-TRUNK_JITTER_M, TRUNK_JITTER_M, size=2), 0.0])
    if key in TRUNK_PLACEMENTS:
        normal, depth = TRUNK_PLACEMENTS[key]
        child = next(c for c in children if abs(skeleton.offsets[c, 1]) < 1e-9)
        p = 0.5 * skeleton.offsets[child] + depth * skeleton.height_m * np.asarray(normal)
        if rng is None:
            return p
        # the trunk normals are +-x: the surface plane is y-z
        return p + np.array([0.0, *rng.uniform(-TRUNK_JITTER_M, TRUNK_JITTER_M, size=2)])
    normal, (r_min, r_max), azimuth_deg = LIMB_PLACEMENTS[key]
    if key in TIP_LANDMARKS:
        end = np.asarray(skeleton.landmarks[side + TIP_LANDMARKS[key][2:]][1], dtype=float)
    else:
        (child,) = children
        end = skeleton.offsets[child]
    axis = end / np.linalg.norm(end)
    n = np.asarray(normal) * mirror
    n = n - (n @ axis) * axis
    if rng is None:
        return 0.5 * end + 0.5 * (r_min + r_max) * n / np.linalg.norm(n)
    n /= np.linalg.norm(n)
    azimuth = np.deg2rad(rng.uniform(-azimuth_deg, azimuth_deg))
    n = exp_so3(azimuth * axis) @ n
    return 0.5 * end + rng.uniform(r_min, r_max) * n


def nominal_sensor_position(skeleton: Skeleton, segment: str) -> np.ndarray:
    """Where a sensor usually sits on ``segment``'s bone (3,) m, bone frame: the centre of
    the placements the simulator draws from (:func:`sensor_position` without a generator)."""
    return sensor_position(skeleton, segment)
