"""Live reception: telemetry packets -> the causal filter, and the shot as it was received.

:class:`LiveSession` polls a :class:`~cevkf.telemetry.receiver.TelemetryReceiver`,
builds the shot's skeleton from the metadata document through the shot reader
itself (:func:`cevkf.shot.io.read_shot` with the document and empty tables:
the same validation as a shot directory), converts released rows to memory
units exactly as the reader does (``value * factor``), and feeds them to a
:class:`~cevkf.pipeline.live.live_stream.CausalStream` and a
:class:`~cevkf.pipeline.live.realtime.RealtimeEstimator` — the same code a file
replay runs, so that on a clean link the estimates are those of
``cevkf replay --asap`` of the recorded shot.

:func:`sender_tables` is the other end: a shot directory's tables as they are
in its files, for :mod:`cevkf.telemetry.sender`.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cevkf.core.types import FloatArray
from cevkf.errors import InputError
from cevkf.pipeline.live.causal_imu import DEFAULT_WARMUP
from cevkf.pipeline.live.live_stream import CausalStream, in_time_order
from cevkf.pipeline.live.realtime import RealtimeEstimator, RealtimeOptions
from cevkf.pipeline.live.replay_job import make_stream
from cevkf.shot.io import METADATA_FILE, RADAR_COLUMNS, read_shot
from cevkf.shot.model import CHANNEL_KINDS, PHYSICAL_LIMIT, Shot
from cevkf.tables import json_default, read_json_object
from cevkf.telemetry.journal import JournalContents
from cevkf.telemetry.receiver import (
    MetadataError,
    TableInfo,
    TelemetryReceiver,
    document_time_columns,
)
from cevkf.telemetry.sender import SenderTable

MAX_PREALLOCATED_ROWS = 1_000_000


def sender_tables(shot_dir: str | Path, shot: Shot) -> tuple[dict[str, Any], list[SenderTable]]:
    """The metadata (without truth) and the tables of a shot directory, as in its files.

    ``shot`` is the same directory already read (and so validated) by
    :func:`read_shot`. Only the tables the channel list and the radar use are
    sent; truth is never sent.
    """
    root = Path(shot_dir)
    doc = read_json_object(root / METADATA_FILE, what="metadata")
    doc = {k: v for k, v in doc.items() if k != "truth"}
    time_cols: dict[str, list[str]] = {}
    for ch in doc["channels"]:
        time_cols.setdefault(ch["table"], []).append(ch["time_column"])
    radar_table = doc.get("radar", {}).get("table", "radar") if "radar" in doc else None
    if radar_table is not None:
        time_cols[radar_table] = ["t_s"]
    tables = []
    for name, tcols in time_cols.items():
        path = root / doc["tables"][name]
        df = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path, comment="#")
        columns = [str(c) for c in df.columns]
        values = df.to_numpy(dtype=float)
        tables.append(
            SenderTable(name, tuple(columns), values, tuple(columns.index(c) for c in tcols))
        )
    del shot
    return doc, tables


def recordable(
    values: FloatArray, columns: tuple[str, ...], kinds: dict[str, str], times: set[str]
) -> tuple[FloatArray, int, int]:
    """A received table the shot reader accepts; the rows left out and the samples marked.

    Rows whose time columns (``times``) are not finite or not after the last row kept are
    left out (the live stream never took them). A non-finite value of a channel's column
    is written as ten times the channel kind's physical limit in its file unit
    (:data:`cevkf.shot.model.PHYSICAL_LIMIT`), which the reader counts as bad data and
    never uses; a non-finite value of any other column leaves its row out.
    """
    v = np.asarray(values, dtype=float)
    tcols = [i for i, c in enumerate(columns) if c in times]
    keep = in_time_order(v[:, tcols], None) if tcols and v.shape[0] else np.ones(v.shape[0], bool)
    out = v[keep].copy()
    marked = 0
    for j, name in enumerate(columns):
        if j in tcols:
            continue
        bad = ~np.isfinite(out[:, j])
        if not bad.any():
            continue
        kind = kinds.get(name)
        if kind in PHYSICAL_LIMIT:
            out[bad, j] = 10.0 * PHYSICAL_LIMIT[kind] / CHANNEL_KINDS[kind][2]
            marked += int(bad.sum())
        else:
            out = out[~bad]
    return out, int(v.shape[0] - out.shape[0]), marked


def document_validator(label: str) -> Callable[[dict[str, Any], list[TableInfo]], None]:
    """What the receiver asks of a metadata document before it locks onto its session: a
    shot the estimators can read (``read_shot`` on empty tables). Its refusal is a
    :class:`MetadataError` naming the field, not the received document's path."""

    def validate(shot: dict[str, Any], tables: list[TableInfo]) -> None:
        frames = {t.name: pd.DataFrame({c: np.zeros(0) for c in t.columns}) for t in tables}
        try:
            read_shot(label, document=shot, frames=frames)
        except InputError as exc:
            where = ", ".join(
                w for w in (exc.field and f"field '{exc.field}'",
                            exc.column and f"column '{exc.column}'") if w
            )  # fmt: skip
            raise MetadataError(f"{where}: {exc.message}" if where else exc.message) from None

    return validate


