"""Aero database: per-tap series coefficients over Mach and cone angle, their fit and binding.

File format (CSV, one row per (Mach, cone angle)):

    # key: value          metadata lines (form, source, gamma, fit errors, ...)
    mach,cone_deg,c1,c2,c3,c4,c5,c6,c7          (form: series, the default)
    mach,cone_deg,h1,...,h10                     (form: harmonic)

Rows of one cone angle list the same strictly increasing Mach grid (at least
four points); every cone angle has every Mach. The coefficients take the total
angle of attack in radians. See ``docs/aero_database.md``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.interpolate import CubicSpline

from cevkf.core.cpseries import FORMS, series_basis, splines_from_table
from cevkf.core.flow import GAMMA_AIR, cp_max
from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.layouts import TapLayout
from cevkf.pressure import SeriesPressureModel
from cevkf.resources import data_path
from cevkf.tables import atomic_path, read_csv_table

GRID_COLUMNS = ("mach", "cone_deg")
DEFAULT_DATABASE_FILE = ("aero", "newtonian_harmonic.csv")
# Bundled tables by name: modified Newtonian theory in the harmonic form (exact to
# round-off; the default) and the thesis's seven-term series fitted to it (1.8 %
# of Cp_max at worst).
BUILTIN_DATABASES: dict[str, tuple[str, str]] = {
    "default": DEFAULT_DATABASE_FILE,
    "harmonic": DEFAULT_DATABASE_FILE,
    "series": ("aero", "newtonian_series.csv"),
}
_CONE_MATCH_RAD = np.radians(1e-6)
# Fitted coefficients smaller than this fraction of Cp_max are least-squares round-off.
_ROUNDOFF = 1e-12
# Coefficients of the seven-term series that break regularity at alpha_t = 0 (see
# cevkf.core.cpseries); every term of the harmonic form is regular.
IRREGULAR = (1, 5)


def irregular_terms(form: str) -> tuple[int, ...]:
    """Indices of a form's coefficients that are not smooth through ``alpha_t = 0``."""
    return IRREGULAR if form == "series" else ()


def db_columns(form: str) -> tuple[str, ...]:
    """The columns of a database file of ``form``."""
    return (*GRID_COLUMNS, *FORMS[form])


# The database's uncertainty model: metadata keys and the values assumed without them.
UNCERTAINTY_KEYS = {
    "uncertainty_epsilon_sigma": 0.05,
    "uncertainty_stagnation_shift_sigma": 0.05,
    "uncertainty_shape_sigma": 0.02,
}


@dataclass(frozen=True)
class ModelUncertainty:
    """How wrong the table may be, as the a priori of the in-flight model parameters.

    Attributes
    ----------
    epsilon_sigma : float
        One-sigma of the FADS epsilon (``Cp = Cp_table + eps Cp_max sin^2 eta``)
        at each Mach knot, about zero.
    stagnation_shift_sigma : float
        One-sigma of the stagnation-point shift (the table evaluated at
        ``(1 + kappa)(alpha, beta)``), about zero.
    shape_sigma : float
        One-sigma of every model-error shape coefficient (``Cp = Cp_table +
        Cp_max sum_k c_k phi_k(cos eta)``, :mod:`cevkf.core.modelerror`) at each of its
        Mach knots, about zero. The default, 0.02, is for a table from Newtonian
        theory or a fit to it: real blunt-body forebody pressures depart from it by
        a few per cent of ``Cp_max`` (shoulder expansion, sonic-line movement), and
        the four terms give a one-sigma departure of 2 % at the stagnation point (the
        nose level alone) and 1.4 % at an impact angle of 37 deg.
    """

    epsilon_sigma: float = UNCERTAINTY_KEYS["uncertainty_epsilon_sigma"]
    stagnation_shift_sigma: float = UNCERTAINTY_KEYS["uncertainty_stagnation_shift_sigma"]
    shape_sigma: float = UNCERTAINTY_KEYS["uncertainty_shape_sigma"]


