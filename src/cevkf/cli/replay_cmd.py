"""``cevkf replay``: a recorded shot through the causal filter in real time, or sent out."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from cevkf.cli._args import (
    add_estimation_inputs,
    add_filter,
    add_model_shapes,
    add_process_model,
    add_quiet,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
)
from cevkf.cli._args import subparser as _subparser

NAME = "cevkf replay"


def frame_step(text: str) -> int:
    """``auto`` (0) or a frame step >= 1."""
    if text == "auto":
        return 0
    return positive_int(text)


def probability(text: str) -> float:
    """A probability in [0, 1]."""
    value = nonnegative_float(text)
    if value > 1.0:
        raise argparse.ArgumentTypeError(f"must lie in [0, 1], got {text}")
    return value


def add_realtime_options(p: argparse.ArgumentParser, *, paced_default: str) -> None:
    """Options shared by ``replay`` and ``live``: filter, output stream, degraded mode."""
    add_filter(p, help_text="extended or unscented Kalman filter (causal: no smoother)")
    add_process_model(p)
    add_estimation_inputs(p)
    p.add_argument(
        "--gate",
        type=nonnegative_float,
        default=25.0,
        metavar="NIS",
        help="reject a sample whose post-fit innovation squared exceeds NIS sigmas^2; 0 keeps "
        "every sample",
    )
    p.add_argument(
        "--no-model-cal",
        dest="model_cal",
        action="store_false",
        help="do not estimate the pressure model's FADS epsilon in flight: the table is taken "
        "as exact (what cevkf smooth --no-model-cal --no-consider assumes; faster, but the "
        "sigmas leave out the table's error); by default epsilon is estimated at Mach knots "
        "0.3 apart from the Mach at the start down to half of it",
    )
    p.add_argument(
        "--stagnation-shift",
        action="store_true",
        help="also estimate a stagnation-point shift of the pressure model in flight",
    )
    add_model_shapes(
        p,
        "model-error terms in the impact angle estimated in flight with the epsilon, "
        "each at Mach knots 0.6 apart: the nose level, then up to three shapes (0 to 4; "
        "default 4; 0: epsilon alone; as cevkf smooth --model-shapes, but the nose level "
        "is a state: a causal filter has no later pass to consider it in)",
    )
    p.add_argument(
        "--format",
        choices=["jsonl", "csv"],
        help="estimate stream format (default: from the file name; JSON lines for standard output)",
    )
    p.add_argument(
        "--rate",
        type=nonnegative_float,
        default=200.0,
        metavar="HZ",
        help="estimates written per second of shot time (the first processed frame "
        "of every 1/HZ); 0 writes every processed frame",
    )
    p.add_argument(
        "--frame-step",
        type=frame_step,
        default=0,
        metavar="auto|M",
        help="use only frames whose number is a multiple of M (the others' pressure samples "
        f"are skipped and counted); auto: {paced_default} (default: auto)",
    )
    p.add_argument(
        "--max-frame-step",
        type=positive_int,
        default=64,
        metavar="M",
        help="largest frame step the automatic degraded mode goes to",
    )
    p.add_argument(
        "--max-lag-ms",
        type=positive_float,
        default=50.0,
        metavar="MS",
        help="an epoch waiting longer than this for the filter counts as falling behind",
    )
    p.add_argument(
        "--tick-ms",
        type=positive_float,
        default=5.0,
        metavar="MS",
        help="paced runs: how often what has arrived goes to the filter (latency "
        "against overhead per pass)",
    )
    p.add_argument(
        "--imu-warmup",
        type=positive_int,
        default=256,
        metavar="N",
        help="IMU samples per channel that fix its noise level before the filter starts",
    )


def register(sub: Any) -> None:
    """Add the ``replay`` sub-command."""
    p = _subparser(
        sub,
        "replay",
        help="replay a recorded shot through the causal filter in real time, or send it as "
        "telemetry packets",
        description="Feed the shot's samples to the causal EKF/UKF in timestamp order, paced "
        "against the wall clock (or as fast as possible), and stream the estimates (t, Mach, "
        "alpha, beta with sigma, every tap's scale and bias) as JSON lines or CSV, one flushed "
        "line each. An epoch is processed once its frame and the IMU inputs up to its time "
        "have arrived. When the filter cannot keep up it uses only every M-th frame (the "
        "degraded mode) and says so. The report (throughput, latency, whether it kept up) goes "
        "to standard error. With --send the shot goes out as UDP telemetry packets instead "
        "(docs/telemetry.md) for 'cevkf live'. docs/replay.md.",
    )
    p.add_argument("shot", help="shot directory (read only)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument(
        "--speed",
        type=positive_float,
        default=1.0,
        metavar="X",
        help="shot seconds per wall-clock second",
    )
    pace.add_argument(
        "--asap",
        action="store_true",
        help="as fast as possible (a throughput measurement: no pacing, no "
        "degraded mode unless --frame-step)",
    )
    p.add_argument(
        "-o",
        "--output",
        default="-",
        metavar="FILE|-",
        help="estimate stream: a new file (.jsonl/.ndjson/.json or .csv; refused if it "
        "exists unless --force; written line by line as the replay goes), or - for "
        "standard output",
    )
    p.add_argument("--force", action="store_true", help="replace an existing output file or report")
    p.add_argument(
        "--report",
        metavar="FILE",
        help="also write the report as JSON to FILE (default: standard error only)",
    )
    add_realtime_options(
        p, paced_default="1, halved and doubled to keep up when paced; 1 with --asap"
    )
    send = p.add_argument_group("sending telemetry (--send)")
    send.add_argument(
        "--send",
        metavar="udp://HOST:PORT",
        help="send the shot as telemetry packets to this address instead of "
        "estimating (paced by --speed) (default: estimate)",
    )
    send.add_argument(
        "--packet-bytes", type=positive_int, default=1400, metavar="N", help="largest datagram"
    )
    send.add_argument(
        "--packet-ms",
        type=positive_float,
        default=0.5,
        metavar="MS",
        help="longest stretch of shot time one packet holds",
    )
    for name, what in (
        ("loss", "lost"),
        ("reorder", "held back 1-8 packets"),
        ("duplicate", "sent twice"),
        ("truncate", "cut short"),
        ("corrupt", "sent with a flipped bit"),
    ):
        send.add_argument(
            f"--{name}",
            type=probability,
            default=0.0,
            metavar="P",
            help=f"fault injection (tests): probability a packet is {what}",
        )
    send.add_argument(
        "--garbage",
        type=probability,
        default=0.0,
        metavar="P",
        help="fault injection: probability of a garbage datagram after a packet",
    )
    send.add_argument(
        "--seed", type=nonnegative_int, default=0, metavar="N", help="seed of the fault injection"
    )
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def realtime_options(args: argparse.Namespace, *, speed: float | None) -> Any:
    """The :class:`RealtimeOptions` of the shared arguments."""
    from pathlib import Path

    from cevkf.pipeline.live.realtime import RealtimeOptions
    from cevkf.pipeline.models.priors import read_prior_file

    auto = args.frame_step == 0
    return RealtimeOptions(
        method=args.filter,
        imu=args.imu,
        frame_step=1 if auto else args.frame_step,
        adaptive=auto and speed is not None,
        max_frame_step=args.max_frame_step,
        output_rate_hz=args.rate,
        max_lag_s=args.max_lag_ms / 1e3,
        speed=speed,
        gate_nis=args.gate,
        model_cal=args.model_cal,
        stagnation_shift=args.stagnation_shift and args.model_cal,
        shapes=args.model_shapes,
        database=None if args.database == "default" else args.database,
        prior_doc=read_prior_file(args.prior),
        prior_path=None if args.prior is None else Path(args.prior),
    )


def _stop_flag() -> tuple[list[int], Any]:
    """Handlers turning SIGINT/SIGTERM into a flag (the loop stops and reports)."""
    import signal
    import threading

    flag: list[int] = []
    previous: dict[int, Any] = {}

    def handler(signum: int, frame: Any) -> None:
        del frame
        flag.append(signum)

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)

    def restore() -> None:
        for sig, h in previous.items():
            signal.signal(sig, h)

    return flag, restore


def run(args: argparse.Namespace) -> int:
    """Replay (estimate) or send."""
    if args.send is not None:
        return _send(args)
    return _replay(args)


def _check_outputs(args: argparse.Namespace) -> None:
    from cevkf.cli._args import estimation_inputs
    from cevkf.errors import UsageError
    from cevkf.outputs import check_output
    from cevkf.pipeline.live.estimate_writer import format_for

    if args.output != "-":
        check_output(
            args.output,
            directory=False,
            force=args.force,
            inputs=estimation_inputs(args),
            what="estimate stream",
        )
    if args.report is not None:
        check_output(
            args.report,
            directory=False,
            force=args.force,
            inputs=estimation_inputs(args),
            what="report",
        )
        if args.report == args.output:
            raise UsageError("--report and -o name the same file")
    try:
        format_for(args.output, args.format)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def print_report(
    rep: dict[str, Any], name: str, *, file: Any = None, paced_by_sender: bool = False
) -> None:
    """The replay/live report in a few lines."""
    out = sys.stderr if file is None else file

    def ms(d: dict[str, Any] | None) -> str:
        if not d or d.get("p50") is None:
            return "n/a"
        return (
            f"p50 {d['p50']:.2f} ms, p90 {d['p90']:.2f} ms, p99 {d['p99']:.2f} ms, "
            f"max {d['max']:.2f} ms"
        )

    sps = rep.get("samples_per_s")
    rtm = rep.get("real_time_multiple")
    # Received live, the shot comes at the sender's pace: the wall time is the sender's,
    # and only the filter's own multiple says how much faster than real time it ran.
    pace = (
        f"the sender's pace; filter alone {rep.get('filter_real_time_multiple') or 0:.2f}x "
        "real time"
        if paced_by_sender
        else f"{0 if rtm is None else rtm:.2f}x real time (after the start "
        f"{rep.get('real_time_multiple_after_start') or 0:.2f}x, filter alone "
        f"{rep.get('filter_real_time_multiple') or 0:.2f}x)"
    )
    print(
        f"{name}: {rep['method']} ({rep['process_model']}): {rep['frames']} frames, "
        f"{rep['epochs_processed']} processed, {rep['pressure_samples']} pressure samples in "
        f"{rep['wall_s']:.3f} s: {0 if sps is None else sps:.0f} samples/s, {pace}; "
        f"{rep['rows_written']} estimates written",
        file=out,
    )
    print(f"{name}: latency (epoch ready -> estimate): {ms(rep['latency_ms'])}", file=out)
    if rep.get("age_ms"):
        print(f"{name}: age (sample time -> estimate), after the start: {ms(rep['age_ms'])}; "
              f"largest over every estimate {rep.get('age_max_ms') or 0:.2f} ms",
              file=out)  # fmt: skip
    if rep.get("speed") is not None:
        verdict = "kept up" if rep["kept_up"] else "did NOT keep up"
        print(
            f"{name}: {verdict}: the longest an epoch waited for the filter was "
            f"{rep['max_lag_ms']:.1f} ms (allowed {rep['max_lag_allowed_ms']:.0f} ms)",
            file=out,
        )
    if rep["frames_skipped"] or rep["step_changes"]:
        steps = ", ".join(f"step {k}: {v} frames" for k, v in rep["frames_by_step"].items())
        print(
            f"{name}: degraded mode: {rep['frames_skipped']} frames skipped "
            f"({rep['samples_skipped']} pressure samples not used); {steps}",
            file=out,
        )
        for c in rep["step_changes"]:
            print(
                f"{name}:   t = {c['t_s']:.4f} s: frame step {c['old']} -> {c['new']} "
                f"(utilisation {c['utilisation']:.2f})",
                file=out,
            )
    me = rep.get("model_error")
    if me and me.get("estimate") is not None:
        vals = ", ".join(
            f"{n} {v:+.4f} ± {sg:.4f}"
            for n, v, sg in zip(me["parameters"], me["estimate"], me["sigma"], strict=True)
        )
        print(f"{name}: pressure model estimated in flight, at the end: {vals}", file=out)
    if rep.get("filter_restarts"):
        print(f"{name}: the filter restarted {rep['filter_restarts']} times", file=out)
    tr = rep.get("truth")
    if tr:
        w3 = tr["within_3sigma"]
        print(f"{name}: against the shot's truth ({tr['instants']} lines): RMS Mach "
              f"{tr['mach_rms']:.4f}, alpha {tr['alpha_rms_deg']:.3f} deg, beta "
              f"{tr['beta_rms_deg']:.3f} deg; within 3 sigma {w3['mach']:.0%}, {w3['alpha']:.0%}, "
              f"{w3['beta']:.0%}; mean NEES {tr['mean_nees']:.3g} (diagonal, 3 when consistent)",
              file=out)  # fmt: skip
    limits = rep.get("sigma_lower_bound")
    if limits:
        print(f"{name}: note: the sigmas are a lower bound of the errors: " + "; ".join(limits)
              + " (docs/replay.md, Limits; the recorded shot's cevkf smooth is the estimate to "
              "defend)", file=out)  # fmt: skip
    for w in rep.get("warnings", []):
        print(f"{name}: warning: {w}", file=out)


# The estimate columns scored against a shot's truth.
_SCORED = ("t_s", "mach", "mach_sigma", "alpha_deg", "alpha_sigma_deg", "beta_deg",
           "beta_sigma_deg")  # fmt: skip


def _replay(args: argparse.Namespace) -> int:
    import contextlib
    import dataclasses
    import json
    import time
    from pathlib import Path

    from cevkf.errors import EXIT_NOT_CONVERGED
    from cevkf.estimators.sequential import FilterDivergenceError
    from cevkf.outputs import output_file
    from cevkf.pipeline.inputs.ambient import shot_atmosphere
    from cevkf.pipeline.live.estimate_writer import EstimateWriter, format_for
    from cevkf.pipeline.live.realtime import RealtimeEstimator
    from cevkf.pipeline.live.replay_job import replay, warm_up
    from cevkf.pipeline.models.priors import radar_fix_sigma
    from cevkf.pipeline.quality.consistency import row_truth_scores, truth_notes
    from cevkf.pipeline.quality.radar_check import radar_notes, row_radar_agreement
    from cevkf.progress import progress
    from cevkf.shot.checks import check_shot
    from cevkf.shot.io import read_shot

    _check_outputs(args)  # before any work
    shot = read_shot(args.shot)
    for note in check_shot(shot):
        print(f"{NAME}: warning: {note}", file=sys.stderr)
    speed = None if args.asap else args.speed
    opts = realtime_options(args, speed=speed)
    t0 = time.perf_counter()
    t_warm, cost = warm_up(shot, opts, args.imu_warmup)
    opts = dataclasses.replace(opts, cost_per_epoch_s=cost)
    fmt = format_for(args.output, args.format)
    holder: list[RealtimeEstimator] = []
    flag, restore = _stop_flag()
    code = 0
    with contextlib.ExitStack() as stack:
        fh = (
            sys.stdout
            if args.output == "-"
            else stack.enter_context(Path(args.output).open("w", encoding="utf-8"))
        )
        writer: EstimateWriter | None = None
        # The flight columns of every row, against the truth and the radar.
        scored: list[dict[str, Any]] = []

        def emit(row: dict[str, Any]) -> None:
            nonlocal writer
            if writer is None:
                writer = EstimateWriter(fh, fmt, holder[0].columns())
            writer.write(row)
            if shot.truth is not None or shot.radar is not None:
                scored.append({k: row.get(k) for k in _SCORED})

        try:
            with progress(f"replay ({args.filter})", total=None, quiet=args.quiet) as task:
                rep = replay(
                    shot,
                    opts,
                    emit=emit,
                    imu_warmup=args.imu_warmup,
                    tick_s=args.tick_ms / 1e3,
                    on_estimator=holder.append,
                    should_stop=lambda: bool(flag),
                    progress=task,
                )
        except FilterDivergenceError as exc:
            print(f"{NAME}: error: {exc}; the estimates written so far are kept", file=sys.stderr)
            code = EXIT_NOT_CONVERGED
            est = holder[0]
            rep = est.report(time.perf_counter() - t0, 0.0)
        finally:
            restore()
    rep["warm_up_s"] = t_warm
    rep["interrupted"] = bool(flag)
    agree = row_radar_agreement(scored, shot, shot_atmosphere(shot),
                                radar_fix_sigma(opts.prior_doc))  # fmt: skip
    if agree is not None:
        # The causal filter's Mach against the radar's (cevkf.pipeline.quality.radar_check).
        rep["radar_mach"] = agree.as_dict()
        rep["warnings"] = [*rep.get("warnings", []), *radar_notes(agree, "causal filter")]
    truth = row_truth_scores(scored, shot)
    if truth is not None:
        # Where the shot carries its truth (simulated shots): is the filter honest?
        rep["truth"] = truth
        rep["warnings"] = [*rep.get("warnings", []), *truth_notes({"causal filter": truth})]
    print_report(rep, NAME)
    if args.report is not None:
        with output_file(args.report, force=args.force) as out:
            out.path.write_text(json.dumps(rep, indent=2) + "\n")
    if flag:
        import signal

        print(f"{NAME}: interrupted; the estimates written so far are kept", file=sys.stderr)
        return 130 if flag[0] == signal.SIGINT else 143
    return code


def _send(args: argparse.Namespace) -> int:
    import numpy as np

    from cevkf.errors import UsageError
    from cevkf.pipeline.live.live_job import sender_tables
    from cevkf.shot.io import read_shot
    from cevkf.telemetry.faults import FaultInjector
    from cevkf.telemetry.sender import schedule, send_paced, telemetry_document
    from cevkf.telemetry.udp import UdpSender, parse_udp_url

    if args.asap:
        raise UsageError("--send needs a pace: give --speed X (--asap would flood the receiver)")
    if args.output != "-" or args.report is not None:
        raise UsageError("--send does not estimate: -o and --report do not apply")
    try:
        host, port = parse_udp_url(args.send)
    except ValueError as exc:
        raise UsageError(f"--send: {exc}") from None
    shot = read_shot(args.shot)
    doc, tables = sender_tables(args.shot, shot)
    document = telemetry_document(doc, tables)
    faults = {k: getattr(args, k) for k in ("loss", "truncate", "corrupt", "duplicate", "reorder")}
    if sum(faults.values()) > 1.0:
        raise UsageError(
            "--loss, --truncate, --corrupt, --duplicate and --reorder add up to more than 1"
        )
    injector = None
    if any(faults.values()) or args.garbage:
        injector = FaultInjector(np.random.default_rng(args.seed), garbage=args.garbage, **faults)
    session = int(np.random.default_rng().integers(1, 2**32 - 1))
    try:
        plan = list(
            schedule(
                tables,
                document,
                session=session,
                max_datagram=args.packet_bytes,
                packet_s=args.packet_ms / 1e3,
            )
        )
    except ValueError as exc:
        raise UsageError(f"--packet-bytes {args.packet_bytes}: {exc}") from None
    tx = UdpSender(host, port)
    flag, restore = _stop_flag()
    try:
        stats = send_paced(
            iter(plan), tx, speed=args.speed, injector=injector, should_stop=lambda: bool(flag)
        )
    finally:
        restore()
        tx.close()
    if not args.quiet:
        print(
            f"{NAME}: sent {stats.packets} packets ({stats.datagrams} datagrams, {stats.bytes} "
            f"bytes) to {args.send} over {stats.wall_s:.3f} s for {stats.data_s:.3f} s of shot "
            f"({stats.data_s / stats.wall_s if stats.wall_s else 0:.2f}x real time; latest "
            f"{1e3 * stats.max_late_s:.1f} ms behind schedule)",
            file=sys.stderr,
        )
        if injector is not None:
            c = injector.counts
            print(
                f"{NAME}: faults injected: {c.lost} lost, {c.truncated} truncated, "
                f"{c.corrupted} corrupted, {c.duplicated} duplicated, {c.reordered} reordered, "
                f"{c.garbage} garbage",
                file=sys.stderr,
            )
    if flag:
        import signal

        print(f"{NAME}: interrupted", file=sys.stderr)
        return 130 if flag[0] == signal.SIGINT else 143
    return 0
