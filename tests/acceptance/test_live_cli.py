"""Live reception over loopback UDP with a faulty link (issue 10, acceptance).

``cevkf live`` listens on an ephemeral loopback port; ``cevkf replay --send``
sends the sample shot with 5 % loss plus reordering, duplicates, truncated,
corrupted and garbage datagrams. Every fault is counted, the live estimates
agree with a file replay within the filter's sigma, and the recorded shot
reads back with ``cevkf show`` and ``cevkf smooth``. Every process has a
timeout, so a failure cannot hang the suite.
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import time
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.helpers import cevkf_command, run_cevkf
from tests.white_shot import white_sample_shot

pytestmark = pytest.mark.slow
WARN_ENV = {"PYTHONWARNINGS": "error::RuntimeWarning", "CEVKF_NO_PROGRESS": "1"}
ENV = {**os.environ, **WARN_ENV}
FAULTS = [
    "--loss",
    "0.05",
    "--reorder",
    "0.03",
    "--duplicate",
    "0.02",
    "--truncate",
    "0.01",
    "--corrupt",
    "0.01",
    "--garbage",
    "0.02",
    "--seed",
    "4",
]


# Bounds against a hang, not deadlines: on a fresh machine with a cold compile cache and the
# other core busy, a command's first run compiles its kernels for a minute or more.
_cevkf = partial(run_cevkf, env=WARN_ENV, timeout=900.0)


def _start_live(*args: str) -> tuple[subprocess.Popen[str], int]:
    """Start ``cevkf live`` on an ephemeral port; its port once it says it listens.

    Readiness is the line the command prints once its socket is bound (after it has
    loaded, and on a cold cache compiled, the filter): waited for as long as the process
    lives, up to a bound against a hang.
    """
    proc = subprocess.Popen(
        cevkf_command("live", "--listen", "udp://127.0.0.1:0", *args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    assert proc.stderr is not None
    deadline = time.monotonic() + 900
    seen = ""
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stderr], [], [], 1.0)
        if ready:
            line = proc.stderr.readline()
            seen += line
            m = re.search(r"listening on udp://127\.0\.0\.1:(\d+)", line)
            if m:
                return proc, int(m.group(1))
        if proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"cevkf live did not start listening: {seen}")


def _finish(proc: subprocess.Popen[str], timeout: float = 900.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"cevkf live did not stop: {err}") from None
    return proc.returncode, out, err


@pytest.fixture(scope="module")
def received(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, int], str]:
    d = tmp_path_factory.mktemp("live")
    proc, port = _start_live(
        "-o",
        str(d / "out"),
        "--estimates",
        str(d / "live.jsonl"),
        "--rate",
        "0",
        "--frame-step",
        "1",
        "--idle-timeout",
        "30",
    )
    try:
        sent = _cevkf(
            "replay",
            white_sample_shot(),
            "--send",
            f"udp://127.0.0.1:{port}",
            "--speed",
            "1",
            *FAULTS,
        )
        assert sent.returncode == 0, sent.stderr
        code, _, err = _finish(proc)
    finally:
        proc.kill()
    assert code == 0, err
    m = re.search(
        r"faults injected: (\d+) lost, (\d+) truncated, (\d+) corrupted, (\d+) "
        r"duplicated, (\d+) reordered, (\d+) garbage",
        sent.stderr,
    )
    assert m, sent.stderr
    names = ("lost", "truncated", "corrupted", "duplicated", "reordered", "garbage")
    return d, dict(zip(names, map(int, m.groups()), strict=True)), err


def test_every_fault_is_counted(received) -> None:  # type: ignore[no-untyped-def]
    d, inj, err = received
    rec = json.loads((d / "out" / "summary.json").read_text())["reception"]
    assert inj["lost"] > 0 and inj["reordered"] > 0 and inj["garbage"] > 0
    assert rec["garbage"] == inj["garbage"]
    assert rec["truncated"] == inj["truncated"]
    assert rec["corrupt"] == inj["corrupted"]
    assert rec["duplicate"] == inj["duplicated"]
    assert rec["reordered"] == inj["reordered"]
    assert rec["packets_lost"] == inj["lost"] + inj["truncated"] + inj["corrupted"]
    assert rec["foreign"] == 0 and rec["end_received"]
    assert "stopped (end of shot)" in err


def test_the_live_estimates_agree_with_the_file_replay(received, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    d, _, _ = received
    live = pd.read_json(d / "live.jsonl", lines=True)
    saved = pd.read_csv(d / "out" / "estimates.csv")
    assert len(live) == len(saved) and np.array_equal(live["frame"], saved["frame"])
    res = _cevkf(
        "replay", white_sample_shot(), "--asap", "--rate", "0", "-o", str(tmp_path / "file.csv")
    )
    assert res.returncode == 0, res.stderr
    ref = pd.read_csv(tmp_path / "file.csv")
    m = ref.merge(live, on="frame", suffixes=("_f", "_l"))
    assert len(m) > 0.85 * len(ref)  # 5 % of the packets lost
    for q, s in (
        ("mach", "mach_sigma"),
        ("alpha_deg", "alpha_sigma_deg"),
        ("beta_deg", "beta_sigma_deg"),
    ):
        z = np.abs(m[f"{q}_l"] - m[f"{q}_f"]) / m[f"{s}_f"]
        assert z.max() < 1.0, (q, z.max())
    # The recorded shot replayed as fast as possible gives the live estimates again (the
    # same rows, settled the same way) wherever no row came too late for the filter.
    res = _cevkf(
        "replay",
        str(d / "out" / "shot"),
        "--asap",
        "--rate",
        "0",
        "-o",
        str(tmp_path / "again.csv"),
    )
    assert res.returncode == 0, res.stderr
    again = pd.read_csv(tmp_path / "again.csv").merge(live, on="frame", suffixes=("_a", "_l"))
    z = np.abs(again["mach_a"] - again["mach_l"]) / again["mach_sigma_l"]
    assert len(again) >= len(live) and z.max() < 1.0


def test_the_recorded_shot_reads_back(received, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    d, _, _ = received
    shot = d / "out" / "shot"
    res = _cevkf("show", str(shot), "--no-figure")
    assert res.returncode == 0, res.stderr
    assert "P0" in res.stdout
    res = _cevkf("smooth", str(shot), "-o", str(tmp_path / "sm"), "-q")
    assert res.returncode == 0, res.stderr
    summary = json.loads((d / "out" / "summary.json").read_text())
    tables = summary["reception"]["tables"]
    tel = pd.read_csv(shot / "telemetry.csv")
    assert len(tel) == tables["telemetry"]["rows_received"]
    assert tables["telemetry"]["rows_missing"] > 0
    assert len(tel) + tables["telemetry"]["rows_missing"] == 1150
    # What came is what was sent, to the last bit.
    orig = pd.read_csv(Path(white_sample_shot()) / "telemetry.csv")
    idx = np.searchsorted(orig["t_P0_s"].to_numpy(), tel["t_P0_s"].to_numpy())
    assert np.array_equal(orig.to_numpy()[idx], tel.to_numpy())
    meta = json.loads((shot / "shot.json").read_text())
    assert meta["source"] == "recorded" and "truth" not in meta
    est = summary["estimation"]
    assert est["epochs_processed"] > 0 and est["filter_restarts"] == 0


def test_sigterm_stops_the_receiver_cleanly(tmp_path: Path) -> None:
    proc, port = _start_live("-o", str(tmp_path / "out"), "--estimates", str(tmp_path / "e.csv"))
    sender = subprocess.Popen(
        cevkf_command(
            "replay",
            white_sample_shot(),
            "--send",
            f"udp://127.0.0.1:{port}",
            "--speed",
            "0.25",
        ),
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        deadline = time.monotonic() + 900
        est = tmp_path / "e.csv"
        while time.monotonic() < deadline and (not est.exists() or est.stat().st_size < 5000):
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        code, _, err = _finish(proc)
    finally:
        sender.kill()
        sender.communicate()
        proc.kill()
    assert code == 0, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["stopped_by"] == "signal" and not summary["reception"]["end_received"]
    assert (tmp_path / "out" / "shot" / "shot.json").is_file()
    assert len(pd.read_csv(tmp_path / "out" / "estimates.csv")) > 0
    assert _cevkf("show", str(tmp_path / "out" / "shot"), "--no-figure").returncode == 0


def test_live_output_rules(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    res = _cevkf(
        "live", "--listen", "udp://127.0.0.1:0", "-o", str(out), "--first-packet-timeout", "1"
    )
    assert res.returncode == 3 and "keep.txt" not in res.stderr
    assert (out / "keep.txt").read_text() == "x"
    res = _cevkf("live", "--listen", "udp://127.0.0.1", "-o", str(tmp_path / "o2"))
    assert res.returncode == 2 and "udp://HOST:PORT" in res.stderr
    # Nothing arrives: no metadata, nothing to record (and the exit code says so).
    res = _cevkf(
        "live",
        "--listen",
        "udp://127.0.0.1:0",
        "-o",
        str(tmp_path / "o3"),
        "--first-packet-timeout",
        "0.5",
    )
    assert res.returncode == 3 and "no usable metadata" in res.stderr
    assert not (tmp_path / "o3").exists()


def test_a_foreign_packet_and_an_unusable_document_first_do_not_take_the_reception(
    tmp_path: Path,
) -> None:
    """Sent before the real stream (valid checksums, other sessions): a row packet, and a
    whole telemetry document whose shot has no taps. The real stream is received in full;
    both are counted, the refusal named."""
    import json
    import socket

    from cevkf.pipeline.live.live_job import sender_tables
    from cevkf.shot.io import read_shot
    from cevkf.telemetry.packets import encode_meta, encode_rows, meta_fragments
    from cevkf.telemetry.sender import telemetry_document

    shot_dir = white_sample_shot()
    doc, tables = sender_tables(shot_dir, read_shot(shot_dir))
    bad = json.loads(telemetry_document(doc, tables))
    bad["shot"]["layout"] = {**bad["shot"]["layout"], "taps": []}
    bad_doc = json.dumps(bad).encode()
    proc, port = _start_live("-o", str(tmp_path / "out"), "--rate", "0", "--idle-timeout", "30")
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(encode_rows(4242, 0, 0.0, 0, 0, np.zeros((1, 2))), ("127.0.0.1", port))
            frags = meta_fragments(bad_doc, 1400)
            for i, chunk in enumerate(frags):
                s.sendto(encode_meta(4343, i, 0.0, i, len(frags), bad_doc, chunk),
                         ("127.0.0.1", port))  # fmt: skip
        sent = _cevkf("replay", shot_dir, "--send", f"udp://127.0.0.1:{port}", "--speed", "1")
        assert sent.returncode == 0, sent.stderr
        code, _, err = _finish(proc)
    finally:
        proc.kill()
    assert code == 0, err
    rec = json.loads((tmp_path / "out" / "summary.json").read_text())["reception"]
    assert rec["packets_lost"] == 0 and rec["end_received"]
    assert rec["foreign"] >= 1 and rec["rejected_documents"] == 1
    assert "layout" in rec["rejections"][0]
    for name, t in rec["tables"].items():
        assert t["rows_missing"] == 0 and t["rows_received"] == t["rows_sent"], name


def test_a_killed_receiver_is_recovered_from_its_journal(tmp_path: Path) -> None:
    """SIGKILL in the middle of a shot (nothing is written then): the journal beside OUT
    holds what had arrived up to its flush interval; ``--recover`` makes it a shot that
    reads back and smooths, its rows those sent, bit for bit; the next reception to the
    same OUT refuses to overwrite the journal without --force."""
    out = tmp_path / "out"
    est = tmp_path / "e.csv"
    proc, port = _start_live("-o", str(out), "--estimates", str(est))
    sender = subprocess.Popen(
        cevkf_command("replay", white_sample_shot(), "--send", f"udp://127.0.0.1:{port}",
                      "--speed", "0.25"),
        stderr=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 900
        while time.monotonic() < deadline and (not est.exists() or est.stat().st_size < 5000):
            time.sleep(0.05)
        time.sleep(0.5)  # past the journal's flush interval
        proc.send_signal(signal.SIGKILL)
        _finish(proc)
    finally:
        sender.kill()
        sender.communicate()
        proc.kill()
    journal = Path(str(out) + ".journal")
    assert not out.exists() and journal.is_file()
    res = _cevkf("live", "--recover", str(journal), "-o", str(tmp_path / "rec"))
    assert res.returncode == 0, res.stderr
    shot = tmp_path / "rec" / "shot"
    summary = json.loads((tmp_path / "rec" / "summary.json").read_text())
    assert summary["stopped_by"] == "recovered from a journal"
    tel = pd.read_csv(shot / "telemetry.csv")
    orig = pd.read_csv(Path(white_sample_shot()) / "telemetry.csv")
    idx = np.searchsorted(orig["t_P0_s"].to_numpy(), tel["t_P0_s"].to_numpy())
    assert np.array_equal(orig.to_numpy()[idx], tel.to_numpy())
    # The rows behind the estimates streamed before the kill were journaled, but for the
    # last flush interval (sent at a quarter of real time: that much wall time, / 4).
    from cevkf.telemetry.journal import FLUSH_INTERVAL_S

    streamed = pd.read_csv(est)
    lag_s = FLUSH_INTERVAL_S * 0.25 + 2e-3
    assert len(streamed) > 0 and tel["t_P0_s"].max() >= streamed["t_s"].max() - lag_s
    assert _cevkf("show", str(shot), "--no-figure").returncode == 0
    assert _cevkf("smooth", str(shot), "-o", str(tmp_path / "sm"), "-q").returncode == 0
    res = _cevkf("live", "--listen", "udp://127.0.0.1:0", "-o", str(out),
                 "--first-packet-timeout", "0.5")  # fmt: skip
    assert res.returncode == 3 and "--recover" in res.stderr and journal.is_file()


@pytest.mark.parametrize("content", [b"", b"garbage\n"])
def test_recovering_what_is_not_a_journal_is_bad_input(tmp_path: Path, content: bytes) -> None:
    j = tmp_path / "x.journal"
    j.write_bytes(content)
    res = _cevkf("live", "--recover", str(j), "-o", str(tmp_path / "out"))
    assert res.returncode == 3 and str(j) in res.stderr and "journal" in res.stderr
    assert not (tmp_path / "out").exists()


def test_an_error_of_the_filter_still_writes_what_was_received(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """In-process, the filter made to fail part-way (a stand-in for a bug): the reception
    goes on to the end of the shot, OUT holds every row sent, bit for bit, the failure is
    named in the summary, and the command then reports the internal error (exit 1); the
    journal is removed once OUT holds it all."""
    import errno
    import socket
    import threading

    from cevkf.cli import main
    from cevkf.pipeline.live.live_job import sender_tables
    from cevkf.pipeline.live.realtime import RealtimeEstimator
    from cevkf.shot.io import read_shot
    from cevkf.telemetry.sender import schedule, telemetry_document

    real = RealtimeEstimator.process
    calls = [0]

    def failing(self: RealtimeEstimator, budget_s: float = float("inf")) -> int:
        if self.epochs_processed > 0:
            calls[0] += 1
            if calls[0] == 3:
                raise RuntimeError("a fault of the filter")
        return real(self, budget_s)

    monkeypatch.setattr(RealtimeEstimator, "process", failing)
    monkeypatch.setenv("CEVKF_NO_PROGRESS", "1")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = tmp_path / "out"
    code: list[int] = []
    argv = ["live", "--listen", f"udp://127.0.0.1:{port}", "-o", str(out), "--rate", "0",
            "--idle-timeout", "3", "-q"]  # fmt: skip
    th = threading.Thread(target=lambda: code.append(main(argv)), daemon=True)
    th.start()
    deadline = time.monotonic() + 900
    while time.monotonic() < deadline:  # until the receiver holds the port
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind(("127.0.0.1", port))
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    break
        time.sleep(0.05)
    shot_dir = white_sample_shot()
    doc, tables = sender_tables(shot_dir, read_shot(shot_dir))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for pk in schedule(tables, telemetry_document(doc, tables), session=5):
            s.sendto(pk.data, ("127.0.0.1", port))
            time.sleep(2e-4)
    th.join(timeout=900)
    assert code == [1]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_by"] == "end of shot"
    assert any("estimation failed (RuntimeError: a fault of the filter)" in n
               for n in summary["notes"])  # fmt: skip
    got = pd.read_csv(out / "shot" / "telemetry.csv")
    orig = pd.read_csv(Path(shot_dir) / "telemetry.csv")
    assert np.array_equal(orig.to_numpy(), got.to_numpy())
    est = pd.read_csv(out / "estimates.csv")
    assert 0 < len(est) < len(orig)
    assert not Path(str(out) + ".journal").exists()
