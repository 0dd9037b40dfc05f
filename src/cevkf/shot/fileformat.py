"""The shot format's names and limits: what a reader accepts and a writer writes (the
format name and version, file names, fixed columns, and the magnitudes a field may have).
"""

from __future__ import annotations

FORMAT_NAME = "cevkf-shot"


FORMAT_VERSION = 1


METADATA_FILE = "shot.json"


RADAR_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s")


TRUTH_REQUIRED = ("t_s", "mach", "alpha_deg", "beta_deg")


TRUTH_TAPS_COLUMNS = ("tap", "scale", "bias_pa")


_FORMATS = ("csv", "parquet")


# A shot's table has a few dozen columns; the header is read alone first and
# refused beyond these (a crafted header of 200 000 columns kept the parser busy
# for minutes).
MAX_COLUMNS = 2000


# Times beyond this (s after muzzle exit) when the metadata gives no record window.
MAX_TIME_S = 3600.0


# Beyond these no quantity of a shot can lie (radar fixes, truth-tap values).
MAX_POSITION_M = 1e7


MAX_SPEED_M_S = 1e5


MAX_PRESSURE_PA = 1e10


MAX_SCALE = 100.0


MAX_HEADER_BYTES = 1_000_000


# Metadata sections whose fields carry a unit in their name and must then be numbers.
_NUMERIC_SECTIONS = ("vehicle", "launch", "atmosphere", "telemetry", "magnetic_field")


_UNIT_TOKENS = {
    "kg", "m", "m2", "s", "hz", "deg", "k", "pa", "ut", "rad", "rad2", "rts", "rthz", "frames",
}  # fmt: skip
