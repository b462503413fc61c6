"""Outputs written whole or not at all: a folder is built beside its target and swapped in.

A failed or interrupted write leaves the earlier contents as they were, and a new output never
mixes with an earlier one's files (a method that writes no ``poses_smoothed.csv`` does not
leave the last run's behind). A folder that holds anything but an earlier output of the same
kind is never replaced.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from fgposer.errors import FgposerError, OutputExistsError


def replace_directory(new: Path, target: Path) -> None:
    """Move ``new`` to ``target``, replacing what is there (renames, not copies)."""
    if not target.exists():
        new.rename(target)
        return
    old = target.with_name(f".{target.name}.old-{os.getpid()}")
    target.rename(old)
    try:
        new.rename(target)
    except BaseException:
        old.rename(target)
        raise
    shutil.rmtree(old, ignore_errors=True)


def check_writable(target: str | os.PathLike) -> None:
    """Refuse, before any work, an output path that cannot be written: FgposerError naming
    the folder that stops it. Probed by creating (and removing) a folder beside ``target``,
    which is what the output's staging will do, so a read-only or immutable folder, or a
    file where a folder should be, is caught however the permissions are set."""
    target = Path(target)
    parent = target.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise FgposerError(f"{target}: cannot write here: {parent} is a file, not a folder")
    try:
        probe = tempfile.mkdtemp(prefix=f".{target.name}.probe-", dir=parent)
    except OSError as exc:
        raise FgposerError(f"{target}: cannot write in {parent} ({exc.strerror})") from None
    os.rmdir(probe)


def check_target(target: str | os.PathLike, marker: str, what: str,
                 overwrite: bool = True) -> None:
    """Refuse ``target`` unless it is absent, empty, or an earlier output of this kind (holds
    ``marker``; replaced only with ``overwrite``), and unless it can be written
    (:func:`check_writable`): OutputExistsError or FgposerError naming it. Commands call it
    before any work, ``staged_directory`` again before it writes."""
    target = Path(target)
    check_writable(target)
    if target.exists():
        earlier = (target / marker).exists()
        if earlier and not overwrite:
            raise OutputExistsError(f"{target}: {what} is already there; pass --overwrite to "
                                    f"replace it")
        if not earlier and (not target.is_dir() or any(target.iterdir())):
            raise OutputExistsError(f"{target}: exists and is not {what}; expected a new or "
                                    f"empty folder (nothing is written over other files)")


@contextmanager
def staged_directory(target: str | os.PathLike, marker: str, what: str,
                     overwrite: bool = True) -> Iterator[Path]:
    """Yield an empty staging folder beside ``target``; on success it replaces ``target``.

    ``marker`` is a file every output of this kind has (``recording.toml``, ``frames.csv``):
    ``target`` is replaced only if it is absent, empty or holds ``marker`` (and, then, only
    with ``overwrite``); else FileExistsError naming it.
    """
    target = Path(target)
    check_target(target, marker, what, overwrite)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    except OSError as exc:
        raise FgposerError(f"{target}: cannot write the output ({exc.strerror})") from None
    try:
        yield staging
        replace_directory(staging, target)
    except BaseException as exc:
        shutil.rmtree(staging, ignore_errors=True)
        if isinstance(exc, OSError):  # a full disk, a permission lost meanwhile, ...
            earlier = " (the earlier output there is as it was)" if target.exists() else ""
            raise FgposerError(f"{target}: cannot write the output "
                               f"({exc.strerror or exc}); nothing was written{earlier}") \
                from None
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all: into a temporary file beside it, then
    renamed over it. A failure (no such folder, no permission, a full disk) leaves ``path``
    as it was and raises FgposerError naming it."""
    path = Path(path)
    if path.is_dir():
        raise FgposerError(f"{path}: is a folder; expected a file name to write")
    if not path.parent.is_dir():
        raise FgposerError(f"{path}: no folder {path.parent} to write it in")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent or ".")
    except OSError as exc:
        raise FgposerError(f"{path}: cannot write here ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise FgposerError(f"{path}: cannot write it ({exc.strerror}); nothing written") \
                from None
        raise
