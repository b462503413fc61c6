"""Configuration: where the shipped configs live, and one strict reader for TOML files.

The repository's top-level ``configs/`` folder is installed as the package ``fgposer.configs``
(pyproject.toml), so the same relative names work from a checkout and from a wheel:
:func:`config_path` finds one file, :func:`available_configs` lists a folder's presets.

Every config file is read through :class:`ConfigTable`: typed lookups that check kinds exactly
(an integer is an ``int`` and never a bool, a number is an ``int`` or ``float`` and never a
bool, a flag is ``true`` or ``false``), tables and arrays of tables, and :meth:`finish`, which
refuses any key that was not asked for. A mistake raises :class:`ConfigError`, one line that
starts with the file, names the table and the key, and says what was expected::

    m.toml: lag: expected an integer >= 1, got 'ten'
    best.toml: [keypoints]: unknown key 'lamm' (did you mean 'lam'?); expected 'enabled', ...

:func:`dataclass_from_table` reads a frozen dataclass the same way, driven by its field types.
"""

from __future__ import annotations

import difflib
import math
import tomllib
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import MISSING as _NO_DEFAULT
from dataclasses import fields, is_dataclass, replace
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from fgposer.errors import FgposerError, MissingFileError

__all__ = [
    "MISSING", "ConfigError", "ConfigTable", "available_configs", "config_dir", "config_path",
    "dataclass_from_table", "load_config", "load_toml", "printable", "shipped_config",
]


class ConfigError(FgposerError):
    """A config file is missing, not TOML, or holds a wrong key or value. The message starts
    with the file's path, then names the table and the key and says what was expected."""


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


MISSING: Any = _Missing()
"""Default of :meth:`ConfigTable.get`: the key is required."""

_KIND_NAMES = {int: "an integer", float: "a number", bool: "true or false", str: "a string",
               list: "a list", dict: "a table"}


# --------------------------------------------------------------------------- shipped configs


def _root() -> Path:
    root = Path(__file__).resolve().parent / "configs"  # installed: fgposer/configs
    if not root.is_dir():  # a source checkout: the repository's configs/
        root = Path(__file__).resolve().parent.parent / "configs"
    return root


def config_dir(folder: str = "") -> Path:
    """The folder of shipped configs, or one of its subfolders (``config_dir("methods")``)."""
    path = _root() / folder
    if not path.is_dir():
        raise MissingFileError(f"no shipped config folder {folder!r} (looked for {path})")
    return path


def config_path(relative: str) -> Path:
    """Path of a shipped config file, e.g. ``config_path("sensors/totalcapture13.toml")``."""
    path = _root() / relative
    if not path.is_file():
        raise MissingFileError(f"no shipped config {relative!r} (looked for {path})")
    return path


def available_configs(folder: str) -> list[str]:
    """Names (file stems, sorted) of the shipped ``configs/<folder>/*.toml``, e.g.
    ``available_configs("methods")``; [] for a folder that does not exist."""
    path = _root() / folder
    if not path.is_dir():
        return []
    return sorted(p.stem for p in path.glob("*.toml") if p.is_file())


def shipped_config(folder: str, name_or_path: str | Path, what: str) -> Path:
    """The file a name or path stands for: a name without suffix (``"full"``) is a shipped
    ``configs/<folder>/<name>.toml``, anything else a path. ValueError for an unknown name,
    listing the shipped ones; ``what`` names the kind of config ("method", "noise profile")."""
    path = Path(name_or_path)
    if path.suffix:
        return path
    names = available_configs(folder)
    if str(name_or_path) not in names:
        raise FgposerError(f"unknown {what} {str(name_or_path)!r}; expected one of "
                         f"{', '.join(names) or '(none shipped)'} or a {what} TOML file")
    return config_path(f"{folder}/{name_or_path}.toml")


# --------------------------------------------------------------------------- files


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; raise ConfigError naming the file for a missing file or bad syntax."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: expected a TOML file, got a folder") from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: expected UTF-8 text ({err})") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None
    except ValueError as err:  # tomllib's own, e.g. an integer of more than 4300 digits
        raise ConfigError(f"{path}: invalid TOML: {err}") from None
    except OSError as err:
        raise ConfigError(f"{path}: cannot read ({err.strerror or err})") from None


def load_config(path: str | Path) -> ConfigTable:
    """A TOML file's top level as a :class:`ConfigTable` (errors name ``path``)."""
    return ConfigTable(load_toml(path), path)


# --------------------------------------------------------------------------- the reader


def _listing(values: Iterable[Any]) -> str:
    return ", ".join(repr(v) for v in values)


def _shape_text(shape: Sequence[int | None]) -> str:
    if len(shape) == 1:
        return "a list of numbers" if shape[0] is None else f"a list of {shape[0]} numbers"
    if len(shape) == 2 and None not in shape:
        return f"{shape[0]} rows of {shape[1]} numbers"
    return "numbers of shape (" + ", ".join("n" if n is None else str(n) for n in shape) + ")"


def _show(value: Any) -> str:
    """A value as messages show it: like repr, but booleans as TOML writes them."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return repr(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def printable(text: str) -> str:
    """``text`` for a one-line message: characters that do not print (a newline in a TOML
    key, say) escaped as repr escapes them."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _is_finite(number: int | float) -> bool:
    """True for a finite float or an int that a float holds (TOML integers have any size)."""
    try:
        return math.isfinite(number)
    except OverflowError:
        return False


def _flattened(value: Any) -> list[Any]:
    return [x for v in value for x in _flattened(v)] if isinstance(value, list) else [value]


def _nested_numbers(value: Any, shape: Sequence[int | None]) -> bool:
    if not shape:
        return _is_number(value)
    if not isinstance(value, list) or (shape[0] is not None and len(value) != shape[0]):
        return False
    return all(_nested_numbers(v, shape[1:]) for v in value)


class ConfigTable:
    """One table of a config file, read strictly.

    ``data`` is the table (a dict), ``path`` the file it came from (every message starts with
    it), ``table`` its dotted name, kept as ``.name`` ("" for the top level, or e.g.
    "terms.keypoints"); ``label`` overrides how messages show the table (default
    ``[table]``). ``error`` is the exception class raised (a ValueError subclass;
    :class:`ConfigError` by default).

    Each lookup records its key as expected; :meth:`finish` then refuses every other key.
    Messages: ``PATH: [table] key: expected ..., got ...``, ``PATH: [table]: missing key 'k';
    expected ...``, ``PATH: [table]: unknown key 'k'; expected 'a', 'b'`` (no ``[table]`` at
    the top level).
    """

    def __init__(self, data: Any, path: str | Path, table: str = "", *,
                 label: str | None = None, error: type[ValueError] = ConfigError) -> None:
        self.path = str(path)
        self.name = table
        self.label = f"[{table}]" if label is None and table else (label or "")
        self.error = error
        self._expected: dict[str, None] = {}
        if not isinstance(data, Mapping):
            self.fail(None, f"expected a table, got {_show(data)}")
        self.data: Mapping[str, Any] = data

    # ----------------------------------------------------------------- errors

    def where(self, key: str | None = None) -> str:
        """How messages name the table (and key): ``PATH: [table] key``."""
        parts = [printable(p) for p in (self.label, key) if p]
        return f"{self.path}: {' '.join(parts)}" if parts else self.path

    def fail(self, key: str | None, message: str) -> NoReturn:
        """Raise ``error`` naming the file, the table and ``key`` (None: the table itself)."""
        raise self.error(f"{self.where(key)}: {message}")

    # ----------------------------------------------------------------- lookups

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def keys(self) -> list[str]:
        """The keys the file holds, in the file's order."""
        return list(self.data)

    def expect(self, *keys: str) -> None:
        """Accept ``keys`` in :meth:`finish` without reading them here."""
        self._expected.update(dict.fromkeys(keys))

    def _lookup(self, key: str, default: Any, expected: str) -> Any:
        self.expect(key)
        if key not in self.data:
            if default is MISSING:
                self.fail(None, f"missing key {key!r}; expected {expected}")
            return default
        return self.data[key]

    def get(self, key: str, kind: type, default: Any = MISSING, *, expected: str | None = None,
            choices: Iterable[Any] | None = None, minimum: float | None = None) -> Any:
        """The value of ``key``, of exactly ``kind``: int (an int, not a bool), float (an int
        or a finite float, not a bool; returned as float), bool, str, list or dict.

        ``default`` is returned as given when the key is absent (MISSING: the key is
        required). ``choices`` restricts the value to a set; ``minimum`` bounds a number from
        below. ``expected`` replaces the generated description in messages.
        """
        if kind not in _KIND_NAMES:
            raise TypeError(f"ConfigTable.get: unsupported kind {kind!r}")
        if choices is not None:
            choices = tuple(choices)
        if expected is None:
            expected = _KIND_NAMES[kind]
            if choices is not None:
                expected = f"one of {_listing(choices)}"
            elif minimum is not None:
                expected += f" >= {minimum:g}"
        value = self._lookup(key, default, expected)
        if key not in self.data:
            return value
        if kind is float:
            ok = _is_number(value)
        elif kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok = isinstance(value, kind)
        if not ok:
            self.fail(key, f"expected {expected}, got {_show(value)}")
        if kind is int and not -(2**63) <= value < 2**63:  # TOML's; tomllib reads any size
            self.fail(key, f"expected a 64-bit integer, got {_show(value)}")
        if kind is float and not _is_finite(value):
            self.fail(key, f"expected a finite number, got {_show(value)}")
        if choices is not None and value not in choices:
            self.fail(key, f"expected {expected}, got {_show(value)}")
        if minimum is not None and not value >= minimum:
            self.fail(key, f"expected {expected}, got {_show(value)}")
        return float(value) if kind is float else value

    def numbers(self, key: str, shape: Sequence[int | None], default: Any = MISSING, *,
                expected: str | None = None) -> Any:
        """A (nested) list of numbers of ``shape`` (None: any length) as a float array, e.g.
        ``numbers("K", (3, 3))``; every entry an int or a finite float, never a bool."""
        expected = expected or _shape_text(shape)
        value = self._lookup(key, default, expected)
        if key not in self.data:
            return value
        if not _nested_numbers(value, shape):
            self.fail(key, f"expected {expected}, got {_show(value)}")
        if not all(_is_finite(v) for v in _flattened(value)):
            self.fail(key, f"expected finite numbers, got {_show(value)}")
        return np.array(value, dtype=float)

    def table(self, key: str, default: Any = MISSING) -> ConfigTable | Any:
        """The subtable ``[key]`` as a ConfigTable; if absent, ``default`` (a dict default is
        returned as a ConfigTable too, so ``table("imu", {})`` reads an empty table)."""
        name = f"{self.name}.{key}" if self.name else key
        value = self._lookup(key, default, f"a table [{name}]")
        if key not in self.data and not isinstance(value, Mapping):
            return value
        if not isinstance(value, Mapping):
            self.fail(key, f"expected a table [{name}], got {_show(value)}")
        return ConfigTable(value, self.path, name, error=self.error)

    def subtables(self, key: str, what: str = "name", *,
                  required: bool = False) -> dict[str, ConfigTable]:
        """The ``[key.<what>]`` tables, by name in the file's order ({} if there are none;
        ``required``: at least one)."""
        outer = self.table(key, None)
        if outer is None or not outer.data:
            if required:
                name = f"{self.name}.{key}" if self.name else key
                self.fail(None, f"expected at least one [{name}.<{what}>] table")
            return {}
        return {name: outer.table(name) for name in outer.keys()}

    def tables(self, key: str, *, required: bool = False) -> list[ConfigTable]:
        """The ``[[key]]`` array of tables, in order ([] if absent; ``required``: at least
        one); each is labelled ``[[key]] number i`` in messages."""
        value = self._lookup(key, [] if not required else MISSING,
                             f"a list of [[{key}]] tables")
        if not isinstance(value, list) or (required and not value):
            self.fail(key, f"expected a list of [[{key}]] tables, got {_show(value)}")
        out = []
        for i, entry in enumerate(value):
            label = f"[[{key}]] number {i + 1}"
            if not isinstance(entry, Mapping):
                self.fail(None, f"{label}: expected a table, got {_show(entry)}")
            out.append(ConfigTable(entry, self.path, key, label=label, error=self.error))
        return out

    def finish(self) -> None:
        """Refuse every key that no lookup asked for, listing the expected ones."""
        unknown = [key for key in self.data if key not in self._expected]
        if not unknown:
            return
        expected = list(self._expected)
        names = []
        for key in unknown:
            close = difflib.get_close_matches(key, expected, n=1)
            names.append(f"{key!r} (did you mean {close[0]!r}?)" if close else repr(key))
        self.fail(None, f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(names)}; "
                        f"expected {_listing(expected) or 'no keys'}")


