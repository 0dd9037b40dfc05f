"""Shared argument conventions of the ``cevkf`` commands (see ``docs/cli.md``).

Only the standard library is imported here, so that building the parser (and
``cevkf --help``, ``cevkf --version``) costs nothing. Value checks are argparse
``type=`` functions: an impossible value is a usage error (exit code 2) reported
by argparse before any work starts.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from typing import Any

DEFAULT_MARK = "default"
DATABASE_HELP = (
    "aero database CSV, or a bundled one: 'default' (= 'harmonic', Newtonian theory in the "
    "harmonic form) or 'series' (the thesis's seven-term fit of it)"
)


class HelpFormatter(argparse.HelpFormatter):
    """Appends ``(default: X)`` to every option whose help does not already name its default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "%(default)" in text or DEFAULT_MARK in text.lower():
            return text
        if action.default is argparse.SUPPRESS or not action.option_strings:
            return text
        if isinstance(action, argparse._StoreTrueAction):
            return f"{text} (default: off)"
        if action.default is None:
            return text
        return f"{text} (default: %(default)s)"


def subparser(sub: Any, name: str, **kwargs: Any) -> argparse.ArgumentParser:
    """A sub-command parser with the shared help formatter."""
    parser: argparse.ArgumentParser = sub.add_parser(name, formatter_class=HelpFormatter, **kwargs)
    return parser


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """A finite number."""
    return _number(text)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (a seed)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def outlier_sigma(text: str) -> float:
    """0 (keep every sample) or a rejection threshold of at least 2 sigma."""
    value = _number(text)
    if value != 0 and value < 2.0:
        raise argparse.ArgumentTypeError(
            f"must be 0 (keep every sample) or at least 2 sigma, got {text}"
        )
    return value


def angle_deg(limit: float) -> Any:
    """A finite angle in degrees within ``[-limit, limit]``."""

    def parse(text: str) -> float:
        value = _number(text)
        if abs(value) > limit:
            raise argparse.ArgumentTypeError(f"must lie in [-{limit:g}, {limit:g}] deg, got {text}")
        return value

    parse.__name__ = "angle_deg"
    return parse


def add_output(
    p: argparse.ArgumentParser,
    *,
    what: str,
    required: bool = True,
    help_extra: str = "",
    metavar: str = "OUT",
) -> None:
    """``-o/--output`` and ``--force``, worded the same way by every command."""
    p.add_argument(
        "-o",
        "--output",
        required=required,
        metavar=metavar,
        help=f"{what} to write; refused if it exists (unless --force), is inside an input "
        f"or cannot be written{help_extra}",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an existing output as a whole, once the new one is complete",
    )


def add_quiet(p: argparse.ArgumentParser) -> None:
    """``-q/--quiet``: no progress display (the results are still printed)."""
    p.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress display (shown only on a terminal anyway); the closing summary "
        "lines are still printed",
    )


def add_estimation_inputs(p: argparse.ArgumentParser) -> None:
    """``--prior`` and ``--database``, worded the same way by every estimating command."""
    p.add_argument(
        "--prior",
        metavar="FILE",
        help="prior file (JSON, docs/batch.md) (default: radar Mach prior when the shot has "
        "radar, the shot's calibration priors, no alpha/beta prior)",
    )
    p.add_argument(
        "--database",
        default="default",
        metavar="FILE",
        help=DATABASE_HELP,
    )


def estimation_inputs(args: argparse.Namespace) -> list[str | None]:
    """The input files of an estimating command (for the output checks)."""
    from cevkf.aerodb import is_builtin

    return [args.shot, args.prior, None if is_builtin(args.database) else args.database]


@dataclass(frozen=True)
class JobStart:
    """An estimating command past its output check, with the shot read.

    ``out_rules`` are the keyword arguments of ``cevkf.outputs.check_output`` and
    ``output_directory``; ``t0`` (``time.perf_counter``) is when reading began.
    """

    out_rules: dict[str, Any]
    shot: Any
    t0: float
    read_s: float

    def timing(self) -> dict[str, float]:
        """``read_time_s`` and ``total_time_s`` (s) so far, for a result set's summary."""
        return {"read_time_s": self.read_s, "total_time_s": time.perf_counter() - self.t0}


def start_job(args: argparse.Namespace, marker: str, what: str) -> JobStart:
    """Check ``args.output`` before any work, then read ``args.shot``.

    The start every estimating command shares: the output is refused (exit 3)
    before the shot is even read when it exists without ``--force``, lies inside
    an input, or is not a ``what`` (its ``marker`` file).
    """
    from cevkf.outputs import check_output
    from cevkf.shot.io import read_shot

    out_rules = {"force": args.force, "inputs": estimation_inputs(args), "marker": marker,
                 "what": what}  # fmt: skip
    check_output(args.output, **out_rules)
    t0 = time.perf_counter()
    shot = read_shot(args.shot)
    return JobStart(out_rules, shot, t0, time.perf_counter() - t0)


def shot_location(shot: str) -> dict[str, str]:
    """Where a result set's shot is, for its ``summary.json``: ``shot_dir`` as given on the
    command line (relative to where the command ran) and ``shot_dir_abs``, absolute (what
    ``cevkf report`` finds the shot by, from any directory)."""
    from pathlib import Path

    return {"shot_dir": str(Path(shot)), "shot_dir_abs": str(Path(shot).resolve())}


def warn_notes(prog: str, notes: list[str]) -> None:
    """Every note of a job as ``PROG: warning: NOTE`` on standard error."""
    import sys

    for note in notes:
        print(f"{prog}: warning: {note}", file=sys.stderr)


