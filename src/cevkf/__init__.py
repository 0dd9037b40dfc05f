"""cevkf: flight reconstruction of gun-launched scale capsules from forebody pressure taps.

SI units and radians inside; degrees only at the edges (CLI, files), and every
column or field carries its unit in its name.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cevkf")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
