"""Configuration: where the shipped configs live, and TOML loading with clear errors.

The repository's top-level ``configs/`` folder is installed as the package ``fgposer.configs``
(pyproject.toml), so the same relative names work from a checkout and from a wheel.
"""

from __future__ import annotations

import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any


def config_path(relative: str) -> Path:
    """Path of a shipped config file, e.g. ``config_path("sensors/totalcapture13.toml")``."""
    root = Path(__file__).resolve().parent / "configs"  # installed: fgposer/configs
    if not root.is_dir():  # a source checkout: the repository's configs/
        root = Path(__file__).resolve().parent.parent / "configs"
    path = root / relative
    if not path.is_file():
        raise FileNotFoundError(f"no shipped config {relative!r} (looked for {path})")
    return path


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; raise ValueError naming the file for a missing file or bad syntax."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ValueError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: invalid TOML: {err}") from None


def dataclass_from_table(cls, table: dict, where: str):
    """A frozen dataclass of numbers and booleans from a TOML table: unknown keys, a wrong
    type or a negative number raise ValueError naming ``where`` and the key."""
    known = {f.name: f.type for f in fields(cls)}
    unknown = set(table) - set(known)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}; expected some of "
                         f"{sorted(known)}")
    values = {}
    for key, value in table.items():
        if known[key] in ("bool", bool):
            if not isinstance(value, bool):
                raise ValueError(f"{where}: {key}: expected true or false, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, int | float) or value < 0:
            raise ValueError(f"{where}: {key}: expected a number >= 0, got {value!r}")
        values[key] = value
    return cls(**values)