@dataclass(frozen=True)
class AeroDatabase:
    """Series coefficients on a (Mach, cone angle) grid.

    Attributes
    ----------
    mach : ndarray, shape (K,)
        Strictly increasing Mach grid.
    cone_rad : ndarray, shape (L,)
        Strictly increasing cone angles (rad).
    coeffs : ndarray, shape (K, L, n_coeffs)
        ``c1..c7`` of the seven-term series or ``h1..h10`` of the harmonic form
        (total angle of attack in rad).
    gamma : float
        Ratio of specific heats the table assumes.
    metadata : dict
        Free-form provenance (source, fit error, anchoring history).
    form : {"series", "harmonic"}
        Which series the coefficients belong to (see :mod:`cevkf.core.cpseries`).
    """

    mach: FloatArray
    cone_rad: FloatArray
    coeffs: FloatArray
    gamma: float = GAMMA_AIR
    metadata: dict[str, str] = field(default_factory=dict)
    form: str = "series"

    def __post_init__(self) -> None:
        if self.form not in FORMS:
            raise ValueError(f"unknown database form {self.form!r}; known: {', '.join(FORMS)}")
        n_m, n_c, n_q = self.mach.shape[0], self.cone_rad.shape[0], len(FORMS[self.form])
        if self.coeffs.shape != (n_m, n_c, n_q):
            raise ValueError(f"coeffs shape {self.coeffs.shape}, expected {(n_m, n_c, n_q)}")
        if n_m < 4 or np.any(np.diff(self.mach) <= 0):
            raise ValueError("Mach grid must be strictly increasing with at least 4 points")
        if np.any(np.diff(self.cone_rad) <= 0):
            raise ValueError("cone angles must be strictly increasing")

    @property
    def regular(self) -> bool:
        """True when the model is C1 through ``alpha_t = 0`` (series: ``c2 = c6 = 0``)."""
        return bool(np.all(self.coeffs[..., list(irregular_terms(self.form))] == 0.0))

    @property
    def uncertainty(self) -> ModelUncertainty:
        """The uncertainty model from the metadata (defaults where it is silent)."""
        vals = {k: float(self.metadata.get(k, v)) for k, v in UNCERTAINTY_KEYS.items()}
        return ModelUncertainty(
            vals["uncertainty_epsilon_sigma"],
            vals["uncertainty_stagnation_shift_sigma"],
            vals["uncertainty_shape_sigma"],
        )

    @property
    def n_coeffs(self) -> int:
        """Coefficients per (Mach, cone angle)."""
        return int(self.coeffs.shape[2])

    def cone_coefficients(self, cone_rad: FloatArray) -> FloatArray:
        """Coefficients ``(K, n, n_coeffs)`` at cone angles ``cone_rad`` (C2 spline across cone).

        A cone angle on the grid takes its column exactly. Off the grid a
        not-a-knot cubic spline across cone angle is used, which needs at least
        four tabulated cone angles and no extrapolation.
        """
        lam = np.asarray(cone_rad, dtype=float).reshape(-1)
        out = np.empty((self.mach.shape[0], lam.shape[0], self.n_coeffs))
        spline: CubicSpline | None = None
        for j, x in enumerate(lam):
            hit = np.flatnonzero(np.abs(self.cone_rad - x) <= _CONE_MATCH_RAD)
            if hit.size:
                out[:, j] = self.coeffs[:, hit[0]]
                continue
            lo, hi = self.cone_rad[0], self.cone_rad[-1]
            if not lo <= x <= hi:
                raise InputError(
                    f"cone angle {np.degrees(x):.4g} deg is outside the database's "
                    f"[{np.degrees(lo):.4g}, {np.degrees(hi):.4g}] deg"
                )
            if self.cone_rad.shape[0] < 4:
                raise InputError(
                    f"cone angle {np.degrees(x):.4g} deg is not tabulated and the database "
                    "has fewer than 4 cone angles to interpolate across"
                )
            if spline is None:
                spline = CubicSpline(self.cone_rad, self.coeffs, axis=1, bc_type="not-a-knot")
            out[:, j] = spline(x)
        return out


