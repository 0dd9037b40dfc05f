#!/usr/bin/env python3
"""Speed of ``cevkf replay``: as fast as possible, in real time, and the start of the command.

    python tools/bench_replay.py [--shot DIR] [--duration S] [--repeat 3]
                                 [--steps 1,2,4,8,16,32,64] [--filterpy-epochs 200]
                                 [--no-paced] [--no-startup] [-q]

On a full-rate 9-tap shot with IMU (simulated into a temporary directory
unless ``--shot`` names one: the default shot of ``cevkf simulate``, 0.5 s
of record from 0.2 s after muzzle exit at 11.5 kHz, FADS pressures):

1. **As fast as possible** (what ``cevkf replay --asap`` does, in this process,
   estimates formatted as JSON lines into ``os.devnull``): pressure samples
   per second and multiple of real time, for the EKF and the UKF at every
   frame step of ``--steps`` (the degraded mode: one epoch per M frames),
   medians of ``--repeat`` runs (and the best of them, ``best x``: on a shared
   machine the least disturbed run); the same after the start (``after
   start``: the loop's time less the model's building and the first epoch's
   fit, a one-off of a few ms that a short shot makes a large share of the
   whole); the filter's share alone (its wall time per
   processed epoch, the start included); the start (first ready frame to first
   estimate: the model, the first fit); and in the same
   run the same filter through the filterpy engine. The filterpy engine is
   not a Stepper: it is run by ``run_filter(..., engine="filterpy")`` over the
   first ``--filterpy-epochs`` epochs of the shot's stream (at the step's
   epochs) and its time scaled to the whole shot.
2. **Paced at 1x** (``cevkf replay --speed 1`` as a command, its JSON report):
   the EKF and the UKF with the automatic degraded mode, and the EKF with
   every frame (``--frame-step 1``): whether it kept up, the longest an epoch
   waited, the age of the estimates, the frame steps it used.
3. **Start-up**: ``cevkf replay --asap`` as a new process with an empty
   numba cache (the first start compiles the kernels) and again (the second
   start loads them): time to the first estimate line and to the end.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from _shots import simulate
from cevkf.estimators.batch import EstimationWarning, Prior
from cevkf.estimators.sequential import run_filter
from cevkf.estimators.stream import SampleStream
from cevkf.pipeline.live.estimate_writer import EstimateWriter
from cevkf.pipeline.live.realtime import RealtimeEstimator, RealtimeOptions
from cevkf.pipeline.live.replay_job import replay, warm_up
from cevkf.progress import track
from cevkf.shot.io import read_shot


def _asap(shot: Any, method: str, step: int) -> tuple[dict[str, Any], RealtimeEstimator]:
    opts = RealtimeOptions(method=method, frame_step=step)
    held: list[RealtimeEstimator] = []
    with Path(os.devnull).open("w") as sink:
        writer: list[EstimateWriter] = []

        def emit(row: dict[str, Any]) -> None:
            if not writer:
                writer.append(EstimateWriter(sink, "jsonl", held[0].columns()))
            writer[0].write(row)

        rep = replay(shot, opts, emit=emit, on_estimator=held.append)
    return rep, held[0]


def _filterpy(est: RealtimeEstimator, epochs: int) -> tuple[float, int]:
    """filterpy over the first ``epochs`` processed epochs: seconds per pressure sample."""
    cs = est.stream
    assert est.model is not None and cs.imu is not None
    idx = np.flatnonzero(cs.frames(0, cs.n_frames) % est.step == 0)[:epochs]
    first = cs.first.view
    sl = np.concatenate([np.arange(first[k], first[k + 1]) for k in idx])
    counts = np.diff(first)[idx]
    stream = SampleStream(
        cs.ep_t.view[idx],
        np.concatenate([[0], np.cumsum(counts)]),
        cs.p_inf.view[idx],
        cs.sound.view[idx],
        cs.s_t.view[sl],
        cs.s_tap.view[sl],
        cs.s_p.view[sl],
        cs.s_ok.view[sl],
        cs.imu.inputs(),
    )
    kk = idx.size
    x_mean = np.column_stack([cs.mach_radar.view[idx], np.zeros((kk, 2))])
    x_sigma = np.column_stack([cs.mach_radar_sigma.view[idx], np.full((kk, 2), np.inf)])
    prior = Prior(x_mean, x_sigma, est.g_mean, est.g_sigma)
    # Untimed first: the kernels the filterpy engine calls load on their first call.
    head = min(kk, 8)
    h_stream = SampleStream(
        stream.epoch_t_s[:head],
        stream.first[: head + 1],
        stream.p_inf_pa[:head],
        stream.sound_speed_m_s[:head],
        stream.t_s[: stream.first[head]],
        stream.tap[: stream.first[head]],
        stream.p_pa[: stream.first[head]],
        stream.ok[: stream.first[head]],
        stream.imu,
    )
    h_prior = Prior(x_mean[:head], x_sigma[:head], est.g_mean, est.g_sigma)
    run_filter(est.model, h_stream, h_prior, method=est.opt.method, engine="filterpy")
    t0 = time.perf_counter()
    run_filter(est.model, stream, prior, method=est.opt.method, engine="filterpy")
    return (time.perf_counter() - t0) / stream.n_samples, stream.n_samples


def _cli(args: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cevkf", *args], capture_output=True, text=True, env=env
    )


def _paced(shot_dir: Path, work: Path, label: str, extra: list[str]) -> dict[str, Any]:
    rep = work / f"paced-{label}.json"
    out = _cli(
        [
            "replay",
            str(shot_dir),
            "--speed",
            "1",
            "-o",
            str(work / f"{label}.jsonl"),
            "--report",
            str(rep),
            "--force",
            "-q",
            *extra,
        ]
    )
    if out.returncode != 0:
        raise SystemExit(f"cevkf replay {label} failed: {out.stderr}")
    result: dict[str, Any] = json.loads(rep.read_text())
    return result


def _startup(shot_dir: Path, cache: Path) -> tuple[float, float]:
    """A new ``cevkf replay --asap`` process: seconds to its first estimate line and to its end."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "CEVKF_NO_PROGRESS": "1"}
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "cevkf", "replay", str(shot_dir), "--asap", "-o", "-", "-q"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stdout is not None
    proc.stdout.readline()
    first = time.perf_counter() - t0
    _, err = proc.communicate()
    total = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"cevkf replay failed: {err}")
    return first, total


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
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--steps", default="1,2,4,8,16,32,64", help="frame steps to time")
    ap.add_argument("--filterpy-epochs", type=int, default=200)
    ap.add_argument("--no-paced", action="store_true", help="skip the real-time runs")
    ap.add_argument("--no-startup", action="store_true", help="skip the start-up times")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", EstimationWarning)
    steps = [int(s) for s in args.steps.split(",")]
    with tempfile.TemporaryDirectory(prefix="cevkf-bench-replay-") as tmp:
        work = Path(tmp)
        shot_dir = Path(args.shot) if args.shot else simulate(work, args.duration)
        shot = read_shot(shot_dir)
        lo, hi = shot.time_span_s
        taps = shot.channels[shot.meta.layout.tap_ids[0]]
        print(
            f"shot {shot.meta.shot_id}: {hi - lo:.3f} s, {taps.t_s.shape[0]} frames, "
            f"{shot.meta.layout.n_taps} taps with IMU; {os.cpu_count()} cores, load average "
            f"{os.getloadavg()[0]:.2f} at the start"
        )

        print(
            "\n1. As fast as possible (cevkf replay --asap; medians of "
            f"{args.repeat} runs; filterpy: run_filter on the first {args.filterpy_epochs} "
            "epochs, scaled)"
        )
        print(
            f"{'filter':<8}{'step':>5}{'engine':>10}{'samples/s':>12}{'x real time':>13}"
            f"{'after start':>13}{'x (CPU time)':>14}{'filter alone x':>16}{'us/epoch':>10}"
            f"{'start ms':>10}{'best x':>8}"
        )
        jobs = [(m, s) for m in ("ekf", "ukf") for s in steps]
        for method, step in track(jobs, "replay --asap", quiet=args.quiet):
            warm_up(shot, RealtimeOptions(method=method, frame_step=step))
            reps = []
            est = None
            for _ in range(args.repeat):
                rep, est = _asap(shot, method, step)
                reps.append(rep)
            assert est is not None
            sps = statistics.median(r["samples_per_s"] for r in reps)
            rt = statistics.median(r["real_time_multiple"] for r in reps)
            rt_steady = statistics.median(r["real_time_multiple_after_start"] for r in reps)
            ft = statistics.median(r["filter_real_time_multiple"] for r in reps)
            ct = statistics.median(r["cpu_real_time_multiple"] for r in reps)
            per_epoch = statistics.median(r["filter_busy_s"] / r["epochs_processed"] for r in reps)
            start = statistics.median(r["startup"]["first_estimate_ms"] for r in reps)
            best = max(r["real_time_multiple"] for r in reps)
            print(
                f"{method:<8}{step:>5}{'compiled':>10}{sps:>12.0f}{rt:>13.2f}{rt_steady:>13.2f}"
                f"{ct:>14.2f}"
                f"{ft:>16.2f}{1e6 * per_epoch:>10.1f}{start:>10.1f}{best:>8.2f}"
            )
            per_sample, _ = _filterpy(est, args.filterpy_epochs)
            rep = reps[0]
            used = rep["pressure_samples"] - rep["samples_skipped"]
            wall = per_sample * used
            print(
                f"{'':<8}{'':>5}{'filterpy':>10}{rep['pressure_samples'] / wall:>12.0f}"
                f"{rep['data_s'] / wall:>13.3f}{'':>13}{'':>14}{'':>16}"
                f"{1e6 * wall / rep['epochs_processed']:>10.1f}"
            )

        if not args.no_paced:
            print("\n2. Paced at 1x (cevkf replay --speed 1, its --report)")
            print(
                f"{'run':<26}{'kept up':>8}{'max lag ms':>11}{'age p50':>9}{'age p99':>9}"
                f"{'skipped %':>10}  frame steps (frames at each)"
            )
            runs = [
                ("ekf, automatic step", ["--filter", "ekf"]),
                ("ekf, every frame", ["--filter", "ekf", "--frame-step", "1"]),
                ("ukf, automatic step", ["--filter", "ukf"]),
                ("ukf, every frame", ["--filter", "ukf", "--frame-step", "1"]),
            ]
            for label, extra in track(runs, "replay --speed 1", quiet=args.quiet):
                rep = _paced(shot_dir, work, label.replace(" ", "").replace(",", "-"), extra)
                skipped = 100.0 * rep["samples_skipped"] / rep["pressure_samples"]
                age = rep["age_ms"] or {}
                print(
                    f"{label:<26}{'yes' if rep['kept_up'] else 'NO':>8}"
                    f"{rep['max_lag_ms']:>11.1f}{age.get('p50') or 0:>9.1f}"
                    f"{age.get('p99') or 0:>9.1f}{skipped:>10.1f}  "
                    f"{rep['frames_by_step']}"
                )

        if not args.no_startup:
            print("\n3. Start-up of cevkf replay --asap (a new process each time)")
            print(f"{'start':<34}{'first estimate s':>18}{'whole run s':>13}")
            cache = work / "numba-cache"
            cache.mkdir()
            for label in ("first (empty numba cache)", "second (cache filled)", "third"):
                first, total = _startup(shot_dir, cache)
                print(f"{label:<34}{first:>18.2f}{total:>13.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
