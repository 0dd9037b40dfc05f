"""``cevkf calibrate``: transducer scale, bias, noise and non-linearity from static records."""

from __future__ import annotations

import argparse
from typing import Any

from cevkf.cli._args import add_output, add_quiet, nonnegative_float, positive_float, positive_int
from cevkf.cli._args import subparser as _subparser


def register(sub: Any) -> None:
    """Add the ``calibrate`` sub-command."""
    p = _subparser(
        sub,
        "calibrate",
        help="transducer calibration from static pressure-vessel records (thesis 4.2)",
        description="Find the settled plateaus of the reference pressure in each record, fit "
        "every transducer's best-fit straight line through its plateau means (scale, bias and "
        "their sigmas), its noise and its non-linearity, and write them as a prior file for "
        "cevkf batch / smooth --prior (docs/recorded.md, docs/batch.md).",
    )
    p.add_argument(
        "records",
        nargs="+",
        metavar="RECORDS",
        help="calibration record CSV files (t_s, p_ref_pa, <name>_pa ...), fitted together",
    )
    add_output(p, what="prior file (JSON)")
    p.add_argument(
        "--taps",
        metavar="LIST",
        help="comma-separated transducers to write as taps (default: every column but 'blind')",
    )
    p.add_argument(
        "--degree",
        type=positive_int,
        default=3,
        metavar="N",
        help="degree of the polynomial whose deviation from the line is the non-linearity",
    )
    p.add_argument(
        "--scale-allowance",
        type=nonnegative_float,
        default=0.0,
        metavar="S",
        help="added in quadrature to every scale sigma: what may change before the shot",
    )
    p.add_argument(
        "--bias-allowance-pa",
        type=nonnegative_float,
        default=0.0,
        metavar="PA",
        help="added in quadrature to every bias sigma (thermal zero shift: about 1 %% FS per "
        "100 F for the Kulite XCEL-100)",
    )
    p.add_argument(
        "--window-s",
        type=positive_float,
        default=0.5,
        metavar="S",
        help="averaging window of the plateau detection",
    )
    p.add_argument(
        "--min-plateau-s",
        type=positive_float,
        default=1.0,
        metavar="S",
        help="shortest settled span counted as a plateau",
    )
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    """Check the output, read and fit the records, write the prior file."""
    import json

    from cevkf.outputs import check_output, output_file

    check_output(args.output, directory=False, force=args.force, inputs=args.records)
    from cevkf.pipeline.recorded.calibrate import fit_records, prior_document, read_record

    records = [read_record(r, args.window_s, args.min_plateau_s) for r in args.records]
    fits = fit_records(records, args.degree)
    taps = [t.strip() for t in args.taps.split(",")] if args.taps else None
    doc = prior_document(
        fits,
        records,
        taps=taps,
        degree=args.degree,
        scale_allowance=args.scale_allowance,
        bias_allowance_pa=args.bias_allowance_pa,
    )
    with output_file(args.output, force=args.force, inputs=args.records) as out:
        out.path.write_text(json.dumps(doc, indent=2) + "\n")
    print_table(fits, doc["taps"])
    print(f"{sum(len(r.spans) for r in records)} plateaus in {len(records)} records; "
          f"prior file {args.output}")  # fmt: skip
    return 0


def print_table(fits: dict[str, Any], written: dict[str, dict[str, float]]) -> None:
    """The fits as written to the prior file: its sigmas, and the fit's own in brackets.

    ``written`` is the prior file's ``taps``; a transducer not in it (``blind``, or one
    ``--taps`` leaves out) shows its fit with ``-`` for the sigmas it would be written with.
    """
    print(
        f"{'transducer':>10} {'scale':>9} {'+- sigma':>11} {'(fit)':>10} {'bias (Pa)':>9} "
        f"{'+- sigma':>8} {'(fit)':>6} {'noise':>7} {'nonlin':>7}"
    )
    for name, f in fits.items():
        entry = written.get(name)
        fit = {"scale": f.scale, "bias_pa": f.bias_pa, "noise_sigma_pa": f.noise_sigma_pa,
               "static_error_pa": f.nonlinearity_pa}  # fmt: skip
        shown = fit if entry is None else entry
        s_sig = "-" if entry is None else f"{entry['scale_sigma']:.6f}"
        b_sig = "-" if entry is None else f"{entry['bias_sigma_pa']:.0f}"
        b_fit = f"({f.bias_sigma_pa:.0f})"
        print(
            f"{name:>10} {shown['scale']:9.6f} +- {s_sig:>8} ({f.scale_sigma:.6f}) "
            f"{shown['bias_pa']:9.0f} +- {b_sig:>5} {b_fit:>6} "
            f"{shown['noise_sigma_pa']:7.1f} {shown['static_error_pa']:7.0f}"
        )
    print("sigma: as written to the prior file (the fit's, with the non-linearity's effect on")
    print("a shot's local line and the allowances, in quadrature); (fit): the line fit's own")
    left_out = [name for name in fits if name not in written]
    if left_out:
        print(f"not written to the prior file: {', '.join(left_out)}")