def bind(db: AeroDatabase, layout: TapLayout) -> SeriesPressureModel:
    """The series pressure model of ``layout`` from database ``db``."""
    values = db.cone_coefficients(layout.cone_rad)
    splines = splines_from_table(db.mach, values)
    return SeriesPressureModel(layout, splines, db.gamma, source=db.metadata.get("source", "db"))


def database_to_frame(db: AeroDatabase) -> pd.DataFrame:
    """Long-format table with units in the column names."""
    n_m, n_c = db.mach.shape[0], db.cone_rad.shape[0]
    cone_deg = np.degrees(db.cone_rad)
    data: dict[str, FloatArray] = {
        "mach": np.tile(db.mach, n_c),
        "cone_deg": np.repeat(cone_deg, n_m),
    }
    for q, name in enumerate(FORMS[db.form]):
        data[name] = db.coeffs[:, :, q].T.reshape(-1)
    return pd.DataFrame(data)


def write_database(db: AeroDatabase, path: str | Path) -> None:
    """Write the database CSV atomically, metadata as ``# key: value`` lines."""
    df = database_to_frame(db)
    meta = {"form": db.form, "gamma": repr(db.gamma), **db.metadata}
    with atomic_path(path) as tmp, tmp.open("w") as fh:
        for key, value in meta.items():
            fh.write(f"# {key}: {value}\n")
        df.to_csv(fh, index=False, float_format="%.17g")


def _read_metadata(path: Path) -> dict[str, str]:
    meta: dict[str, str] = {}
    if not path.is_file():
        return meta  # the table reader names what is wrong with the path
    with path.open() as fh:
        for line in fh:
            if not line.startswith("#"):
                break
            body = line[1:].strip()
            if ":" in body:
                key, value = body.split(":", 1)
                meta[key.strip()] = value.strip()
    return meta


