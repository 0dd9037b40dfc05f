#!/usr/bin/env python3
"""A shot over a faulty loopback link: what ``cevkf live`` counted, estimated and recorded.

    python tools/loopback_faults.py [--shot DIR] [--duration S] [--speed 1]
                                    [--loss 0.05] [--reorder 0.03] [--duplicate 0.02]
                                    [--truncate 0.01] [--corrupt 0.01] [--garbage 0.02]
                                    [--seed 4] [--frame-step 1] [-q]

``cevkf live`` listens on an ephemeral loopback port (its own process);
``cevkf replay --send`` (another process) sends the shot (simulated full-rate
9-tap with IMU unless ``--shot``) through the fault injector. Printed:

1. every kind of fault, as injected and as counted by the receiver;
2. rows of every table received, missing, too late for the filter;
3. the live estimates against ``cevkf replay --asap`` of the original shot
   (every frame): differences of Mach, alpha and beta in units of the live
   filter's sigma (``--frame-step 1`` by default for the receiver; ``auto``
   lets it degrade, and its sigma grows with the frames it skips);
4. the recorded shot read back: ``cevkf show`` and ``cevkf smooth`` exit codes,
   and the received rows against the sent ones, bit for bit;
5. the receiver's own figures: whether it kept up, latency.

``--scenarios all`` (or a comma-separated list) runs instead the crafted attacks of
``tools/_attacks.py`` — packets built by the tool from the documented format, slipped
in or changed by a proxy between the sender and ``cevkf live``: time columns running
backwards, non-finite samples, row numbers jumping, a flood of rows without metadata,
a document without taps, a foreign packet first, a document of 60 036 columns and 1e9
rows, forged end packets, sequence numbers wrapping. One line each: the receiver's
exit code and peak RSS, what stopped it, the heading that counts the attack, rows
received of those sent, and whether the recorded shot reads back and smooths.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from _shots import simulate
from cevkf.progress import progress

ENV = {**os.environ, "CEVKF_NO_PROGRESS": "1"}


def _cli(*args: str, timeout: float = 600.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cevkf", *args],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=timeout,
    )


def _live(
    out: Path, est: Path, frame_step: str, idle: str = "30", log: Path | None = None
) -> tuple[subprocess.Popen[str], int]:
    err: Any = subprocess.PIPE if log is None else log.open("w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "cevkf",
            "live",
            "--listen",
            "udp://127.0.0.1:0",
            "-o",
            str(out),
            "--estimates",
            str(est),
            "--rate",
            "0",
            "--frame-step",
            frame_step,
            "--idle-timeout",
            idle,
        ],
        stdout=subprocess.PIPE if log is None else subprocess.DEVNULL,
        stderr=err,
        text=True,
        env=ENV,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if log is not None:
            m = re.search(r"listening on udp://127\.0\.0\.1:(\d+)", log.read_text())
            if m:
                return proc, int(m.group(1))
            time.sleep(0.05)
        else:
            assert proc.stderr is not None
            ready, _, _ = select.select([proc.stderr], [], [], 1.0)
            if ready:
                line = proc.stderr.readline()
                m = re.search(r"listening on udp://127\.0\.0\.1:(\d+)", line)
                if m:
                    return proc, int(m.group(1))
        if log is None and proc.poll() is not None:
            break
    proc.kill()
    raise SystemExit("cevkf live did not start")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--shot", help="shot directory (default: simulate one)")
    ap.add_argument(
        "--duration",
        type=float,
        help="simulated record length (s) (default: cevkf simulate's, 0.5)",
    )
    ap.add_argument("--speed", default="1")
    faults = {
        "loss": "0.05",
        "reorder": "0.03",
        "duplicate": "0.02",
        "truncate": "0.01",
        "corrupt": "0.01",
        "garbage": "0.02",
    }
    for name, value in faults.items():
        ap.add_argument(f"--{name}", default=value)
    ap.add_argument("--seed", default="4")
    ap.add_argument("--frame-step", default="1", help="the receiver's (auto: degraded mode)")
    ap.add_argument(
        "--scenarios", help="crafted attacks instead: all, or names (tools/_attacks.py)"
    )
    ap.add_argument("-q", "--quiet", action="store_true")
    args = ap.parse_args(argv)
    if args.scenarios:
        return _attack(args)
    with tempfile.TemporaryDirectory(prefix="cevkf-loopback-") as tmp:
        work = Path(tmp)
        with progress("simulating", quiet=args.quiet):
            shot_dir = Path(args.shot) if args.shot else simulate(work, args.duration)
        out, est_path = work / "out", work / "live.jsonl"
        proc, port = _live(out, est_path, args.frame_step)
        fault_args = [a for k in faults for a in (f"--{k}", getattr(args, k))]
        with progress("sending", quiet=args.quiet):
            sent = _cli(
                "replay",
                str(shot_dir),
                "--send",
                f"udp://127.0.0.1:{port}",
                "--speed",
                args.speed,
                "--seed",
                args.seed,
                *fault_args,
            )
            live_out, live_err = proc.communicate(timeout=600)
        if sent.returncode != 0 or proc.returncode != 0:
            raise SystemExit(f"send: {sent.stderr}\nlive: {live_err}")
        m = re.search(
            r"faults injected: (\d+) lost, (\d+) truncated, (\d+) corrupted, (\d+) "
            r"duplicated, (\d+) reordered, (\d+) garbage",
            sent.stderr,
        )
        kinds = ("lost", "truncated", "corrupted", "duplicated", "reordered", "garbage")
        # No line when no fault was asked for.
        inj = dict(zip(kinds, map(int, m.groups()) if m else [0] * 6, strict=True))
        summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
        rec = summary["reception"]
        print(f"shot {shot_dir}: sent at {args.speed}x; {sent.stderr.splitlines()[0]}")
        print(f"\n1. Faults: injected / counted by cevkf live ({rec['datagrams']} datagrams)")
        print(f"{'fault':<22}{'injected':>10}{'counted':>10}{'equal':>7}")
        pairs = [
            ("garbage", inj["garbage"], rec["garbage"]),
            ("truncated", inj["truncated"], rec["truncated"]),
            ("corrupt", inj["corrupted"], rec["corrupt"]),
            ("duplicate", inj["duplicated"], rec["duplicate"]),
            ("reordered", inj["reordered"], rec["reordered"]),
            (
                "lost (+trunc.+corr.)",
                inj["lost"] + inj["truncated"] + inj["corrupted"],
                rec["packets_lost"],
            ),
        ]
        for name, a, b in pairs:
            print(f"{name:<22}{a:>10}{b:>10}{'yes' if a == b else 'NO':>7}")
        print(f"{'of packets sent':<22}{'':>10}{rec['packets_sent']:>10}")

        print("\n2. Rows")
        print(f"{'table':<12}{'sent':>8}{'received':>10}{'missing':>9}{'late':>6}")
        for name, t in rec["tables"].items():
            print(
                f"{name:<12}{t['rows_sent']:>8}{t['rows_received']:>10}{t['rows_missing']:>9}"
                f"{t['rows_late']:>6}"
            )

        print("\n3. Live estimates against the file replay (|difference| / filter sigma)")
        ref_path = work / "file.csv"
        step = [] if args.frame_step == "auto" else ["--frame-step", args.frame_step]
        res = _cli("replay", str(shot_dir), "--asap", "--rate", "0", "-o", str(ref_path), *step)
        if res.returncode != 0:
            raise SystemExit(res.stderr)
        ref = pd.read_csv(ref_path)
        live = pd.read_json(est_path, lines=True)
        both = ref.merge(live, on="frame", suffixes=("_f", "_l"))
        print(
            f"frames: file replay {len(ref)}, live {len(live)}, common {len(both)}; sigma: the "
            "live filter's (the larger one when it skipped frames)"
        )
        print(f"{'quantity':<10}{'median':>9}{'p99':>9}{'max':>9}{'within 1 sigma':>16}")
        for q, s in (
            ("mach", "mach_sigma"),
            ("alpha_deg", "alpha_sigma_deg"),
            ("beta_deg", "beta_sigma_deg"),
        ):
            z = np.abs(both[f"{q}_l"] - both[f"{q}_f"]) / both[f"{s}_l"]
            print(
                f"{q:<10}{np.median(z):>9.3f}{np.percentile(z, 99):>9.3f}{z.max():>9.3f}"
                f"{100 * np.mean(z <= 1):>15.1f}%"
            )

        print("\n4. The recorded shot")
        show = _cli("show", str(out / "shot"), "--no-figure")
        smooth = _cli("smooth", str(out / "shot"), "-o", str(work / "smooth"), "-q")
        print(f"cevkf show: exit {show.returncode}; cevkf smooth: exit {smooth.returncode}")
        meta = json.loads((out / "shot" / "shot.json").read_text())
        same = True
        orig_meta = json.loads((shot_dir / "shot.json").read_text())
        for name, fname in meta["tables"].items():
            got = pd.read_csv(out / "shot" / fname)
            src = shot_dir / orig_meta["tables"][name]
            want = pd.read_parquet(src) if src.suffix == ".parquet" else pd.read_csv(src)
            key = got.columns[0]
            idx = np.searchsorted(want[key].to_numpy(), got[key].to_numpy())
            same &= bool(np.array_equal(want.to_numpy()[idx], got.to_numpy()))
        print(f"received rows equal the sent ones bit for bit: {'yes' if same else 'NO'}")

        e = summary["estimation"]
        print("\n5. The receiver")
        print(
            f"{'kept up':<28}{'yes' if e['kept_up'] else 'NO'} (longest wait "
            f"{e['max_lag_ms']:.1f} ms; frame steps {e['frames_by_step']})"
        )
        lat, age = e["latency_ms"], e["age_ms"] or {}
        if lat.get("p50") is not None:
            print(
                f"{'latency ready -> estimate':<28}p50 {lat['p50']:.2f} ms, p99 "
                f"{lat['p99']:.2f} ms, max {lat['max']:.2f} ms"
            )
        if age.get("p50") is not None:
            print(
                f"{'age sample -> estimate':<28}p50 {age['p50']:.2f} ms, p99 {age['p99']:.2f} "
                f"ms, max {age['max']:.2f} ms"
            )
        print(f"{'stopped by':<28}{summary['stopped_by']}")
        print(f"{'sender speed measured':<28}{e.get('sender_speed_measured')}")
        print(f"{'epochs processed':<28}{e['epochs_processed']} of {e['frames']} frames")
        su = e["startup"]
        print(
            f"{'start':<28}first estimate {su['first_estimate_ms']} ms after the first "
            f"epoch was ready, {su['epochs_before_the_first_estimate']} epochs before it"
        )
        del live_out
    return 0


def _attack(args: argparse.Namespace) -> int:
    """Every crafted attack against its own ``cevkf live``: one line each."""
    from _attacks import Proxy, scenarios

    table = scenarios()
    names = list(table) if args.scenarios == "all" else args.scenarios.split(",")
    unknown = [n for n in names if n not in table]
    if unknown:
        raise SystemExit(f"unknown scenarios {unknown}; known: {', '.join(table)}")
    with tempfile.TemporaryDirectory(prefix="cevkf-attacks-") as tmp:
        work = Path(tmp)
        with progress("simulating", quiet=args.quiet):
            shot_dir = Path(args.shot) if args.shot else simulate(work, args.duration)
        print(f"shot {shot_dir}; every attack on its own cevkf live (idle timeout 3 s)\n")
        head = (f"{'scenario':<15}{'exit':>5}{'RSS MB':>8}  {'stopped by':<20}{'counted':<34}"
                f"{'rows recv/sent':>16}{'show':>6}{'smooth':>7}")  # fmt: skip
        print(head)
        for name in names:
            make, what, heading = table[name]
            d = work / name
            d.mkdir()
            log = d / "live.log"
            proc, port = _live(d / "out", d / "est.jsonl", "auto", idle="3", log=log)
            proxy = Proxy(("127.0.0.1", port), make(), seed=int(args.seed))
            sent = _cli("replay", str(shot_dir), "--send", f"udp://127.0.0.1:{proxy.port}",
                        "--speed", args.speed)  # fmt: skip
            _, status, usage = os.wait4(proc.pid, 0)
            proc.returncode = os.waitstatus_to_exitcode(status)
            proxy.close()
            rss_mb = usage.ru_maxrss / 1024
            if not (d / "out" / "summary.json").exists():
                tail = log.read_text().strip().splitlines()[-1:]
                print(f"{name:<15}{proc.returncode:>5}{rss_mb:>8.0f}  nothing written: {tail}")
                continue
            summary = json.loads((d / "out" / "summary.json").read_text())
            rec = summary["reception"]
            tabs = rec["tables"]
            counted = _counted(heading, rec)
            recv = sum(t["rows_received"] for t in tabs.values())
            sent_rows = sum(t["rows_sent"] or 0 for t in tabs.values())
            show = _cli("show", str(d / "out" / "shot"), "--no-figure").returncode
            smooth = _cli("smooth", str(d / "out" / "shot"), "-o", str(d / "sm"), "-q").returncode
            print(f"{name:<15}{proc.returncode:>5}{rss_mb:>8.0f}  {summary['stopped_by']:<20}"
                  f"{counted:<34}{f'{recv}/{sent_rows}':>16}{show:>6}{smooth:>7}")  # fmt: skip
            del sent, what
        print("\n" + "\n".join(f"{n}: {table[n][1]}" for n in names))
    return 0


def _counted(heading: str, rec: dict[str, Any]) -> str:
    """The reception's figure for an attack's heading."""
    tabs = rec["tables"]
    if heading in ("rows_left_out", "samples_not_finite", "rows_implausible"):
        key = "rows_left_out_of_record" if heading == "rows_left_out" else heading
        return f"{heading} {sum(t.get(key, 0) for t in tabs.values())}"
    if heading == "dropped+foreign":
        return f"dropped {rec['dropped']}, foreign {rec['foreign']}"
    if heading == "packets_lost = 0":  # the numbers below the first were never sent
        below = (1 << 32) - 700
        return f"lost after the first {rec['packets_lost'] - below}"
    return f"{heading} {rec[heading]}"


if __name__ == "__main__":
    sys.exit(main())
