"""The shape and physical ranges of ``shot.json``, checked in one place.

:data:`SHOT_SCHEMA` is a JSON Schema (draft 2020-12) of the metadata: types,
shapes, enumerations and the ranges a shot can physically have (a capsule has
mass, a transducer a positive full scale and noise, an axis is x, y or z). It is
checked with :mod:`jsonschema` by :func:`validate_document`, which turns the
first violation into an :class:`~cevkf.errors.InputError` naming the field
(``layout.taps[3].noise_sigma_pa``), after :func:`cevkf.tables.load_json` has refused
what JSON itself lets through: bytes that are not UTF-8, nesting deeper than any
shot needs, ``NaN`` and ``Infinity`` and integers too large for a float.
Relations between fields (a tap named by a channel is in the layout, one
channel per axis, the tables' paths inside the shot directory) are checked by
the reader, :func:`cevkf.shot.io.read_shot`.

The schema is written to ``docs/shot.schema.json`` for users' own tools
(``python -m cevkf.shot.schema > docs/shot.schema.json``; a test keeps the two
equal).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from cevkf.errors import InputError, plain
from cevkf.tables import MAX_JSON_DEPTH as MAX_DEPTH

# A standard-atmosphere temperature offset beyond this is not weather (ISA +-100 K).
MAX_DELTA_T_K = 100.0
# Magnitudes beyond any physical quantity of a shot, in any SI unit used here.
_HUGE = 1e12

_NUM: dict[str, Any] = {"type": "number", "minimum": -_HUGE, "maximum": _HUGE}


def _num(
    lo: float | None = None, hi: float | None = None, *, open_lo: bool = False
) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "number"}
    if lo is not None:
        out["exclusiveMinimum" if open_lo else "minimum"] = lo
    else:
        out["minimum"] = -_HUGE
    out["maximum"] = _HUGE if hi is None else hi
    return out


def _positive(hi: float = _HUGE) -> dict[str, Any]:
    return _num(0.0, hi, open_lo=True)


def _vector3() -> dict[str, Any]:
    return {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}


def _nullable(schema: dict[str, Any]) -> dict[str, Any]:
    return {"anyOf": [{"type": "null"}, schema]}


_NAME = {"type": "string", "minLength": 1, "maxLength": 200}
# A table or truth file: a relative name inside the shot directory (checked again,
# symlinks resolved, by the reader).
_FILE = {"type": "string", "minLength": 1, "maxLength": 1000, "pattern": r"^[^/\\]"}
_TABLE_FILE = {**_FILE, "pattern": r"^[^/\\].*\.(csv|parquet)$"}

SHOT_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "https://cevkf.invalid/shot.schema.json",
    "title": "cevkf shot metadata (shot.json), format version 1",
    "type": "object",
    "required": ["format", "format_version", "layout", "tables", "channels"],
    "properties": {
        "format": {"const": "cevkf-shot"},
        "format_version": {"type": "integer", "minimum": 1, "maximum": 1_000_000},
        "shot_id": {"type": "string", "maxLength": 1000},
        "source": {"type": "string", "maxLength": 1000},
        "notes": {"type": "string"},
        "vehicle": {
            "type": "object",
            "properties": {
                "name": {"type": "string"},
                "mass_kg": _positive(1e5),
                "diameter_m": _positive(100.0),
                "ix_kg_m2": _positive(1e6),
                "it_kg_m2": _positive(1e6),
                "cg_offset_z_m": _num(-100.0, 100.0),
                "imu_position_m": _vector3(),
            },
        },
        "launch": {
            "type": "object",
            "properties": {
                "mach": _num(0.0, 50.0),
                "elevation_deg": _num(-90.0, 90.0),
                "azimuth_deg": _num(-360.0, 720.0),
                "altitude_m": _num(-1000.0, 1e5),
                "alpha_t_deg": _num(0.0, 180.0),
                "wind_clock_deg": _num(-720.0, 720.0),
                "roll_rate_deg_s": _num(-1e6, 1e6),
                "pitch_rate_deg_s": _num(-1e6, 1e6),
                "yaw_rate_deg_s": _num(-1e6, 1e6),
                "wind_m_s": _vector3(),
                "tip_off_angle_deg": _num(-180.0, 180.0),
                "tip_off_angle_sigma_deg": _num(0.0, 180.0),
                "tip_off_rate_deg_s": _num(-1e6, 1e6),
                "tip_off_rate_sigma_deg_s": _num(0.0, 1e6),
                "roll_rate_sigma_deg_s": _num(0.0, 1e6),
            },
        },
        "atmosphere": {
            "type": "object",
            "properties": {
                "model": {"type": "string"},
                "delta_t_k": _num(-MAX_DELTA_T_K, MAX_DELTA_T_K),
                "sounding": {"type": "string"},
            },
        },
        "magnetic_field": {
            "type": "object",
            "properties": {
                "field_ut": _positive(1e4),
                "inclination_deg": _num(-90.0, 90.0),
                "declination_deg": _num(-360.0, 360.0),
                "field_range_frame_ut": _vector3(),
            },
        },
        "telemetry": {
            "type": "object",
            "properties": {
                "frame_rate_hz": _positive(1e8),
                "supercom_channel": {"type": "string"},
                "supercom_factor": {"type": "integer", "minimum": 1, "maximum": 10_000},
                "record_start_s": _num(0.0, 1e4),
                "duration_s": _positive(1e4),
                "dropout_rate_per_s": _num(0.0, 1e8),
                "dropout_mean_frames": _num(0.0, 1e8),
                "bit_error_probability": _num(0.0, 1.0),
                "n_words": {"type": "integer", "minimum": 1, "maximum": 100_000},
                "word_slots": {
                    "type": "object",
                    "additionalProperties": {
                        "type": "array",
                        "items": {"type": "integer", "minimum": 0, "maximum": 100_000},
                        "maxItems": 100_000,
                    },
                },
                "frames_lost": {"type": "integer", "minimum": 0},
            },
        },
        "layout": {
            "type": "object",
            "required": ["taps"],
            "properties": {
                "name": {"type": "string"},
                "taps": {
                    "type": "array",
                    "minItems": 1,
                    "maxItems": 256,
                    "items": {
                        "type": "object",
                        "required": [
                            "tap",
                            "cone_deg",
                            "clock_deg",
                            "full_scale_pa",
                            "noise_sigma_pa",
                        ],
                        "properties": {
                            "tap": _NAME,
                            "cone_deg": _num(0.0, 90.0),
                            "clock_deg": _num(-720.0, 720.0),
                            "full_scale_pa": _positive(1e10),
                            "noise_sigma_pa": _positive(1e9),
                            "scale_prior": _positive(100.0),
                            "scale_sigma": _positive(100.0),
                            "bias_prior_pa": _num(-1e10, 1e10),
                            "bias_sigma_pa": _positive(1e10),
                            "static_error_pa": _num(0.0, 1e10),
                        },
                    },
                },
            },
        },
        "tables": {
            "type": "object",
            "minProperties": 1,
            "maxProperties": 1000,
            "additionalProperties": _TABLE_FILE,
        },
        "channels": {
            "type": "array",
            "minItems": 1,
            "maxItems": 10_000,
            "items": {
                "type": "object",
                "required": ["name", "kind", "table", "time_column", "value_column", "unit"],
                "properties": {
                    "name": _NAME,
                    "kind": {"enum": ["pressure", "blind_pressure", "accel", "gyro", "mag"]},
                    "table": _NAME,
                    "time_column": {**_NAME, "pattern": "_s$"},
                    "value_column": _NAME,
                    "unit": {"type": "string"},
                    "tap": _NAME,
                    "axis": {"enum": ["x", "y", "z"]},
                    "range_lo": _nullable(_NUM),
                    "range_hi": _nullable(_NUM),
                    "resolution": _nullable(_positive()),
                },
                "allOf": [
                    {
                        "if": {"properties": {"kind": {"enum": ["accel", "gyro", "mag"]}}},
                        "then": {"required": ["axis"]},
                    }
                ],
            },
        },
        "radar": {
            "type": "object",
            "properties": {
                "table": _NAME,
                "position_sigma_m": _nullable(_positive(1e6)),
                "velocity_sigma_m_s": _nullable(_positive(1e6)),
            },
        },
        "truth": {
            "type": "object",
            "properties": {"file": _FILE, "taps_file": _FILE},
        },
        "simulation": {"type": "object"},
    },
}


def _where(path: Any) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _message(err: Any) -> tuple[str, str]:
    """A reader's message and field for one :mod:`jsonschema` error."""
    where = _where(err.absolute_path)
    v, kw, bound = err.instance, err.validator, err.validator_value
    shown = plain(v) if isinstance(v, int | float) and not isinstance(v, bool) else v
    if kw == "required":
        missing = next((k for k in bound if isinstance(v, dict) and k not in v), "?")
        return "missing metadata field", f"{where}.{missing}" if where else missing
    if kw == "type":
        kinds = bound if isinstance(bound, list) else [bound]
        got = {dict: "an object", list: "a list", str: "a string", bool: "a boolean"}.get(
            type(v), "null" if v is None else type(v).__name__
        )
        shown_v = "" if isinstance(v, dict | list) or v is None else f" {json.dumps(v)[:60]}"
        return f"expected {' or '.join(kinds)}, got {got}{shown_v}", where
    if kw in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum"):
        if where == "format_version":
            return f"format version {shown!r} is not one cevkf knows (it reads 1)", where
        return f"must be within {_range_text(err)}, got {shown!r}", where
    if kw in ("enum", "const"):
        known = bound if kw == "enum" else [bound]
        return f"unknown value {v!r} (known: {', '.join(map(str, known))})", where
    if kw == "pattern":
        if where.endswith("time_column"):
            return "time column name must end in '_s'", where
        if where.startswith("tables."):
            return "table file must be a .csv or .parquet name inside the shot directory", where
        return f"{v!r} must be a relative file name inside the shot directory", where
    if kw in ("minItems", "maxItems", "minProperties", "maxProperties"):
        n = len(v) if isinstance(v, list | dict) else 0
        if kw.startswith("min"):
            return f"needs at least {bound} entries, has {n}", where
        return f"has {n} entries, more than the {bound} a shot can have", where
    if kw in ("minLength", "maxLength"):
        return "empty" if kw == "minLength" else f"longer than {bound} characters", where
    if kw == "anyOf":
        # nullable numbers: report the number's own error
        for sub in err.context or ():
            if sub.validator != "type":
                return _message(sub)
        return f"expected a number or null, got {type(v).__name__}", where
    return str(err.message), where


