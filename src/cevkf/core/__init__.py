"""Pure numerical core: arrays in, arrays out, SI units and radians, no I/O.

The import-linter contract in ``pyproject.toml`` keeps file formats, pandas and
the CLI out of this package.
"""