@dataclass
class LiveOptions:
    """How the receiver runs (the filter's options are in ``realtime``)."""

    realtime: RealtimeOptions = field(default_factory=RealtimeOptions)
    imu_warmup: int = DEFAULT_WARMUP
    tick_s: float = 5e-3
    end_grace_s: float = 0.1
    idle_timeout_s: float | None = None
    first_packet_timeout_s: float | None = None


class LiveSession:
    """Receiver, causal stream and filter together (see the module docstring).

    Parameters
    ----------
    receiver : TelemetryReceiver
    options : LiveOptions
    emit : callable, optional
        Gets every estimate row as it is computed.
    label : str
        Where the telemetry comes from (``udp://...``), for messages.
    """

    def __init__(
        self,
        receiver: TelemetryReceiver,
        options: LiveOptions,
        *,
        emit: Callable[[dict[str, Any]], None] | None = None,
        label: str = "telemetry",
    ) -> None:
        self.rx = receiver
        self.opt = options
        self.emit = emit
        self.label = label
        self.skeleton: Shot | None = None
        self.stream: CausalStream | None = None
        self.est: RealtimeEstimator | None = None
        self.rows_out: list[dict[str, Any]] = []
        self._convert: dict[str, Callable[[np.ndarray], None]] = {}
        self.started_wall = receiver.clock()
        self.stop_reason = ""
        self.failure: Exception | None = None
        self.failure_note = ""

    # --- the metadata ---------------------------------------------------------------------

    def _start(self) -> None:
        rx = self.rx
        assert rx.shot_doc is not None
        frames = {t.name: pd.DataFrame({c: np.zeros(0) for c in t.columns}) for t in rx.tables}
        skeleton = read_shot(self.label, document=rx.shot_doc, frames=frames)
        self.skeleton = skeleton
        opts = self.opt.realtime
        # Room for the rows the sender announces (a hint: at most a million a table).
        rows = {
            t.name: min(t.rows, MAX_PREALLOCATED_ROWS)
            for t in rx.tables
            if t.rows is not None and t.rows > 0
        }
        self.stream = make_stream(skeleton, opts, self.opt.imu_warmup, rows or None)

        def emit(row: dict[str, Any]) -> None:
            self.rows_out.append(row)
            if self.emit is not None:
                self.emit(row)

        # Ages and the degraded mode on the sender's clock, at whatever speed it sends.
        self.est = RealtimeEstimator(
            self.stream,
            opts,
            emit=emit,
            clock=rx.clock,
            to_wall=rx.sender_clock.to_wall,
            speed_source=rx.sender_clock.speed,
        )
        radar_table = rx.shot_doc.get("radar", {}).get("table", "radar")
        for t in rx.tables:
            self._convert[t.name] = self._converter(t.name, t.columns, radar_table)

    def _converter(
        self, table: str, columns: tuple[str, ...], radar_table: str
    ) -> Callable[[np.ndarray], None]:
        stream = self.stream
        skeleton = self.skeleton
        assert stream is not None and skeleton is not None
        if skeleton.radar is not None and table == radar_table:
            idx = [columns.index(c) for c in RADAR_COLUMNS]

            def radar(values: np.ndarray) -> None:
                v = values[:, idx]
                stream.add_radar(v[:, 0], v[:, 1:4], v[:, 4:7])

            return radar
        if table not in stream.tables:

            def ignore(values: np.ndarray) -> None:
                del values

            return ignore
        chans = [skeleton.channels[c] for c in stream.tables[table].channels]
        doc_chans = {c["name"]: c for c in (self.rx.shot_doc or {}).get("channels", [])}
        tcols = [columns.index(doc_chans[c.name]["time_column"]) for c in chans]
        vcols = [columns.index(doc_chans[c.name]["value_column"]) for c in chans]
        factors = np.array([CHANNEL_KINDS[c.kind][2] for c in chans])

        def rows(values: np.ndarray) -> None:
            # The reader's conversion, column by column (bit for bit the same values).
            v = np.empty((values.shape[0], len(chans)))
            for j in range(len(chans)):
                v[:, j] = values[:, vcols[j]] * factors[j]
            stream.add_rows(table, np.ascontiguousarray(values[:, tcols]), v)

        return rows

    # --- running --------------------------------------------------------------------------

    def step(self, final: bool = False) -> None:
        """Take what has arrived, hand released rows on, run the filter a little.

        An error of the stream or the filter (a bug) stops the estimation, not the
        reception: it is kept in :attr:`failure` and the recording goes on to the end.
        """
        if self.failure is not None:
            return
        try:
            self._step(final)
        except Exception as exc:  # a bug of the estimation: the record comes first
            self.failure = exc
            t = (
                self.stream.ep_t.view[-1]
                if self.stream is not None and self.stream.n_frames
                else None
            )
            self.failure_note = (
                f"the estimation failed ({type(exc).__name__}: {exc})"
                + (f" at t = {float(t):.4f} s" if t is not None else "")
                + ": no estimates after it; the reception went on and everything received "
                "is recorded"
            )

    def _step(self, final: bool) -> None:
        rx = self.rx
        if self.stream is None and rx.shot_doc is not None:
            self._start()
        if self.stream is None or self.est is None:
            return
        for table, _rows, values in rx.release(final=final):
            self._convert[table](values)
        if final:
            self.stream.finish()
        else:
            self.stream.update()
        self.est.note_ready()
        self.est.process(budget_s=math.inf if final else 4.0 * self.tick_s())

    def tick_s(self) -> float:
        """The loop's period: ``tick_s`` of wall time at a real-time sender, longer by the
        sender's slowness (a block then spans the same shot time, and its fixed cost is
        paid as often per second of shot), at most half the latency allowed."""
        speed = self.rx.sender_clock.speed()
        tick = self.opt.tick_s
        if speed is not None and 0 < speed < 1:
            tick = min(tick / speed, max(0.5 * self.opt.realtime.max_lag_s, tick))
        return tick

    def run(self, should_stop: Callable[[], bool]) -> str:
        """Receive and estimate until the end packet, ``should_stop`` or the idle timeout.

        Datagrams are read as they come; every :meth:`tick_s` the rows released
        so far go to the filter (one pass), and the busy fraction of the loop
        (time not spent waiting for datagrams) is the filter's load.
        """
        rx = self.rx
        end_seen: float | None = None
        next_tick = rx.clock() + self.opt.tick_s
        pass_start = rx.clock()
        idle_at_start = rx.idle_s
        while True:
            if should_stop():
                self.stop_reason = "signal"
                break
            try:
                rx.poll(max(next_tick - rx.clock(), 0.0))
            except MetadataError as exc:
                raise InputError(str(exc), path=self.label) from None
            now = rx.clock()
            if rx.end is not None and end_seen is None:
                end_seen = now
            # The end packet, then quiet: packets still arriving after an end (one forged
            # early, or the real one overtaking the last rows) keep the reception open.
            quiet_since = max(end_seen or now, rx.last_packet_wall or now)
            if end_seen is not None and now - quiet_since >= self.opt.end_grace_s:
                self.stop_reason = "end of shot"
                break
            # Before the first packet its own (longer) wait: a receiver started before the
            # launch does not give up on the shot it waits for.
            first = rx.last_packet_wall is None
            idle = self.opt.first_packet_timeout_s if first else self.opt.idle_timeout_s
            last = self.started_wall if first else rx.last_packet_wall
            assert last is not None
            if idle is not None and now - last >= idle:
                self.stop_reason = (f"no packet in the first {idle:g} s" if first
                                    else f"no packets for {idle:g} s")  # fmt: skip
                break
            if now < next_tick:
                continue
            self.step()
            now = rx.clock()
            next_tick = max(next_tick + self.tick_s(), now)
            if self.est is not None:
                wall = now - pass_start
                self.est.note_load(wall - (rx.idle_s - idle_at_start), wall)
            pass_start = now
            idle_at_start = rx.idle_s
        return self.stop_reason

    def finish(self) -> None:
        """Release every row, settle every epoch, run the filter to the end."""
        self.rx.finish()
        self.step(final=True)

    # --- what was received ----------------------------------------------------------------

    def received_tables(self) -> dict[str, pd.DataFrame]:
        """Every table as received (file columns and units, rows in order), made a table
        the shot reader accepts: rows whose times are not finite or run backwards left
        out (:func:`~cevkf.pipeline.live.live_stream.in_time_order`), non-finite samples
        written beyond the sensor's physical limit (bad data to the reader: counted,
        warned about, never used; :func:`recordable`). What was changed is counted in
        :attr:`recorded_changes`."""
        out = {}
        kinds = self._column_kinds()
        times = document_time_columns(self.rx.shot_doc or {})
        self.recorded_changes: dict[str, dict[str, int]] = {}
        for t, buf in zip(self.rx.tables, self.rx.buffers, strict=True):
            _rows, values = buf.received()
            clean, dropped, marked = recordable(values, t.columns, kinds, times)
            out[t.name] = pd.DataFrame(clean, columns=list(t.columns))
            self.recorded_changes[t.name] = {"rows_left_out": dropped,
                                             "samples_not_finite": marked}  # fmt: skip
        return out

    def _column_kinds(self) -> dict[str, str]:
        """Each value column's channel kind, from the metadata document."""
        return {
            str(c.get("value_column")): str(c.get("kind"))
            for c in (self.rx.shot_doc or {}).get("channels", [])
            if isinstance(c, dict)
        }

    def reception(self) -> dict[str, Any]:
        """Datagram and row counts."""
        c = self.rx.counts
        return {
            "datagrams": c.datagrams,
            "bytes": c.bytes,
            "packets_sent": c.sent,
            "packets_lost": c.lost,
            "garbage": c.garbage,
            "truncated": c.truncated,
            "corrupt": c.corrupt,
            "foreign": c.foreign,
            "duplicate": c.duplicate,
            "implausible": c.implausible,
            "dropped": c.dropped,
            "refused": c.refused,
            "rejected_documents": c.rejected_documents,
            "rejections": c.rejections,
            "reordered": c.reordered,
            "in_order": c.in_order,
            "metadata_fragments": c.meta_fragments,
            "row_packets": c.rows_packets,
            "end_packets": c.end_packets,
            "end_received": self.rx.end is not None,
            "examples": c.examples,
            "tables": {
                t.name: {
                    "rows_sent": t.rows,
                    "rows_received": buf.rows_received,
                    "rows_missing": buf.rows_missing,
                    "rows_late": buf.rows_late,
                    "rows_given_up": buf.rows_given_up,
                    "rows_duplicate": buf.rows_duplicate,
                    "rows_implausible": buf.rows_implausible,
                }
                for t, buf in zip(self.rx.tables, self.rx.buffers, strict=True)
            },
        }

    def write(self, out_dir: Path, extra: dict[str, Any]) -> dict[str, Any]:
        """Write ``shot/`` (what was received), ``estimates.csv`` and ``summary.json``."""
        rx = self.rx
        out_dir.mkdir(parents=True, exist_ok=True)
        reception = self.reception()
        notes: list[str] = []
        if rx.shot_doc is not None:
            shot_dir = out_dir / "shot"
            shot_dir.mkdir()
            doc = copy.deepcopy(rx.shot_doc)
            doc["tables"] = {}
            for name, df in self.received_tables().items():
                df.to_csv(shot_dir / f"{name}.csv", index=False, float_format="%.17g")
                doc["tables"][name] = f"{name}.csv"
                if len(df) == 0:
                    notes.append(
                        f"table {name!r}: no rows received; the recorded shot is incomplete"
                    )
                ch = self.recorded_changes[name]
                implausible = reception["tables"].get(name, {}).get("rows_implausible", 0)
                if implausible:
                    notes.append(
                        f"table {name!r}: {implausible} rows not kept: row numbers beyond "
                        "the rows the sender declared (or the receiver's memory bound), or "
                        "jumping far past the highest row received"
                    )
                reception["tables"].setdefault(name, {}).update(
                    {"rows_left_out_of_record": ch["rows_left_out"],
                     "samples_not_finite": ch["samples_not_finite"]}
                )  # fmt: skip
                if ch["rows_left_out"] or ch["samples_not_finite"]:
                    notes.append(
                        f"table {name!r}: {ch['rows_left_out']} rows with times not finite or "
                        f"running backwards left out of the recorded shot, "
                        f"{ch['samples_not_finite']} non-finite samples written beyond the "
                        "physical limit (bad data to the reader, never used)"
                    )
            doc["source"] = "recorded"
            doc["reception"] = {k: v for k, v in reception.items() if k != "examples"}
            (shot_dir / METADATA_FILE).write_text(json.dumps(doc, indent=2) + "\n")
        estimation = None
        if self.failure_note:
            notes.append(self.failure_note)
        if self.est is not None:
            cols = self.est.columns()
            pd.DataFrame(self.rows_out, columns=cols).to_csv(
                out_dir / "estimates.csv", index=False, float_format="%.17g"
            )
            began = rx.first_packet_wall if rx.first_packet_wall is not None else self.started_wall
            data_s = 0.0
            if self.stream is not None and self.stream.n_frames > 1:
                data_s = float(self.stream.ep_t.view[-1] - self.stream.ep_t.view[0])
            try:
                estimation = self.est.report(rx.clock() - began, data_s)
            except Exception as exc:  # the filter failed already: the record comes first
                notes.append(f"no estimation report ({type(exc).__name__}: {exc})")
        summary = {
            "source": self.label,
            "stopped_by": self.stop_reason,
            "reception": reception,
            "estimation": estimation,
            "notes": notes,
            **extra,
        }
        (out_dir / "summary.json").write_text(
            json.dumps(summary, indent=2, default=json_default) + "\n"
        )
        return summary