def add_filter(p: argparse.ArgumentParser, *, help_text: str) -> None:
    """``--filter ekf|ukf`` (default ekf); ``help_text`` says what the command runs it for."""
    p.add_argument("--filter", choices=["ekf", "ukf"], default="ekf", help=help_text)


def add_process_model(p: argparse.ArgumentParser) -> None:
    """``--imu`` / ``--no-imu``: the streaming estimators' process model."""
    imu = p.add_mutually_exclusive_group()
    imu.add_argument(
        "--imu",
        dest="imu",
        action="store_const",
        const=True,
        default=None,
        help="IMU-aided process model (default when the shot has gyros and accelerometers "
        "on all three axes)",
    )
    imu.add_argument(
        "--no-imu",
        dest="imu",
        action="store_const",
        const=False,
        help="pressure-only process model (nearly-constant rates), even with an IMU (default: "
        "only when the shot has no full IMU)",
    )


def add_model_shapes(p: argparse.ArgumentParser, help_text: str) -> None:
    """``--model-shapes K``: how many model-error shape terms (0 to 4, default 4).

    The numbers are ``cevkf.core.modelerror.MAX_SHAPES`` and ``DEFAULT_SHAPES``, written
    out: that module loads numba, which the command line's start does not wait for.
    """
    p.add_argument(
        "--model-shapes",
        type=int,
        choices=range(0, 5),
        default=4,
        metavar="K",
        help=help_text,
    )


def add_model_error(p: argparse.ArgumentParser, *, stagnation_shift: bool) -> None:
    """``--no-model-cal``, ``--no-consider`` (``--no-stagnation-shift``): pressure-model error."""
    p.add_argument(
        "--no-model-cal",
        dest="model_cal",
        action="store_false",
        help="do not estimate the pressure model's FADS epsilon (at Mach knots 0.3 apart) with "
        "the calibration; by default it is (the smoother's pressure-only model never does: "
        "without the IMU the flow angles and the model's shape are not separable, "
        "docs/model_error.md), and kept only if the correction is significant",
    )
    p.add_argument(
        "--no-consider",
        dest="consider",
        action="store_false",
        help="report sigmas as if the pressure model and the transducers were exact; by "
        "default the uncertainty of model parameters not estimated (the database's own) and "
        "the shape of the transducers' static error beyond a line (one extra estimator run per "
        "shape component, about two per tap) are "
        "carried as consider covariance (docs/model_error.md)",
    )
    add_model_shapes(
        p,
        "model-error terms in the impact angle eta, each with a coefficient at Mach knots "
        "0.6 apart: the nose level (a Cp_max scale, considered: the pressures cannot tell it "
        "from Mach), then up to three shapes u^2 (1 - u^2) P_k(2u^2 - 1), u = cos eta, "
        "estimated with the epsilon where the shot informs them (0 to 4; default 4; 0: epsilon "
        "and the stagnation-point shift alone; docs/model_error.md)",
    )
    if stagnation_shift:
        p.add_argument(
            "--no-stagnation-shift",
            dest="stagnation_shift",
            action="store_false",
            help="do not estimate the pressure model's stagnation-point shift (a scale of the "
            "flow angles the table may lack; a priori the database's "
            "uncertainty_stagnation_shift_sigma); by default it is estimated with the epsilon, "
            "or considered where the shot cannot tell it (docs/model_error.md)",
        )


def add_preprocessing(p: argparse.ArgumentParser, *, running_mean_ms: float) -> None:
    """Preprocessing options of the recorded-shot commands (docs/recorded.md)."""
    g = p.add_argument_group("preprocessing (thesis ch. 3)")
    g.add_argument(
        "--rate",
        type=positive_float,
        metavar="HZ",
        help="rate of the common time base (default: the median channel rate, the PCM frame rate)",
    )
    g.add_argument(
        "--running-mean-ms",
        type=nonnegative_float,
        default=running_mean_ms,
        metavar="MS",
        help="running-mean window on every channel; 0 switches smoothing off",
    )
    g.add_argument(
        "--no-repair",
        action="store_true",
        help="drop saturated gyro samples instead of bridging each clipped span with the "
        "thesis's parabola",
    )
    g.add_argument(
        "--decimate",
        type=positive_int,
        default=1,
        metavar="K",
        help="keep every K-th instant of the common time base",
    )
    g.add_argument(
        "--spike-sigma",
        type=outlier_sigma,
        default=8.0,
        metavar="K",
        help="drop samples beyond K robust sigmas from their neighbours' median; 0 keeps all",
    )


def preprocessing_options(args: argparse.Namespace) -> Any:
    """The :class:`cevkf.pipeline.recorded.preprocess.PreprocessOptions` the arguments ask for."""
    from cevkf.pipeline.recorded.preprocess import PreprocessOptions

    return PreprocessOptions(
        rate_hz=args.rate,
        running_mean_s=args.running_mean_ms * 1e-3,
        repair_kinds=() if args.no_repair else ("gyro",),
        decimate=args.decimate,
        outlier_sigma=args.spike_sigma,
    )


def add_report_flag(p: argparse.ArgumentParser) -> None:
    """``--report``: also write ``OUT/report.html`` (``cevkf report``'s page of the result)."""
    p.add_argument(
        "--report",
        action="store_true",
        help="also write OUT/report.html, the self-contained HTML report of the result set "
        "(docs/report.md)",
    )


def settings_of(args: argparse.Namespace, names: tuple[str, ...]) -> dict[str, Any]:
    """The options ``names`` of a command as plain JSON values (recorded in summary.json)."""
    out: dict[str, Any] = {}
    for name in names:
        value = getattr(args, name, None)
        out[name] = (
            value if isinstance(value, bool | int | float | str) or value is None else str(value)
        )
    return out
