"""Writing a shot: the metadata document and one table per channel group, staged and
renamed into place (the reader is :mod:`cevkf.shot.io`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.outputs import output_directory
from cevkf.shot.fileformat import (
    _FORMATS,
    FORMAT_NAME,
    FORMAT_VERSION,
    METADATA_FILE,
)
from cevkf.shot.model import (
    CHANNEL_KINDS,
    Channel,
    Shot,
)
from cevkf.tables import json_default


def _channel_columns(ch: Channel) -> tuple[str, str]:
    return f"t_{ch.name}_s", f"{ch.name}{CHANNEL_KINDS[ch.kind][3]}"


def _file_values(ch: Channel) -> np.ndarray:
    return ch.values / CHANNEL_KINDS[ch.kind][2]


def _range_to_file(ch: Channel, v: float) -> float | None:
    return None if not np.isfinite(v) else float(v / CHANNEL_KINDS[ch.kind][2])


def _write_table(df: pd.DataFrame, path: Path, fmt: str) -> None:
    if fmt == "csv":
        df.to_csv(path, index=False, float_format="%.17g")
    else:
        df.to_parquet(path, index=False, engine="pyarrow")


def _metadata_doc(shot: Shot, fmt: str, tables: dict[str, str]) -> dict[str, Any]:
    meta = shot.meta
    cal = meta.calibration
    taps = meta.layout.to_frame()
    taps["scale_prior"] = cal.scale
    taps["scale_sigma"] = cal.scale_sigma
    taps["bias_prior_pa"] = cal.bias_pa
    taps["bias_sigma_pa"] = cal.bias_sigma_pa
    if cal.static_error_pa is not None:
        taps["static_error_pa"] = cal.static_error_pa
    channels = []
    for ch in shot.channels.values():
        tcol, vcol = _channel_columns(ch)
        entry: dict[str, Any] = {
            "name": ch.name,
            "kind": ch.kind,
            "table": ch.table,
            "time_column": tcol,
            "value_column": vcol,
            "unit": CHANNEL_KINDS[ch.kind][1],
            "range_lo": _range_to_file(ch, ch.range_lo),
            "range_hi": _range_to_file(ch, ch.range_hi),
        }
        if ch.axis is not None:
            entry["axis"] = ch.axis
        if ch.tap is not None:
            entry["tap"] = ch.tap
        if np.isfinite(ch.resolution) and ch.resolution > 0:
            entry["resolution"] = float(ch.resolution / CHANNEL_KINDS[ch.kind][2])
        channels.append(entry)
    doc: dict[str, Any] = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "shot_id": meta.shot_id,
        "source": meta.source,
        "notes": meta.notes,
        "vehicle": meta.vehicle,
        "launch": meta.launch,
        "atmosphere": meta.atmosphere,
        "magnetic_field": meta.magnetic_field,
        "telemetry": meta.telemetry,
        "layout": {"name": meta.layout.name, "taps": taps.to_dict(orient="records")},
        "tables": tables,
        "channels": channels,
    }
    if shot.radar is not None:
        doc["radar"] = {
            "table": "radar",
            "position_sigma_m": shot.radar.position_sigma_m,
            "velocity_sigma_m_s": shot.radar.velocity_sigma_m_s,
        }
    if shot.truth is not None:
        doc["truth"] = {"file": "truth.csv"}
        if shot.truth_taps is not None:
            doc["truth"]["taps_file"] = "truth_taps.csv"
    if meta.simulation:
        doc["simulation"] = meta.simulation
    return doc


def write_shot(
    shot: Shot, directory: str | Path, *, fmt: str = "csv", overwrite: bool = False
) -> Path:
    """Write a shot directory atomically.

    The directory is assembled under a temporary name beside ``directory`` and
    renamed into place (:func:`cevkf.outputs.output_directory`); an existing
    shot there is replaced only with ``overwrite`` and only once the new one
    is complete, and a non-empty directory that is not a shot never.
    """
    if fmt not in _FORMATS:
        raise ValueError(f"format must be one of {_FORMATS}")
    target = Path(directory)
    with output_directory(target, force=overwrite, marker=METADATA_FILE, what="shot") as out:
        tmp = out.path
        groups: dict[str, list[Channel]] = {}
        for ch in shot.channels.values():
            groups.setdefault(ch.table, []).append(ch)
        tables: dict[str, str] = {}
        for table, chans in groups.items():
            n = {c.t_s.shape[0] for c in chans}
            if len(n) != 1:
                raise ValueError(f"channels of table {table!r} have different lengths {n}")
            cols: dict[str, np.ndarray] = {}
            for ch in chans:
                tcol, vcol = _channel_columns(ch)
                cols[tcol] = ch.t_s
                cols[vcol] = _file_values(ch)
            name = f"{table}.{fmt}"
            _write_table(pd.DataFrame(cols), tmp / name, fmt)
            tables[table] = name
        if shot.radar is not None:
            r = shot.radar
            df = pd.DataFrame(
                {
                    "t_s": r.t_s,
                    "x_m": r.position_m[:, 0],
                    "y_m": r.position_m[:, 1],
                    "z_m": r.position_m[:, 2],
                    "vx_m_s": r.velocity_m_s[:, 0],
                    "vy_m_s": r.velocity_m_s[:, 1],
                    "vz_m_s": r.velocity_m_s[:, 2],
                }
            )
            _write_table(df, tmp / f"radar.{fmt}", fmt)
            tables["radar"] = f"radar.{fmt}"
        if shot.truth is not None:
            shot.truth.table.to_csv(tmp / "truth.csv", index=False, float_format="%.17g")
        if shot.truth_taps is not None:
            tt = shot.truth_taps
            pd.DataFrame(
                {"tap": list(tt.tap_ids), "scale": tt.scale, "bias_pa": tt.bias_pa}
            ).to_csv(tmp / "truth_taps.csv", index=False, float_format="%.17g")
        doc = _metadata_doc(shot, fmt, tables)
        (tmp / METADATA_FILE).write_text(json.dumps(doc, indent=2, default=json_default) + "\n")
    return target
