"""fgposer: online 3D human motion capture from body-worn IMUs and one camera."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fgposer")
except PackageNotFoundError:  # a source checkout that is not installed
    __version__ = "0+unknown"