def recovered_session(
    journal: JournalContents, label: str, *, window_s: float = 5e-3
) -> LiveSession:
    """The reception a journal holds, received again (no filter run): write it with
    :meth:`LiveSession.write`.

    The datagrams go through the receiver of ``cevkf live`` with their recorded arrival
    times, so that packets are classified and rows rebuilt as they were live (the
    garbage the journal left out is not counted). ``label`` names the journal in
    messages.

    Raises
    ------
    InputError
        A metadata document the receiver cannot read (naming the journal).
    """
    arrival = [journal.datagrams[-1][1] if journal.datagrams else 0.0]
    rx = TelemetryReceiver(None, window_s=window_s, window_wall_s=4 * window_s,
                           clock=lambda: arrival[0],
                           validate=document_validator(label))  # fmt: skip
    try:
        for data, t in journal.datagrams:
            arrival[0] = t
            rx.handle(data, t)
    except MetadataError as exc:
        raise InputError(str(exc), path=label) from None
    rx.finish()
    session = LiveSession(rx, LiveOptions(), label=label)
    session.started_wall = journal.datagrams[0][1] if journal.datagrams else 0.0
    session.stop_reason = "recovered from a journal"
    return session


__all__ = ["LiveOptions", "LiveSession", "recovered_session", "sender_tables"]
