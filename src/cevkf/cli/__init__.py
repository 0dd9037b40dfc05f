"""The ``cevkf`` command line.

Exit codes: 0 success, 1 internal error, 2 usage error, 3 bad input (the
message names the file, column and row), 4 an estimator did not converge.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from cevkf import __version__
from cevkf.cli import (
    anchor_cmd,
    batch_cmd,
    layout_cmd,
    pressure_cmd,
    show_cmd,
    simulate_cmd,
)
from cevkf.errors import EXIT_INTERNAL, CevkfError


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one sub-parser per command."""
    parser = argparse.ArgumentParser(
        prog="cevkf",
        description="Flight reconstruction of gun-launched scale capsules from forebody "
        "pressure taps (Mach, angle of attack, sideslip, transducer scale and bias).",
        epilog="Exit codes: 0 ok, 1 internal error, 2 usage, 3 bad input, 4 not converged.",
    )
    parser.add_argument("--version", action="version", version=f"cevkf {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in (batch_cmd, simulate_cmd, show_cmd, layout_cmd, pressure_cmd, anchor_cmd):
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cevkf`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args.func(args))
    except CevkfError as exc:
        print(f"cevkf {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:  # pragma: no cover
        return 130
    except BrokenPipeError:
        # The reader (e.g. `| head`) went away: not an error of ours.
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except Exception as exc:  # pragma: no cover - reported, not hidden
        print(f"cevkf {args.command}: internal error: {exc!r}", file=sys.stderr)
        return EXIT_INTERNAL
