"""Forebody tap layouts: where each pressure tap sits and what its transducer is.

A layout file is a CSV with columns ``tap, cone_deg, clock_deg, full_scale_pa,
noise_sigma_pa``; see ``docs/conventions.md`` for the angles. Built-in layouts:
``5tap`` (nose and the inner cone) and ``9tap`` (nose, inner and outer cone).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.resources import data_path
from cevkf.tables import read_csv_table, write_csv_atomic

BUILTIN_LAYOUTS = ("5tap", "9tap")
LAYOUT_COLUMNS = ("tap", "cone_deg", "clock_deg", "full_scale_pa", "noise_sigma_pa")

# The sphere of the heat shield (radius 1.2 D) meets the shoulder near here;
# a tap beyond it is not on the spherical forebody the pressure model describes.
MAX_CONE_DEG = 24.6


@dataclass(frozen=True)
class TapLayout:
    """An ordered set of pressure taps.

    Attributes
    ----------
    tap_ids : tuple of str
        Unique tap names, in channel order.
    cone_rad : ndarray, shape (n,)
        Cone angle lambda of each tap's normal from +x (rad).
    clock_rad : ndarray, shape (n,)
        Clock angle phi from +y towards +z (rad).
    full_scale_pa : ndarray, shape (n,)
        Transducer full-scale range (Pa).
    noise_sigma_pa : ndarray, shape (n,)
        One-sigma measurement noise (Pa).
    name : str
        Layout name (built-in name or file stem).
    """

    tap_ids: tuple[str, ...]
    cone_rad: FloatArray
    clock_rad: FloatArray
    full_scale_pa: FloatArray
    noise_sigma_pa: FloatArray
    name: str = "custom"

    def __post_init__(self) -> None:
        n = len(self.tap_ids)
        for field in ("cone_rad", "clock_rad", "full_scale_pa", "noise_sigma_pa"):
            arr = np.asarray(getattr(self, field), dtype=float)
            if arr.shape != (n,):
                raise ValueError(f"{field} has shape {arr.shape}, expected ({n},)")
            arr.setflags(write=False)
            object.__setattr__(self, field, arr)
        if len(set(self.tap_ids)) != n:
            raise ValueError("tap ids are not unique")

    @property
    def n_taps(self) -> int:
        """Number of taps."""
        return len(self.tap_ids)

    def index(self, tap_id: str) -> int:
        """Position of tap ``tap_id``."""
        try:
            return self.tap_ids.index(tap_id)
        except ValueError:
            raise KeyError(
                f"unknown tap {tap_id!r}; layout has {', '.join(self.tap_ids)}"
            ) from None

    def to_frame(self) -> pd.DataFrame:
        """The layout as a table with units in the column names (degrees at this edge)."""
        return pd.DataFrame(
            {
                "tap": list(self.tap_ids),
                "cone_deg": np.degrees(self.cone_rad),
                "clock_deg": np.degrees(self.clock_rad),
                "full_scale_pa": self.full_scale_pa,
                "noise_sigma_pa": self.noise_sigma_pa,
            }
        )

    def subset(self, tap_ids: list[str] | tuple[str, ...]) -> TapLayout:
        """A layout of some of the taps, in the order given."""
        idx = [self.index(t) for t in tap_ids]
        return TapLayout(
            tuple(tap_ids),
            self.cone_rad[idx],
            self.clock_rad[idx],
            self.full_scale_pa[idx],
            self.noise_sigma_pa[idx],
            name=f"{self.name}-subset",
        )


def layout_from_frame(df: pd.DataFrame, *, name: str, path: Path | None = None) -> TapLayout:
    """Validate a layout table (degrees) and build a :class:`TapLayout`."""
    taps = [str(t).strip() for t in df["tap"]]
    for i, t in enumerate(taps):
        if t == "" or t.lower() == "nan":
            raise InputError("empty tap id", path=path, column="tap", row=i + 1)
        if t in taps[:i]:
            raise InputError(f"duplicate tap id {t!r}", path=path, column="tap", row=i + 1)
    cone = df["cone_deg"].to_numpy(dtype=float)
    for i, c in enumerate(cone):
        if not 0.0 <= c <= MAX_CONE_DEG:
            raise InputError(
                f"cone angle {c} deg is outside the spherical forebody [0, {MAX_CONE_DEG}] deg",
                path=path,
                column="cone_deg",
                row=i + 1,
            )
    for col in ("full_scale_pa", "noise_sigma_pa"):
        vals = df[col].to_numpy(dtype=float)
        for i, v in enumerate(vals):
            if v <= 0.0:
                raise InputError(
                    f"{col} must be positive, got {v}", path=path, column=col, row=i + 1
                )
    return TapLayout(
        tuple(taps),
        np.radians(cone),
        np.radians(df["clock_deg"].to_numpy(dtype=float)),
        df["full_scale_pa"].to_numpy(dtype=float),
        df["noise_sigma_pa"].to_numpy(dtype=float),
        name=name,
    )


def read_layout(path: str | Path) -> TapLayout:
    """Read and validate a layout CSV file."""
    p = Path(path)
    df = read_csv_table(p, required=LAYOUT_COLUMNS, numeric=LAYOUT_COLUMNS[1:], what="tap layout")
    return layout_from_frame(df, name=p.stem, path=p)


def write_layout(layout: TapLayout, path: str | Path) -> None:
    """Write a layout CSV atomically."""
    write_csv_atomic(layout.to_frame(), path)


def load_layout(spec: str | Path) -> TapLayout:
    """A built-in layout by name (``5tap``, ``9tap``) or a layout file by path."""
    if isinstance(spec, str) and spec in BUILTIN_LAYOUTS:
        layout = read_layout(data_path("layouts", f"{spec}.csv"))
        return TapLayout(
            layout.tap_ids,
            layout.cone_rad,
            layout.clock_rad,
            layout.full_scale_pa,
            layout.noise_sigma_pa,
            name=spec,
        )
    p = Path(spec)
    if not p.exists():
        raise InputError(
            f"no such layout: not a built-in ({', '.join(BUILTIN_LAYOUTS)}) nor a file", path=p
        )
    return read_layout(p)