def read_database(path: str | Path) -> AeroDatabase:
    """Read and validate an aero database CSV.

    The metadata line ``# form: harmonic`` selects the harmonic form's columns
    ``h1..h10``; without it the file holds the seven-term series ``c1..c7``.

    Raises
    ------
    InputError
        Unknown form, missing column, NaN, fewer than four Mach points, a Mach
        grid that is not strictly increasing within a cone angle, a cone angle
        missing at some Mach, a bad ``gamma``.
    """
    p = Path(path)
    meta = _read_metadata(p)
    form = meta.pop("form", "series")
    if form not in FORMS:
        raise InputError(
            f"metadata 'form' is {form!r}; known forms: {', '.join(FORMS)}", path=p, column="form"
        )
    for key in UNCERTAINTY_KEYS:
        if key in meta:
            try:
                v = float(meta[key])
                ok = bool(np.isfinite(v) and v > 0.0)
            except ValueError:
                ok = False
            if not ok:
                raise InputError(
                    f"metadata {key!r} is {meta[key]!r}: a positive finite number",
                    path=p,
                    column=key,
                )
    cols = db_columns(form)
    df = read_csv_table(p, required=cols, numeric=cols, what=f"aero database ({form} form)")
    gamma = GAMMA_AIR
    if "gamma" in meta:
        try:
            gamma = float(meta.pop("gamma"))
        except ValueError:
            raise InputError("metadata 'gamma' is not a number", path=p, column="gamma") from None
        if not 1.0 < gamma < 2.0:
            raise InputError(f"gamma {gamma} outside (1, 2)", path=p, column="gamma")
    cone_sorted = np.unique(df["cone_deg"].to_numpy(dtype=float))
    mach_ref: FloatArray | None = None
    ref_cone = 0.0
    blocks: list[FloatArray] = []
    for cone in cone_sorted:
        rows = np.flatnonzero(df["cone_deg"].to_numpy() == cone)
        mach = df["mach"].to_numpy()[rows]
        steps = np.diff(mach)
        if np.any(steps <= 0):
            i = int(np.flatnonzero(steps <= 0)[0]) + 1
            raise InputError(
                f"Mach grid of cone angle {cone:g} deg is not strictly increasing "
                f"({mach[i - 1]:g} then {mach[i]:g})",
                path=p,
                column="mach",
                row=int(rows[i]) + 1,
            )
        if mach[0] <= 0.0:
            raise InputError("Mach must be positive", path=p, column="mach", row=int(rows[0]) + 1)
        if mach_ref is None:
            if mach.shape[0] < 4:
                raise InputError(
                    f"cone angle {cone:g} deg has {mach.shape[0]} Mach points; at least 4 needed",
                    path=p,
                    column="mach",
                )
            mach_ref, ref_cone = mach, cone
        elif mach.shape != mach_ref.shape or np.any(mach != mach_ref):
            missing = np.setdiff1d(mach_ref, mach)
            extra = np.setdiff1d(mach, mach_ref)
            what = (
                f"has no row at Mach {missing[0]:g}"
                if missing.size
                else f"has a row at Mach {extra[0]:g} that cone {ref_cone:g} deg lacks"
            )
            raise InputError(
                f"cone angle {cone:g} deg {what}: every cone angle needs the same Mach grid",
                path=p,
                column="cone_deg",
                row=int(rows[0]) + 1,
            )
        blocks.append(df[list(FORMS[form])].to_numpy(dtype=float)[rows])
    assert mach_ref is not None
    coeffs = np.stack(blocks, axis=1)
    if np.any((cone_sorted < 0) | (cone_sorted > 90)):
        raise InputError("cone angles must lie in [0, 90] deg", path=p, column="cone_deg")
    return AeroDatabase(
        mach_ref.astype(float), np.radians(cone_sorted), coeffs, gamma, meta, form=form
    )


@functools.cache
def default_database() -> AeroDatabase:
    """The bundled modified-Newtonian database (``data/aero/newtonian_harmonic.csv``)."""
    return read_database(data_path(*DEFAULT_DATABASE_FILE))


@functools.cache
def builtin_database(name: str) -> AeroDatabase:
    """A bundled database by name (see :data:`BUILTIN_DATABASES`)."""
    if name == "default":
        return default_database()
    return read_database(data_path(*BUILTIN_DATABASES[name]))


def is_builtin(spec: str | Path | None) -> bool:
    """True for ``None`` and the names of bundled databases (not files)."""
    return spec is None or (isinstance(spec, str) and spec in BUILTIN_DATABASES)


def load_database(spec: str | Path | None) -> AeroDatabase:
    """A bundled database (``None``, ``"default"`` = ``"harmonic"``, ``"series"``) or a file."""
    if spec is None:
        return default_database()
    if is_builtin(spec):
        return builtin_database(str(spec))
    return read_database(spec)


# --- fitting the series to an exact model -----------------------------------------------------

CpExact = Callable[[FloatArray, FloatArray, FloatArray, FloatArray], FloatArray]
"""``cp(mach, alpha_t_rad, delta_clock_rad, cone_rad)``, broadcasting."""


@dataclass(frozen=True)
class FitReport:
    """Fit error of a series table against the exact model it was fitted to.

    ``max_error`` and ``rms_error`` are ``|Cp_fit - Cp_exact|`` divided by
    ``Cp_max(M)``, over the sampled ``alpha_t`` and clock angles, shape (K, L).
    """

    mach: FloatArray
    cone_rad: FloatArray
    max_error: FloatArray
    rms_error: FloatArray
    alpha_t_max_rad: float

    def to_frame(self) -> pd.DataFrame:
        """Long table ``mach, cone_deg, max_error_pct_cpmax, rms_error_pct_cpmax``."""
        n_m, n_c = self.max_error.shape
        return pd.DataFrame(
            {
                "mach": np.repeat(self.mach, n_c),
                "cone_deg": np.tile(np.degrees(self.cone_rad), n_m),
                "max_error_pct_cpmax": 100.0 * self.max_error.reshape(-1),
                "rms_error_pct_cpmax": 100.0 * self.rms_error.reshape(-1),
            }
        )


