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
    from cevkf.pipeline.calibrate import fit_records, prior_document, read_record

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
    print(f"{'transducer':>10} {'scale':>20} {'bias (Pa)':>18} {'noise':>8} {'nonlin':>8}")
    for name, f in fits.items():
        print(
            f"{name:>10} {f.scale:9.6f} +- {f.scale_sigma:.6f} {f.bias_pa:8.0f} +- "
            f"{f.bias_sigma_pa:5.0f} {f.noise_sigma_pa:8.1f} {f.nonlinearity_pa:8.0f}"
        )
    print(f"{sum(len(r.spans) for r in records)} plateaus in {len(records)} records; "
          f"prior file {args.output}")  # fmt: skip
    return 0
