"""A campaign's settings and the plan of its runs: seeds, randomised conditions, truths.

Run ``i`` of a campaign with first seed ``s`` is the simulated shot of seed
``s + i`` (the simulator's own streams: sensor noise, transducer calibration and
static error, IMU errors, the launch tip-off's draw), flown from launch
conditions drawn uniformly in the campaign's ranges from a stream of its own,
``default_rng(SeedSequence(s + i, spawn_key=(CAMPAIGN_STREAM,)))``, which the
simulator never uses; its pressure truth is ``truths[i % len(truths)]``. So a
run depends on its seed and the settings only: :func:`plan_run` gives the same
:class:`RunSpec` whenever it is asked, in any process, and the spec's
``config`` (the full simulator configuration, every draw applied) with its
seed and truth reproduces the shot bit for bit (``cevkf simulate``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cevkf.core.modelerror import DEFAULT_SHAPES
from cevkf.sim.config import SimConfig, config_from_dict, config_to_dict, validate_config
from cevkf.sim.names import KNOWN_FORM_TRUTHS, PRESSURE_TRUTHS

# The campaign's own random stream of a seed (the simulator's are 0..11).
CAMPAIGN_STREAM = 1000

ESTIMATORS = ("batch", "filter", "smoother")

# Quantities a campaign may randomise: name -> (config section, key).
VARIABLES: dict[str, tuple[str, str]] = {
    "mach": ("launch", "mach"),
    "tip_off_angle_deg": ("launch", "tip_off_angle_deg"),
    "tip_off_rate_deg_s": ("launch", "tip_off_rate_deg_s"),
    "roll_rate_deg_s": ("launch", "roll_rate_deg_s"),
    "altitude_m": ("launch", "altitude_m"),
    "delta_t_k": ("atmosphere", "delta_t_k"),
}

# Default ranges (uniform): muzzle Mach (muzzle velocity), the launch package's
# tip-off magnitudes (the simulator draws each shot's own about them), the spin,
# the range's altitude and the day's temperature offset from the standard atmosphere.
DEFAULT_RANGES: dict[str, tuple[float, float]] = {
    "mach": (2.4, 3.0),
    "tip_off_angle_deg": (2.0, 8.0),
    "tip_off_rate_deg_s": (300.0, 1000.0),
    "roll_rate_deg_s": (800.0, 1600.0),
    "altitude_m": (0.0, 1000.0),
    "delta_t_k": (-15.0, 15.0),
}


@dataclass(frozen=True)
class CampaignSettings:
    """Everything the runs of a campaign depend on (its manifest), not how many there are.

    Attributes
    ----------
    first_seed : int
        Seed of run 0; run ``i`` has seed ``first_seed + i``.
    layout : str
        Tap layout (``5tap``, ``9tap`` or a layout CSV file).
    truths : tuple of str
        Pressure truths, cycled over the runs.
    duration_s : float
        Record length (s).
    rate_hz : float
        Telemetry frame rate (Hz).
    record_start_s : float
        Record start after muzzle exit (s).
    ranges : dict
        Randomised quantity -> (low, high), uniform; empty: the base launch for every
        run (the simulator's tip-off draw still varies with the seed).
    estimators : tuple of str
        Which of ``batch``, ``filter``, ``smoother`` are scored.
    method : str
        ``ekf`` or ``ukf`` for the filter and smoother.
    model_cal, consider : bool
        The estimators' in-flight model calibration and consider covariance.
    model_shapes : int
        Model-error shape functions the estimators carry (``--model-shapes``).
    base_config : dict
        The simulator configuration the runs start from (``config_to_dict``).
    """

    first_seed: int = 1
    layout: str = "9tap"
    truths: tuple[str, ...] = KNOWN_FORM_TRUTHS
    duration_s: float = 0.3
    rate_hz: float = 2000.0
    record_start_s: float = 0.2
    ranges: dict[str, tuple[float, float]] = field(default_factory=lambda: dict(DEFAULT_RANGES))
    estimators: tuple[str, ...] = ESTIMATORS
    method: str = "ekf"
    model_cal: bool = True
    consider: bool = True
    model_shapes: int = DEFAULT_SHAPES
    base_config: dict[str, Any] = field(default_factory=lambda: config_document(SimConfig()))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (tuples as lists), as stored in the manifest."""
        d = dataclasses.asdict(self)
        d["truths"] = list(self.truths)
        d["estimators"] = list(self.estimators)
        d["ranges"] = {k: [float(lo), float(hi)] for k, (lo, hi) in self.ranges.items()}
        return _jsonable(d)  # type: ignore[no-any-return]

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CampaignSettings:
        """Inverse of :meth:`to_dict`."""
        return cls(
            first_seed=int(d["first_seed"]),
            layout=str(d["layout"]),
            truths=tuple(d["truths"]),
            duration_s=float(d["duration_s"]),
            rate_hz=float(d["rate_hz"]),
            record_start_s=float(d["record_start_s"]),
            ranges={k: (float(v[0]), float(v[1])) for k, v in d["ranges"].items()},
            estimators=tuple(d["estimators"]),
            method=str(d["method"]),
            model_cal=bool(d["model_cal"]),
            consider=bool(d["consider"]),
            # Campaigns from before the shape terms ran without them.
            model_shapes=int(d.get("model_shapes", 0)),
            base_config=d["base_config"],
        )


def config_document(cfg: SimConfig) -> dict[str, Any]:
    """A simulator configuration as a JSON document (lists for tuples), for specs and manifests;
    :func:`cevkf.sim.config.config_from_dict` reads it back."""
    doc: dict[str, Any] = _jsonable(config_to_dict(cfg))
    return doc


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: all it takes to reproduce it alone.

    Attributes
    ----------
    index : int
        Run number in the campaign (0-based).
    seed : int
        The simulator's seed.
    truth : str
        Pressure truth of the shot.
    layout : str
        Tap layout.
    config : dict
        Full simulator configuration (``config_to_dict``), the draws applied.
    draws : dict
        The randomised values of this run (name -> value, the units in the name).
    estimators : tuple of str
        Estimators scored.
    method : str
        Filter method.
    model_cal, consider : bool
        Estimator model-error options.
    model_shapes : int
        Model-error shape functions the estimators carry.
    """

    index: int
    seed: int
    truth: str
    layout: str
    config: dict[str, Any]
    draws: dict[str, float]
    estimators: tuple[str, ...]
    method: str
    model_cal: bool
    consider: bool
    model_shapes: int = 0

    def sim_config(self) -> SimConfig:
        """The simulator configuration of the run."""
        return config_from_dict(self.config)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        d = dataclasses.asdict(self)
        d["estimators"] = list(self.estimators)
        return _jsonable(d)  # type: ignore[no-any-return]

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunSpec:
        """Inverse of :meth:`to_dict`."""
        return cls(
            index=int(d["index"]),
            seed=int(d["seed"]),
            truth=str(d["truth"]),
            layout=str(d["layout"]),
            config=d["config"],
            draws={k: float(v) for k, v in d["draws"].items()},
            estimators=tuple(d["estimators"]),
            method=str(d["method"]),
            model_cal=bool(d["model_cal"]),
            consider=bool(d["consider"]),
            model_shapes=int(d.get("model_shapes", 0)),
        )


def check_settings(settings: CampaignSettings) -> None:
    """Refuse impossible settings before any work (``ValueError`` naming the setting)."""
    if not settings.truths:
        raise ValueError("truths: at least one pressure truth is needed")
    for t in settings.truths:
        if t not in PRESSURE_TRUTHS:
            raise ValueError(f"truths: unknown pressure truth {t!r} ({', '.join(PRESSURE_TRUTHS)})")
    if not settings.estimators:
        raise ValueError("estimators: at least one estimator is needed")
    for e in settings.estimators:
        if e not in ESTIMATORS:
            raise ValueError(f"estimators: unknown estimator {e!r} ({', '.join(ESTIMATORS)})")
    if settings.method not in ("ekf", "ukf"):
        raise ValueError(f"method: {settings.method!r} is neither ekf nor ukf")
    for name, (lo, hi) in settings.ranges.items():
        if name not in VARIABLES:
            raise ValueError(f"ranges: unknown quantity {name!r} ({', '.join(VARIABLES)})")
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ValueError(f"ranges: {name} needs finite LO <= HI, got {lo:g}:{hi:g}")
    # Both ends of every range must give a valid simulator configuration.
    base = config_from_dict(settings.base_config)
    for pick in (0, 1):
        values = {name: rng[pick] for name, rng in settings.ranges.items()}
        validate_config(_apply(base, settings, values))


def _apply(base: SimConfig, settings: CampaignSettings, values: dict[str, float]) -> SimConfig:
    """``base`` with the record window and the randomised ``values`` applied."""
    sections: dict[str, dict[str, float]] = {}
    for name, value in values.items():
        section, key = VARIABLES[name]
        sections.setdefault(section, {})[key] = value
    tel = dataclasses.replace(
        base.telemetry,
        duration_s=settings.duration_s,
        frame_rate_hz=settings.rate_hz,
        record_start_s=settings.record_start_s,
    )
    cfg = dataclasses.replace(base, telemetry=tel)
    for section, updates in sections.items():
        cfg = dataclasses.replace(cfg, **{section: dataclasses.replace(getattr(cfg, section),
                                                                       **updates)})  # fmt: skip
    return cfg


def run_draws(settings: CampaignSettings, seed: int) -> dict[str, float]:
    """The randomised values of the run with ``seed``, in a fixed order (:data:`VARIABLES`)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(CAMPAIGN_STREAM,)))
    u = rng.random(len(VARIABLES))  # one draw per known quantity, used or not
    out = {}
    for k, name in enumerate(VARIABLES):
        if name in settings.ranges:
            lo, hi = settings.ranges[name]
            out[name] = float(lo + (hi - lo) * u[k])
    return out


def plan_run(settings: CampaignSettings, index: int) -> RunSpec:
    """The spec of run ``index`` (deterministic: see the module docstring)."""
    if index < 0:
        raise ValueError(f"run index must be >= 0, got {index}")
    seed = settings.first_seed + index
    draws = run_draws(settings, seed)
    cfg = _apply(config_from_dict(settings.base_config), settings, draws)
    return RunSpec(
        index=index,
        seed=seed,
        truth=settings.truths[index % len(settings.truths)],
        layout=settings.layout,
        config=config_document(cfg),
        draws=draws,
        estimators=settings.estimators,
        method=settings.method,
        model_cal=settings.model_cal,
        consider=settings.consider,
        model_shapes=settings.model_shapes,
    )


__all__ = [
    "CAMPAIGN_STREAM",
    "DEFAULT_RANGES",
    "ESTIMATORS",
    "VARIABLES",
    "CampaignSettings",
    "RunSpec",
    "check_settings",
    "config_document",
    "plan_run",
    "run_draws",
]
