"""``cevkf live``: receive telemetry packets over UDP, estimate live, record what was received."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from cevkf.cli._args import add_output, add_quiet, positive_float
from cevkf.cli._args import subparser as _subparser
from cevkf.cli.replay_cmd import add_realtime_options

NAME = "cevkf live"
DEFAULT_LISTEN = "udp://127.0.0.1:47474"
RESULT_MARKER = "summary.json"


def register(sub: Any) -> None:
    """Add the ``live`` sub-command."""
    p = _subparser(
        sub,
        "live",
        help="receive telemetry packets (cevkf replay --send) and estimate live",
        description="Listen for telemetry packets (docs/telemetry.md), rebuild the shot from "
        "its metadata packets and row packets (surviving loss, reordering, duplicates, "
        "truncated and garbage datagrams, each counted), run the causal filter as the epochs "
        "complete and stream the estimates as 'cevkf replay' does. Stops at the end-of-shot "
        "packet, on SIGINT/SIGTERM or after --idle-timeout, and then writes OUT: shot/ (what "
        "was received, a shot 'cevkf show' and 'cevkf smooth' read), estimates.csv (every "
        "estimate streamed) and summary.json (counts, latency, whether it kept up); an error "
        "of the filter stops the estimation, not the recording. Every packet is journaled on "
        "disk as it arrives: after a kill, --recover JOURNAL makes OUT from it. "
        "docs/replay.md.",
    )
    p.add_argument(
        "--listen",
        default=DEFAULT_LISTEN,
        metavar="udp://HOST:PORT",
        help="address to listen on; loopback unless another address is given (port "
        "0: any free port, printed)",
    )
    add_output(
        p,
        what="result directory",
        help_extra="; a directory is replaced only if it holds a previous summary.json",
    )
    p.add_argument(
        "--estimates",
        default="-",
        metavar="FILE|-",
        help="where the estimates stream goes while receiving: a new file "
        "(.jsonl/.ndjson/.json or .csv) or - for standard output",
    )
    add_realtime_options(p, paced_default="1, halved and doubled to keep up")
    p.add_argument(
        "--reorder-ms",
        type=positive_float,
        default=5.0,
        metavar="MS",
        help="how long a gap in a table's rows is waited for (shot time, and wall "
        "time x 4) before the rows after it are used without it",
    )
    p.add_argument(
        "--idle-timeout",
        type=positive_float,
        metavar="S",
        help="stop when no packet came for S seconds once packets have come (default: wait "
        "for the end packet or a signal)",
    )
    p.add_argument(
        "--first-packet-timeout",
        type=positive_float,
        metavar="S",
        help="stop when no packet at all came in the first S seconds after the receiver is "
        "ready (default: wait for the shot however long, until a signal)",
    )
    p.add_argument(
        "--journal",
        metavar="FILE",
        help="where every packet is journaled as it arrives, for --recover after a kill "
        "(default: OUT.journal; removed once OUT is written)",
    )
    p.add_argument(
        "--recover",
        metavar="JOURNAL",
        help="do not listen: make OUT from the journal a killed reception left (its shot "
        "and counts; the estimates streamed are in --estimates' file) (default: listen)",
    )
    add_quiet(p)
    p.set_defaults(func=run, parser=p)


def run(args: argparse.Namespace) -> int:
    """Warm up, listen, receive and estimate until stopped, write OUT (or recover OUT)."""
    if args.recover is not None:
        return _recover(args)
    return _receive(args)


def _journal_path(args: argparse.Namespace) -> str:
    return args.journal or str(args.output).rstrip("/\\") + ".journal"


def _receive(args: argparse.Namespace) -> int:
    import contextlib
    import time
    from pathlib import Path

    from cevkf.cli.replay_cmd import _stop_flag, realtime_options
    from cevkf.errors import EXIT_BAD_INPUT, OutputError, UsageError
    from cevkf.outputs import check_output, output_directory
    from cevkf.pipeline.live.estimate_writer import EstimateWriter, format_for
    from cevkf.pipeline.live.live_job import LiveOptions, LiveSession, document_validator
    from cevkf.pipeline.live.replay_job import warm_up
    from cevkf.progress import progress
    from cevkf.resources import data_path
    from cevkf.shot.io import read_shot
    from cevkf.telemetry.journal import JournalWriter
    from cevkf.telemetry.receiver import TelemetryReceiver
    from cevkf.telemetry.udp import EarlyBuffer, is_loopback, open_listener, parse_udp_url

    try:
        host, port = parse_udp_url(args.listen, listen=True)
    except ValueError as exc:
        raise UsageError(f"--listen: {exc}") from None
    database = None if args.database == "default" else args.database
    inputs = [p for p in (args.prior, database) if p is not None]
    rules = {
        "force": args.force,
        "inputs": inputs,
        "marker": RESULT_MARKER,
        "what": "live result set",
    }
    check_output(args.output, **rules)  # before any work
    if args.estimates != "-":
        check_output(
            args.estimates, directory=False, force=args.force, inputs=inputs, what="estimate stream"
        )
    journal_path = Path(_journal_path(args))
    if journal_path.exists() and not args.force:
        raise OutputError(
            "a journal of an earlier reception is there: make it a shot with "
            f"'cevkf live --recover {journal_path} -o DIR', or give --force to replace it",
            path=journal_path,
        )
    check_output(journal_path, directory=False, force=args.force, inputs=inputs, what="journal")
    try:
        fmt = format_for(args.estimates, args.format)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    opts = realtime_options(args, speed=1.0)
    opts.restart_on_divergence = True
    # Listen first: packets sent while the filter compiles (tens of seconds on a cold cache)
    # are kept by a thread draining the socket, not lost, and journaled.
    sock = open_listener(host, port)
    bound = sock.getsockname()
    shown = f"[{bound[0]}]" if ":" in bound[0] else bound[0]
    label = f"udp://{shown}:{bound[1]}"
    try:
        journal = JournalWriter(journal_path, label)
    except OSError as exc:
        sock.close()
        raise OutputError(f"cannot write the journal: {exc.strerror}", path=journal_path) from None
    early = EarlyBuffer(sock, journal=journal.record)
    if not args.quiet:
        where = "" if is_loopback(host) else " (not loopback: reachable from the network)"
        print(f"{NAME}: listening on {label}{where}", file=sys.stderr, flush=True)
    # Load the compiled code (on the bundled sample shot); its cost per epoch chooses the
    # first frame step of the automatic degraded mode.
    try:
        t_warm, opts.cost_per_epoch_s = warm_up(
            read_shot(data_path("sample_shot")), opts, args.imu_warmup
        )
    finally:
        kept = early.stop()
        journal.tick()
    if not args.quiet:
        print(f"{NAME}: ready after {t_warm:.1f} s ({len(kept)} datagrams kept meanwhile"
              + (f", {early.dropped} dropped beyond {early.max_bytes >> 20} MB" if early.dropped
                 else "") + ")", file=sys.stderr, flush=True)  # fmt: skip
    window = args.reorder_ms / 1e3
    rx = TelemetryReceiver(sock, window_s=window, window_wall_s=4 * window,
                           validate=document_validator(label))  # fmt: skip
    rx.journal = journal.record
    for data, t_arrival in kept:
        rx.handle(data, t_arrival)
    lopts = LiveOptions(
        realtime=opts,
        imu_warmup=args.imu_warmup,
        tick_s=args.tick_ms / 1e3,
        idle_timeout_s=args.idle_timeout,
        first_packet_timeout_s=args.first_packet_timeout,
    )
    flag, restore = _stop_flag()
    failure: Exception | None = None
    with contextlib.ExitStack() as stack:
        fh = (
            sys.stdout
            if args.estimates == "-"
            else stack.enter_context(Path(args.estimates).open("w", encoding="utf-8"))
        )
        writer: EstimateWriter | None = None
        session: LiveSession | None = None

        def emit(row: dict[str, Any]) -> None:
            nonlocal writer
            if writer is None:
                assert session is not None and session.est is not None
                writer = EstimateWriter(fh, fmt, session.est.columns())
            writer.write(row)

        session = LiveSession(rx, lopts, emit=emit, label=label)
        try:
            with progress("receiving", total=None, quiet=args.quiet) as task:
                shown = [0.0]

                def should_stop() -> bool:
                    journal.tick()
                    now = time.perf_counter()
                    if now - shown[0] > 0.5:
                        shown[0] = now
                        step = session.est.step if session.est is not None else 1
                        task.update(
                            description=f"receiving: {rx.counts.datagrams} datagrams, "
                            f"frame step {step}"
                        )
                    return bool(flag)

                session.run(should_stop)
            session.finish()
            failure = session.failure  # the estimation's: the reception went on
        except Exception as exc:  # a fault of the receiver: what was received is written first
            failure = exc
            session.stop_reason = f"error: {type(exc).__name__}: {exc}"
            rx.finish()
        finally:
            restore()
            sock.close()
            journal.close()
    if rx.shot_doc is None:
        refused = (
            f"; {rx.counts.rejected_documents} document(s) refused: "
            + "; ".join(rx.counts.rejections)
            if rx.counts.rejected_documents
            else ""
        )
        print(
            f"{NAME}: error: {label}: no usable metadata received ({rx.counts.datagrams} "
            f"datagrams{refused}): nothing to estimate or record",
            file=sys.stderr,
        )
        journal_path.unlink(missing_ok=True)
        if failure is not None:
            raise failure
        return EXIT_BAD_INPUT
    with output_directory(args.output, **rules) as out:
        summary = session.write(
            out.path,
            {
                "listen": label,
                "warm_up_s": t_warm,
                "datagrams_kept_during_warm_up": len(kept),
                "datagrams_dropped_during_warm_up": early.dropped,
                "journal": journal.summary(),
            },
        )
    # OUT holds everything the journal does now.
    journal_path.unlink(missing_ok=True)
    _print_summary(summary, args.output, paced=True)
    if failure is not None:
        print(f"{NAME}: what was received is in {args.output}; the estimation failed:",
              file=sys.stderr)  # fmt: skip
        raise failure
    return 0


def _recover(args: argparse.Namespace) -> int:
    """``--recover JOURNAL``: the shot and counts a killed reception's journal holds."""
    from pathlib import Path

    from cevkf.errors import EXIT_BAD_INPUT, InputError
    from cevkf.outputs import check_output, output_directory
    from cevkf.pipeline.live.live_job import recovered_session
    from cevkf.telemetry.journal import JournalError, read_journal

    journal_path = Path(args.recover)
    rules = {
        "force": args.force,
        "inputs": [journal_path],
        "marker": RESULT_MARKER,
        "what": "live result set",
    }
    check_output(args.output, **rules)
    try:
        contents = read_journal(journal_path)
    except OSError as exc:
        raise InputError(f"cannot read the journal: {exc.strerror}", path=journal_path) from None
    except JournalError as exc:
        raise InputError(str(exc), path=journal_path) from None
    session = recovered_session(contents, str(journal_path), window_s=args.reorder_ms / 1e3)
    rx = session.rx
    if rx.shot_doc is None:
        print(
            f"{NAME}: error: {journal_path}: no usable metadata in the journal "
            f"({len(contents.datagrams)} datagrams): nothing to record",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    extra = {
        "listen": contents.header.get("listen"),
        "recovered_from": str(journal_path),
        "journal_started_utc": contents.header.get("started_utc"),
        "journal_torn_bytes": contents.torn_bytes,
    }
    with output_directory(args.output, **rules) as out:
        summary = session.write(out.path, extra)
    _print_summary(summary, args.output, paced=False)
    if contents.torn_bytes:
        print(
            f"{NAME}: note: the journal's last {contents.torn_bytes} bytes were a record cut "
            "short (the process was killed while writing it): left out",
            file=sys.stderr,
        )
    return 0


def _print_summary(summary: dict[str, Any], output: str, *, paced: bool) -> None:
    from cevkf.cli.replay_cmd import print_report

    rec = summary["reception"]
    print(
        f"{NAME}: stopped ({summary['stopped_by']}): {rec['datagrams']} datagrams: "
        f"{rec['in_order']} in order, {rec['reordered']} reordered, {rec['duplicate']} "
        f"duplicate, {rec['garbage']} garbage, {rec['truncated']} truncated, {rec['corrupt']} "
        f"corrupt, {rec['foreign']} of another session; {rec['packets_lost']} of "
        f"{rec['packets_sent']} packets lost",
        file=sys.stderr,
    )
    for example in rec["examples"][:3]:
        print(f"{NAME}:   e.g. {example}", file=sys.stderr)
    for name, t in rec["tables"].items():
        print(
            f"{NAME}: table {name}: {t['rows_received']} rows received, {t['rows_missing']} "
            f"missing, {t['rows_late']} too late for the filter",
            file=sys.stderr,
        )
    if summary["estimation"] is not None:
        print_report(summary["estimation"], NAME, paced_by_sender=paced)
    for note in summary["notes"]:
        print(f"{NAME}: warning: {note}", file=sys.stderr)
    print(f"{NAME}: received shot, estimates and summary in {output}", file=sys.stderr)