# --------------------------------------------------------------------------- dataclasses


def _field_kind(cls: type, name: str, hint: Any) -> type:
    if hint in (bool, int, float, str) or is_dataclass(hint):
        return hint
    raise TypeError(f"dataclass_from_table: {cls.__name__}.{name} has type {hint!r}; "
                    f"expected bool, int, float, str or a dataclass")


def dataclass_from_table(cls: type, table: ConfigTable | Mapping, where: str | None = None, *,
                         base: Any = None) -> Any:
    """A frozen dataclass read from a table, checked by its field types: a bool field takes
    true or false, an int field an integer >= 0 (not a bool), a float field a number >= 0
    (int or float, stored as float), a str field a string, a dataclass field a subtable.

    Keys the table leaves out keep ``base``'s values (default: the field defaults; a field
    without a default is then required). Unknown keys, a wrong kind or a negative number raise
    ConfigError naming the file, the table and the key. ``table`` is a ConfigTable, or a dict
    read as the file ``where``.
    """
    if not isinstance(table, ConfigTable):
        table = ConfigTable(table, where or cls.__name__)
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    absent = object()
    for f in fields(cls):
        if not f.init:
            continue
        kind = _field_kind(cls, f.name, hints[f.name])
        has_default = base is not None or f.default is not _NO_DEFAULT \
            or f.default_factory is not _NO_DEFAULT
        default = absent if has_default else MISSING
        if is_dataclass(kind):
            sub = table.table(f.name, default)
            if sub is not absent:
                values[f.name] = dataclass_from_table(
                    kind, sub, base=getattr(base, f.name) if base is not None else None)
            continue
        if kind in (int, float):
            value = table.get(f.name, kind, default, minimum=0)
        else:
            value = table.get(f.name, kind, default)
        if value is not absent:
            values[f.name] = value
    table.finish()
    try:
        return replace(base, **values) if base is not None else cls(**values)
    except ValueError as err:  # a check in the dataclass's __post_init__
        table.fail(None, str(err))
