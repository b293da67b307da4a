"""redham's version, from the installed distribution's metadata."""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("redham")
except PackageNotFoundError:       # a source tree that was never installed
    __version__ = "0+unknown"