def fit_series_table(
    exact_cp: CpExact,
    mach_grid: FloatArray,
    cone_grid_rad: FloatArray,
    *,
    alpha_t_max_rad: float = np.radians(40.0),
    n_alpha_t: int = 41,
    n_clock: int = 36,
    regular: bool = True,
    gamma: float = GAMMA_AIR,
    metadata: dict[str, str] | None = None,
    form: str = "series",
) -> tuple[AeroDatabase, FitReport]:
    """Least-squares fit of a form's coefficients to an exact ``Cp`` at every (Mach, cone angle).

    Parameters
    ----------
    exact_cp : callable
        The model to fit, ``cp(mach, alpha_t, delta_clock, cone)``.
    mach_grid, cone_grid_rad : ndarray
        Table grid.
    alpha_t_max_rad : float
        Fit range of total angle of attack, ``[0, alpha_t_max]``.
    n_alpha_t, n_clock : int
        Uniform samples in total angle of attack and clock angle.
    regular : bool
        Series form: fit with ``c2 = c6 = 0`` so that the model is C1 through
        ``alpha_t = 0`` (the physically regular form); otherwise all seven
        terms are free. The harmonic form is regular whatever this says.
    form : {"series", "harmonic"}
        The database form to fit.
    """
    at = np.linspace(0.0, alpha_t_max_rad, n_alpha_t)
    dd = np.linspace(0.0, 2.0 * np.pi, n_clock, endpoint=False)
    A_t, D = np.meshgrid(at, dd, indexing="ij")
    basis = series_basis(A_t.ravel(), D.ravel(), form)  # (P, n_coeffs)
    n_q = basis.shape[1]
    free = [q for q in range(n_q) if not (regular and q in irregular_terms(form))]
    X = basis[:, free]
    m = np.asarray(mach_grid, dtype=float)
    lam = np.asarray(cone_grid_rad, dtype=float)
    coeffs = np.zeros((m.shape[0], lam.shape[0], n_q))
    max_err = np.empty((m.shape[0], lam.shape[0]))
    rms_err = np.empty_like(max_err)
    cmax = cp_max(m, gamma)
    for j, x in enumerate(lam):
        y = exact_cp(m[None, :], A_t.ravel()[:, None], D.ravel()[:, None], np.full(1, x))
        sol, *_ = np.linalg.lstsq(X, y, rcond=None)  # (n_free, K)
        # Terms the model does not have come out as round-off: zero, not noise in the file.
        sol[np.abs(sol) < _ROUNDOFF * cmax[None, :]] = 0.0
        coeffs[:, j, free] = sol.T
        err = np.abs(X @ sol - y) / cmax[None, :]
        max_err[:, j] = err.max(axis=0)
        rms_err[:, j] = np.sqrt(np.mean(err * err, axis=0))
    meta = dict(metadata or {})
    meta.setdefault("fit_alpha_t_max_deg", f"{np.degrees(alpha_t_max_rad):g}")
    meta.setdefault("fit_regular", str(regular).lower())
    meta["fit_max_error_of_cpmax"] = f"{max_err.max():.6g}"
    meta["fit_rms_error_of_cpmax"] = f"{np.sqrt(np.mean(rms_err**2)):.6g}"
    db = AeroDatabase(m.copy(), lam.copy(), coeffs, gamma, meta, form=form)
    return db, FitReport(m.copy(), lam.copy(), max_err, rms_err, alpha_t_max_rad)
