"""IMU sensor layouts: which sensor sits on which body segment.

Shipped layouts live in ``configs/sensors/`` (``totalcapture13``, ``sparse6``); a layout file
is TOML with a ``name`` and a list of ``[[sensor]]`` tables, each with ``name`` and
``segment`` (a joint name or an anatomical alias from :mod:`fgposer.body.segments`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgposer.body import Skeleton
from fgposer.body.segments import canonical_segment
from fgposer.config import config_path, load_toml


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
            raise ValueError(f"layout {self.name}: no sensor(s) {sorted(unknown)}")
        kept = {s: seg for s, seg in self.segments.items() if s not in sensors}
        reference = self.reference if self.reference in kept else None
        return SensorLayout(f"{self.name}-minus-{len(sensors)}", kept, reference)


def load_sensor_layout(name_or_path: str | Path) -> SensorLayout:
    """Load a shipped layout by name ("totalcapture13") or a layout file by path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = config_path(f"sensors/{name_or_path}.toml")
    doc = load_toml(path)
    sensors = doc.get("sensor")
    if not isinstance(sensors, list) or not sensors:
        raise ValueError(f"{path}: expected a list of [[sensor]] tables with name and segment")
    segments: dict[str, str] = {}
    for i, entry in enumerate(sensors):
        if not isinstance(entry, dict) or not {"name", "segment"} <= entry.keys():
            raise ValueError(f"{path}: [[sensor]] number {i + 1}: expected keys 'name' and "
                             f"'segment', got {entry!r}")
        name = entry["name"]
        if name in segments:
            raise ValueError(f"{path}: [[sensor]] number {i + 1}: duplicate sensor {name!r}")
        try:
            segments[name] = canonical_segment(entry["segment"])
        except ValueError as err:
            raise ValueError(f"{path}: [[sensor]] {name!r}: {err}") from None
    if len(set(segments.values())) != len(segments):
        raise ValueError(f"{path}: two sensors on one segment; expected one sensor per segment")
    reference = doc.get("reference")
    if reference is not None and reference not in segments:
        raise ValueError(f"{path}: reference = {reference!r} is not one of the sensors "
                         f"{list(segments)}")
    return SensorLayout(str(doc.get("name", path.stem)), segments, reference)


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
_LIMB: dict[str, tuple[tuple[float, float, float], tuple[float, float], float]] = {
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
_TIP_LANDMARK = {"l_wrist": "l_index", "l_toe": "l_foot_index"}  # bones without a child joint
# Trunk sensors: halfway to the midline child joint, then this far (fraction of height, our
# estimate) along the surface normal, jittered +-_TRUNK_JITTER_M in the surface plane.
# Pelvis on the sacrum: ~11 cm behind the hip centres (the PSIS, from a ~16 cm ASIS-PSIS
# depth with the hip centres ~5 cm behind the ASIS, Harrington et al. 2007, J. Biomech.
# 40:595-602) plus ~1 cm of soft tissue; lumbar and thoracic back; sternum front of chest.
_TRUNK: dict[str, tuple[tuple[float, float, float], float]] = {
    "pelvis": ((-1.0, 0.0, 0.0), 0.070),
    "spine1": ((-1.0, 0.0, 0.0), 0.060),
    "spine2": ((-1.0, 0.0, 0.0), 0.060),
    "spine3": ((1.0, 0.0, 0.0), 0.060),  # sternum
}
_TRUNK_JITTER_M = 0.01


def nominal_sensor_position(skeleton: Skeleton, segment: str) -> np.ndarray:
    """Where a sensor usually sits on ``segment``'s bone (3,) m, bone frame: the centre of
    the placements the simulator draws from (the tables above)."""
    j = skeleton.joint_index(segment)
    name = skeleton.joint_names[j]
    side = name[:2] if name[:2] in ("l_", "r_") else ""
    key = "l_" + name[2:] if side else name
    mirror = np.array([1.0, -1.0, 1.0]) if side == "r_" else np.ones(3)
    children = np.flatnonzero(skeleton.parents == j)
    if name == "head":
        return np.array(skeleton.landmarks["head_top"][1], dtype=float)
    if key in _TRUNK:
        normal, depth = _TRUNK[key]
        child = next(c for c in children if abs(skeleton.offsets[c, 1]) < 1e-9)
        return 0.5 * skeleton.offsets[child] + depth * skeleton.height_m * np.asarray(normal)
    normal, (r_min, r_max), _ = _LIMB[key]
    if key in _TIP_LANDMARK:
        end = skeleton.landmarks[side + _TIP_LANDMARK[key][2:]][1]
    else:
        end = skeleton.offsets[children[0]]
    axis = end / np.linalg.norm(end)
    n = np.asarray(normal) * mirror
    n = n - (n @ axis) * axis
    return 0.5 * end + 0.5 * (r_min + r_max) * n / np.linalg.norm(n)
