"""The error a user's mistake raises: bad input, a missing or malformed file, an output that
would overwrite something. ``fgposer``'s command line prints it in one line and exits with
code 2; any other exception is a bug and shows its traceback.

Every user-facing error type derives from :class:`FgposerError` (``RecordingError``,
``CalibrationError``, ``ImuFileError``, ``OpenPoseError``, ``ConfigError``, ...). It is a
``ValueError``, so code that caught ``ValueError`` keeps working.
"""

from __future__ import annotations


class FgposerError(ValueError):
    """Bad input from the user: the message names the file, the field and what was
    expected."""


class MissingFileError(FgposerError, FileNotFoundError):
    """A file or folder the user named does not exist."""


class OutputExistsError(FgposerError, FileExistsError):
    """An output would overwrite something that must not be overwritten."""


__all__ = ["FgposerError", "MissingFileError", "OutputExistsError"]