def _range_text(err: Any) -> str:
    schema = err.schema
    lo = schema.get("minimum", schema.get("exclusiveMinimum"))
    hi = schema.get("maximum", schema.get("exclusiveMaximum"))
    left = "(" if "exclusiveMinimum" in schema else "["
    return f"{left}{lo:g}, {hi:g}]"


_VALIDATOR: Any = None


def validate_document(doc: Any, path: str | Path) -> None:
    """Check ``doc`` against :data:`SHOT_SCHEMA`; the first problem is an InputError.

    "First" is in document order of the fields (the error whose path sorts
    first), so the message is the same whatever the validator's iteration order.
    """
    global _VALIDATOR
    _check_numbers(doc, "", Path(path), 0)
    if _VALIDATOR is None:
        from jsonschema import Draft202012Validator

        _VALIDATOR = Draft202012Validator(SHOT_SCHEMA)
    errors = list(_VALIDATOR.iter_errors(doc))
    if not errors:
        return
    first = min(errors, key=lambda e: [str(p) for p in e.absolute_path])
    message, where = _message(first)
    raise InputError(message, path=path, field=where or None)


def _check_text(text: str, where: str | None, path: Path) -> None:
    """Text that UTF-8 cannot hold (a lone surrogate from a ``\\ud800`` escape) or a NUL."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise InputError(
            "text that is not valid Unicode (a lone surrogate escape)", path=path, field=where
        ) from None
    if "\x00" in text:
        raise InputError("text holds a NUL character", path=path, field=where)


def _check_numbers(obj: Any, where: str, path: Path, depth: int) -> None:
    if depth > MAX_DEPTH:
        raise InputError(f"nested deeper than {MAX_DEPTH} levels", path=path, field=where or None)
    if isinstance(obj, dict):
        for k, v in obj.items():
            _check_text(str(k), where or None, path)
            _check_numbers(v, f"{where}.{k}" if where else str(k), path, depth + 1)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            _check_numbers(v, f"{where}[{i}]", path, depth + 1)
    elif isinstance(obj, str):
        _check_text(obj, where or None, path)
    elif isinstance(obj, float) and not math.isfinite(obj):
        raise InputError(f"{obj!r} is not a finite number", path=path, field=where or None)
    elif isinstance(obj, int) and not isinstance(obj, bool) and abs(obj) > 2**63:
        raise InputError("integer too large", path=path, field=where or None)


def main() -> int:
    """Print :data:`SHOT_SCHEMA` as JSON (for ``docs/shot.schema.json``)."""
    print(json.dumps(SHOT_SCHEMA, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
