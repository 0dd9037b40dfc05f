"""``cevkf montecarlo`` as a user drives it: a tiny campaign killed mid-way and restarted.

The client is killed with SIGKILL after some runs have finished; the restarted
command must keep every run file written before the kill byte for byte (and
untouched: same mtime), must not execute those seeds again (the workers' own
execution trace, ``CEVKF_CAMPAIGN_TRACE``, independent of the client), and must
leave a table with every run exactly once per estimator. Then: a complete
campaign run again executes nothing; other settings are refused (exit 3); a
directory that is not a campaign is refused, ``--force`` or not.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest

from tests.helpers import cevkf_command, reap_group, run_cevkf

pytestmark = pytest.mark.slow

RUNS = 8
TINY = ["--duration", "0.05", "--rate", "1000", "--workers", "2", "-q"]


def _cmd(out: Path, *extra: str) -> list[str]:
    """The arguments of ``cevkf`` for a tiny campaign into ``out``."""
    return ["montecarlo", "--runs", str(RUNS), "-o", str(out), *TINY, *extra]


def _run(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    # The LocalCluster's processes, should any outlive the client, are reaped after it.
    return run_cevkf(*args, env=env, timeout=400, new_session=True)


def _trace_seeds(path: Path) -> list[int]:
    if not path.exists():
        return []
    return [int(line.split()[0]) for line in path.read_text().splitlines() if line.strip()]


def test_killed_campaign_restarts_without_losing_or_redoing_runs(tmp_path: Path) -> None:
    out = tmp_path / "campaign"
    trace = tmp_path / "trace.txt"
    env = {**os.environ, "CEVKF_CAMPAIGN_TRACE": str(trace), "CEVKF_NO_PROGRESS": "1"}
    proc = subprocess.Popen(cevkf_command(*_cmd(out)), env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    runs_dir = out / "runs"
    t_end = time.monotonic() + 300
    try:
        while time.monotonic() < t_end and proc.poll() is None:
            if runs_dir.is_dir() and len(list(runs_dir.glob("run-*.json"))) >= 2:
                break
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)  # the client only
        proc.wait()
    finally:
        reap_group(proc.pid, 20.0)  # then wait for (or clean up) its workers
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in runs_dir.glob("run-*.json")}
    assert 1 <= len(before) < RUNS, f"the kill came too late or too early: {len(before)} runs"
    seeds_before = _trace_seeds(trace)
    finished_seeds = {json.loads(b)["spec"]["seed"] for b, _ in before.values()}
    assert finished_seeds <= set(seeds_before)

    res = _run(_cmd(out), env)
    assert res.returncode == 0, res.stderr
    assert f"{len(before)} runs already finished, {RUNS - len(before)} run now" in res.stdout
    after = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in runs_dir.glob("run-*.json")}
    for name, (content, mtime) in before.items():
        assert after[name] == (content, mtime), f"{name} was rewritten"
    assert len(after) == RUNS
    new_seeds = _trace_seeds(trace)[len(seeds_before) :]
    assert finished_seeds.isdisjoint(new_seeds), "a finished run was executed again"
    assert sorted(new_seeds) == sorted(set(range(1, RUNS + 1)) - finished_seeds)
    assert not list(runs_dir.glob(".*.tmp")) and not list(out.glob(".*.tmp"))

    table = pd.read_csv(out / "results.csv")
    assert sorted(set(table["run"])) == list(range(RUNS))
    counts = table.groupby(["run", "estimator"]).size()
    assert (counts == 1).all() and counts.shape[0] == 3 * RUNS
    assert list(table["seed"]) == [r + 1 for r in table["run"]]
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 4
    sessions = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    last = [e for e in sessions if e["event"] == "session"][-1]
    assert sorted(last["pending"]) == sorted(set(range(RUNS)) - {s - 1 for s in finished_seeds})

    # Complete: the same command again executes nothing and rewrites no run.
    n_trace = len(_trace_seeds(trace))
    res = _run(_cmd(out), env)
    assert res.returncode == 0, res.stderr
    assert f"{RUNS} runs already finished, 0 run now" in res.stdout
    assert len(_trace_seeds(trace)) == n_trace
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in runs_dir.glob("run-*.json")} \
        == after  # fmt: skip

    # Other settings: refused before any work, naming the setting.
    res = _run([*_cmd(out), "--seed", "5"], env)
    assert res.returncode == 3
    assert "first_seed was 1" in res.stderr and "--force" in res.stderr
    res = _run([*_cmd(out)[:2], "3", *_cmd(out)[3:]], env)  # --runs 3 < RUNS
    assert res.returncode == 3 and "would drop" in res.stderr
    assert len(_trace_seeds(trace)) == n_trace


def test_a_directory_that_is_not_a_campaign_is_never_used(tmp_path: Path) -> None:
    d = tmp_path / "other"
    d.mkdir()
    (d / "keep.txt").write_text("mine")
    for extra in ([], ["--force"]):
        res = run_cevkf(*_cmd(d, *extra))
        assert res.returncode == 3, res.stderr
        assert "not a campaign" in res.stderr
    assert (d / "keep.txt").read_text() == "mine" and len(list(d.iterdir())) == 1


def test_usage_errors() -> None:
    for extra in (["--truths", "exact"], ["--vary", "mach=3:2"], ["--vary", "mass=1:2"],
                  ["--model-error-pct", "60"], ["--model-shapes", "5"]):  # fmt: skip
        res = run_cevkf(*_cmd(Path("unused"), *extra))
        assert res.returncode == 2, (extra, res.stderr)


def test_campaign_on_an_existing_scheduler(tmp_path: Path) -> None:
    from distributed import LocalCluster

    out = tmp_path / "campaign"
    trace = tmp_path / "trace.txt"
    env = {**os.environ, "CEVKF_CAMPAIGN_TRACE": str(trace), "CEVKF_NO_PROGRESS": "1"}
    os.environ["CEVKF_CAMPAIGN_TRACE"] = str(trace)  # the in-process workers read it
    try:
        # In-process worker threads reached over TCP, like a remote scheduler's.
        with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://",
                          dashboard_address=None) as cluster:  # fmt: skip
            res = run_cevkf("montecarlo", "--runs", "3", "-o", out, "--duration", "0.05",
                            "--rate", "1000", "--scheduler", cluster.scheduler_address,
                            "--estimators", "smoother", "-q", env=env)  # fmt: skip
    finally:
        del os.environ["CEVKF_CAMPAIGN_TRACE"]
    assert res.returncode == 0, res.stderr
    assert "3 run now on 1 workers" in res.stdout
    # The runs were executed by the scheduler's worker (this process), not by the client.
    assert {line.split()[1] for line in trace.read_text().splitlines()} == {str(os.getpid())}
    table = pd.read_csv(out / "results.csv")
    assert list(table["run"]) == [0, 1, 2] and set(table["estimator"]) == {"smoother"}


def test_a_campaign_of_random_departures_records_their_size(tmp_path: Path) -> None:
    """``--truths perturbed --model-error-pct``: every run flies a random departure of that
    size (recorded in its spec), the estimators carry the shape terms asked for."""
    import json

    out = tmp_path / "campaign"
    res = run_cevkf(*_cmd(out, "--truths", "perturbed", "--model-error-pct", "3",
                          "--model-shapes", "2", "--estimators", "smoother"))  # fmt: skip
    assert res.returncode == 0, res.stderr
    doc = json.loads((out / "campaign.json").read_text())
    assert doc["settings"]["model_shapes"] == 2
    assert doc["settings"]["base_config"]["pressure"]["model_error_pct_cp_max"] == 3.0
    table = pd.read_csv(out / "results.csv")
    assert set(table["truth"]) == {"perturbed"} and len(table) == RUNS
    assert "departure 3 % of Cp_max" in (out / "report.html").read_text()
