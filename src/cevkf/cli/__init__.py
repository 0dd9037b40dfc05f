"""The ``cevkf`` command line.

Exit codes (the one place that maps exceptions to them is :func:`main`):

= ==================================================================================
0 success
1 internal error (a bug: reported on one line, "internal error: ...")
2 usage error: argparse's own, and impossible argument values (``--max-iter 0``)
3 bad input or an output that cannot be written; the message names the file
  (and column, row or field)
4 an estimator did not converge; nothing is written, earlier results are intact
5 ``cevkf check``: a consistency check failed (the table says which)
= ==================================================================================

Sub-command modules import only the standard library at module level, and
their heavy dependencies (numpy, pandas, scipy, numba, matplotlib) inside
``run``, so that ``cevkf --help`` and ``--version`` start in milliseconds and
each command loads only what it uses. Conventions: ``docs/cli.md``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from types import FrameType

from cevkf import __version__
from cevkf.cli import (
    anchor_cmd,
    angles_cmd,
    batch_cmd,
    calibrate_cmd,
    check_cmd,
    coefficients_cmd,
    layout_cmd,
    live_cmd,
    montecarlo_cmd,
    pressure_cmd,
    replay_cmd,
    report_cmd,
    run_cmd,
    show_cmd,
    simulate_cmd,
    smooth_cmd,
)
from cevkf.cli._args import HelpFormatter
from cevkf.errors import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_USAGE, CevkfError, UsageError

COMMANDS = (
    run_cmd,
    batch_cmd,
    smooth_cmd,
    check_cmd,
    angles_cmd,
    coefficients_cmd,
    calibrate_cmd,
    replay_cmd,
    live_cmd,
    simulate_cmd,
    montecarlo_cmd,
    show_cmd,
    layout_cmd,
    pressure_cmd,
    anchor_cmd,
    report_cmd,
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one sub-parser per command."""
    parser = argparse.ArgumentParser(
        prog="cevkf",
        formatter_class=HelpFormatter,
        description="Flight reconstruction of gun-launched scale capsules from forebody "
        "pressure taps (Mach, angle of attack, sideslip, transducer scale and bias).",
        epilog="Exit codes: 0 ok, 1 internal error, 2 usage error, 3 bad input or unwritable "
        "output, 4 not converged, 5 a check failed. 'cevkf COMMAND --help' documents each "
        "command.",
    )
    parser.add_argument("--version", action="version", version=f"cevkf {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMANDS:
        module.register(sub)
    return parser


def _on_sigterm(signum: int, frame: FrameType | None) -> None:
    # Unwind like an interrupt, so that staged outputs are removed and earlier results kept.
    del frame
    raise SystemExit(128 + signum)


def _os_error_message(exc: OSError) -> str:
    where = [str(p) for p in (exc.filename, exc.filename2) if p is not None]
    what = exc.strerror or str(exc)
    return f"{' -> '.join(where)}: {what}" if where else what


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cevkf`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    name = f"cevkf {args.command}"
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return int(args.func(args))
    except BrokenPipeError:
        # The reader (e.g. `| head`) went away: not an error of ours.
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except UsageError as exc:
        sub_parser = getattr(args, "parser", None)
        if sub_parser is not None:
            sub_parser.print_usage(sys.stderr)
        print(f"{name}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except CevkfError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:
        print(f"{name}: error: {_os_error_message(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{name}: interrupted; nothing was replaced", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: one line, not a traceback (CEVKF_DEBUG=1 shows it)
        import os

        if os.environ.get("CEVKF_DEBUG"):
            raise
        print(
            f"{name}: internal error: {type(exc).__name__}: {exc} (please report it)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL
