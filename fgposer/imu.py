"""IMU sensor layouts: which sensor sits on which body segment.

Shipped layouts live in ``configs/sensors/`` (``totalcapture13``, ``sparse6``); a layout file
is TOML with a ``name`` and a list of ``[[sensor]]`` tables, each with ``name`` and
``segment`` (a joint name or an anatomical alias from :mod:`fgposer.body.segments`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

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
