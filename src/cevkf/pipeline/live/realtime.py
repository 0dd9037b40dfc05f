"""The causal filter driven as the epochs become ready: blocks, degraded mode, latency.

:class:`RealtimeEstimator` takes the ready epochs of a
:class:`~cevkf.pipeline.live.live_stream.CausalStream` a block at a time and runs
the compiled EKF or UKF over them through
:class:`cevkf.estimators.sequential.Stepper`, writes decimated estimates as
they come, and measures how long each estimate took.

**Degraded mode.** With a frame step ``m`` only the frames whose minor-frame
number is a multiple of ``m`` are epochs of the filter; the pressure samples of
the other frames are not used (counted as ``samples_skipped``) and the filter
predicts across them through the IMU inputs. The cost per second of data then
falls about ``m`` times (the UKF's prediction costs as much as its update, so
dropping samples alone would not help). Paced runs choose ``m`` themselves
(``adaptive``): the wall time spent per second of data (the utilisation) is
followed as a moving average; above ``util_high`` the step doubles, below
``util_low`` it halves (not within ``hold_s`` of shot time of the last change),
between 1 and ``max_frame_step``; every change is reported. A frame number is
a property of the frame, so a step gives the same epochs whatever the blocks,
the losses or the clock.

**Blocks and the stepper.** Each block is handed to the stepper as a stream of
its own holding the previous processed epoch and the block's epochs, with the
stepper positioned at the second one (the first supplies only the time the
prediction starts from), and the IMU segments from the one holding that
epoch: the work per block does not grow with the length of the shot, and the
result equals one pass of the filter over the same epochs bit for bit (a
test holds it so).

**Latency** of an epoch's estimate is measured two ways: from the moment the
epoch became ready (its last sample, or the IMU inputs it waited for,
arrived) to the moment its estimate exists, and — when the source maps shot
time to the wall clock (paced replay, live reception) — from its instant
``t_s`` to then ("age": sample timestamp to estimate written).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from cevkf.aerodb import AeroDatabase, bind, load_database
from cevkf.core.cpseries import MachSplines
from cevkf.core.types import FloatArray
from cevkf.errors import CevkfError
from cevkf.estimators.batch import Prior
from cevkf.estimators.ekf import STATUS_GATED, STATUS_UNUSABLE, STATUS_USED
from cevkf.estimators.sequential import (
    FilterDivergenceError,
    FilterModel,
    FilterResult,
    FlightEstimate,
)
from cevkf.estimators.statespace import KIND_IMU, KIND_NCR, StateLayout, flight_batch
from cevkf.estimators.stepper import Stepper
from cevkf.estimators.stream import SampleStream
from cevkf.layouts import TapLayout
from cevkf.pipeline.inputs.stream_build import build_stream
from cevkf.pipeline.live.live_stream import CausalStream
from cevkf.pipeline.live.options import (
    RealtimeOptions,
    StepChange,
    causal_mach_range,
    mach_prior_sigma,
)
from cevkf.pipeline.models.filter_setup import filter_model
from cevkf.pipeline.models.model_error import model_parameter_table
from cevkf.pipeline.models.priors import build_prior
from cevkf.pipeline.quality.consistency import (
    NisTally,
    allowed_interval,
    nis_notes,
    static_nis_excess,
)
from cevkf.pressure import SeriesPressureModel
from cevkf.telemetry.buffers import GrowingArray

Clock = Callable[[], float]

# Why the causal filter's sigmas are a lower bound (docs/replay.md, Limits).
LIMIT_LINEARISATION = (
    "one pass keeps its first linearisation in the constants (on simulated shots a Mach bias of "
    "several sigma that the smoothing job's re-linearised pass does not have)"
)
LIMIT_STATIC_ERROR = "the transducers' static error is taken as white noise, which it is not"


# Share of the wall time assumed for the loop's other work (feeding rows, IMU screening,
# ambient, windows, output) when the first frame step is chosen before it is measured: what
# a paced replay of the default shot measures (0.2-0.3 at a 5 ms tick).
START_OTHER_LOAD = 0.25


# A block's cost per epoch enters the moving average at most this multiple of it.
SPIKE_CLIP = 2.0


_SPLINES: list[tuple[AeroDatabase, bytes, MachSplines]] = []


def _bind(db: AeroDatabase, layout: TapLayout) -> SeriesPressureModel:
    """:func:`cevkf.aerodb.bind`, its splines kept for the database and cone angles (the
    warm-up run and the run after it, or a receiver's restarts, bind the same)."""
    key = np.ascontiguousarray(layout.cone_rad, dtype=float).tobytes()
    for d, k, sp in _SPLINES:
        if d is db and k == key:
            return SeriesPressureModel(layout, sp, db.gamma, source=db.metadata.get("source", "db"))
    model = bind(db, layout)
    _SPLINES[:] = [*_SPLINES[-3:], (db, key, model.splines)]
    return model


def _flight(
    state: StateLayout, x: FloatArray, sound_m_s: FloatArray, p_lead: FloatArray
) -> FlightEstimate:
    """:func:`flight_estimate` for a few rows: the same (M, alpha, beta), the covariance
    ``J P J^T`` by matrix products (flight_estimate's optimised einsum plans its path on
    every call, a third of a millisecond: more than the rest of a block's output)."""
    kk = x.shape[0]
    out = np.empty((kk, 3))
    jac = np.empty((kk, 3, state.lead))
    flight_batch(
        state.kind,
        np.ascontiguousarray(x[:, : state.lead]),
        np.ascontiguousarray(sound_m_s, dtype=float),
        state.imu_scales,
        out,
        jac,
    )
    cov = np.matmul(np.matmul(jac, p_lead), jac.transpose(0, 2, 1))
    return FlightEstimate(out, cov)


@numba.njit(cache=True)
def count_skipped_taps(
    first: np.ndarray, s_tap: np.ndarray, k_a: int, keep: np.ndarray, out: np.ndarray
) -> None:
    """Add to ``out[tap]`` the samples of every frame ``k_a + r`` with ``keep[r]`` False."""
    for r in range(keep.shape[0]):
        if keep[r]:
            continue
        for i in range(first[k_a + r], first[k_a + r + 1]):
            out[s_tap[i]] += 1


def _ewma(old: float, new: float, weight: float) -> float:
    """Exponential moving average with a weight (clipped to 1); the first value as it is."""
    return new if not np.isfinite(old) else old + min(1.0, weight) * (new - old)


def _percentiles(a: np.ndarray) -> dict[str, float | None]:
    if a.size == 0:
        return {"p50": None, "p90": None, "p99": None, "max": None, "mean": None}
    q = np.percentile(a, [50, 90, 99])
    return {
        "p50": float(q[0]),
        "p90": float(q[1]),
        "p99": float(q[2]),
        "max": float(a.max()),
        "mean": float(a.mean()),
    }


class RealtimeEstimator:
    """Run the causal filter over a :class:`CausalStream` as its epochs become ready.

    Parameters
    ----------
    stream : CausalStream
    options : RealtimeOptions
    emit : callable, optional
        Called with every estimate row (a dict: the columns of
        :meth:`columns`) as soon as it is computed.
    clock : callable
        Wall clock (s), ``time.perf_counter`` by default.
    to_wall : callable, optional
        Shot time -> wall time of the source, for the ages (None: not known).
    speed_source : callable, optional
        The source's measured speed (shot seconds per wall second, None while unknown):
        a live sender's clock (:class:`cevkf.telemetry.sender_clock.SenderClock`). The
        degraded mode then predicts its load at the speed the packets come at, not at
        ``options.speed`` (which it uses until the speed is known).
    """

    def __init__(
        self,
        stream: CausalStream,
        options: RealtimeOptions,
        *,
        emit: Callable[[dict[str, Any]], None] | None = None,
        clock: Clock = time.perf_counter,
        to_wall: Callable[[float], float] | None = None,
        speed_source: Callable[[], float | None] | None = None,
    ) -> None:
        self.stream = stream
        self.opt = options
        self.speed_source = speed_source
        self.speed_measured: float | None = None
        self.emit = emit
        self.clock = clock
        self.to_wall = to_wall
        self.step = max(1, int(options.frame_step))
        self.step_initial = self.step
        self.model: FilterModel | None = None
        self.pressure_db = load_database(options.database)
        self.stepper: Stepper | None = None
        self.next = 0  # next epoch (frame) of the stream to consider
        self.prev = -1  # last epoch the filter processed
        self.hint = 0  # IMU segment hint (absolute)
        self.ready_wall = GrowingArray()
        self.noted = 0
        self._last_bin = -math.inf
        self._util = float("nan")
        self._cost_per_frame = float("nan")
        self._cost_per_epoch = float("nan")
        self._cost_per_block = float("nan")  # a block's fixed cost (s), beyond its epochs
        self._block_rate = float("nan")  # blocks per second of wall time
        self._blocks_since = 0
        self._epochs_costed = 0
        self._util_filter = 0.0
        self._filter_since = 0.0
        self._excluded_since = 0.0
        self._last_change_wall = -math.inf
        self.caught_up = False
        self.changes: list[StepChange] = []
        self.behind_warned = False
        self.late_warned = False
        self.warnings: list[str] = []
        self.notes: list[str] = []
        # Statistics.
        n = stream.layout.n_taps
        self.samples = {
            k: np.zeros(n, dtype=np.int64) for k in ("used", "gated", "unusable", "skipped")
        }
        self.epochs_processed = 0
        self.frames_skipped = 0
        # The innovations of every estimated epoch against the noise model (cevkf.pipeline
        # .consistency), and the static error's expected share in them (set with the model).
        self.nis = NisTally()
        self.static_excess = 0.0
        self.start_skipped = 0
        self.restarts = 0
        # The IMU-aided model gives way to the pressure-only one when an IMU input dies.
        self.imu_in_use = stream.imu is not None
        self.model_changes: list[dict[str, Any]] = []
        self.rows_written = 0
        self.latency = GrowingArray()
        self.lat_ready = GrowingArray()  # when each processed epoch became ready
        self.age = GrowingArray()
        self.busy_s = 0.0
        self.first_estimate_wall: float | None = None
        self.start_s = 0.0  # building the model and fitting the first epoch (s, wall)
        self.step_frames: dict[int, int] = {}  # frame step -> frames taken at that step
        self.g_mean = np.zeros(0)
        self.g_sigma = np.zeros(0)
        self.ab_mean = np.zeros(2)
        self.ab_sigma = np.full(2, np.inf)
        self.last_row: dict[str, Any] | None = None
        # The pressure-model states (FADS epsilon, stagnation shift) at the last processed epoch.
        self.theta = np.zeros(0)
        self.theta_sigma = np.zeros(0)
        self._idx_lead: np.ndarray | None = None
        self._idx_diag: np.ndarray | None = None

    # --- the model ------------------------------------------------------------------------

    def columns(self) -> list[str]:
        """The columns of every estimate row."""
        cols = [
            "t_s",
            "frame",
            "t_frame_s",
            "mach",
            "mach_sigma",
            "alpha_deg",
            "alpha_sigma_deg",
            "beta_deg",
            "beta_sigma_deg",
            "taps_used",
            "nis",
            "frame_step",
            "latency_ms",
            "age_ms",
            "sigma_lower_bound",
            "imu_inputs_dead",
        ]
        for tap in self.stream.layout.tap_ids:
            cols += [f"scale_{tap}", f"scale_{tap}_sigma", f"bias_{tap}_pa", f"bias_{tap}_sigma_pa"]
        return cols

    def _build_model(self) -> None:
        """The filter model from the rows received so far (the start of the record)."""
        st = self.stream
        head = st.head_shot()
        # Without the offline IMU inputs of the head (the causal stream has its own): the
        # model needs only the instants; the process model is set after.
        build = build_stream(head, st.atmosphere, with_imu=False)
        pressure = _bind(self.pressure_db, head.meta.layout)
        model = filter_model(
            pressure,
            head,
            build,
            imu=False,
            gate_nis=self.opt.gate_nis,
            model_cal=self.opt.model_cal,
            stagnation_shift=self.opt.stagnation_shift,
            prior_mach=causal_mach_range(build.instants) if self.opt.model_cal else None,
            uncertainty=self.pressure_db.uncertainty,
            shapes=self.opt.shapes,  # none without model_cal (filter_model)
        )
        if st.imu is not None:
            model = model.with_kind(KIND_IMU)
        if self.opt.tap_noise_scale != 1.0:
            scaled = np.asarray(model.noise_sigma_pa, dtype=float) * math.sqrt(
                self.opt.tap_noise_scale
            )
            model = dataclasses.replace(model, noise_sigma_pa=scaled)
        vel = st.radar_velocity_before(float(st.ep_t.view[self.next]))
        sin_fp = None
        if vel is not None and float(np.linalg.norm(vel)) > 0:
            sin_fp = float(vel[1] / np.linalg.norm(vel))
        self.model = dataclasses.replace(
            model, imu_prior=dataclasses.replace(model.imu_prior, sin_flight_path=sin_fp)
        )
        doc = {**self.opt.prior_doc, "mach_source": "none"}
        prior, _ = build_prior(head, build.instants, st.atmosphere, doc, self.opt.prior_path)
        self.g_mean = np.asarray(prior.g_mean, dtype=float)
        self.g_sigma = np.asarray(prior.g_sigma, dtype=float)
        xs = np.broadcast_to(np.asarray(prior.x_sigma, dtype=float), (1, 3))[0]
        self.ab_mean = np.asarray(prior.x_mean[0, 1:], dtype=float)
        self.ab_sigma = np.asarray(xs[1:], dtype=float)
        self.notes += build.notes
        self.static_excess = static_nis_excess(build.instants, head)
        st.release_head()
        self._index_model()
        self._choose_first_step()

    def _index_model(self) -> None:
        """Where the lead block and the diagonal sit in the model's packed covariance."""
        assert self.model is not None
        lay = self.model.state
        n, lead = lay.n, lay.lead
        # Index of (i, j) in the packed upper triangle, row by row (``pack_upper``).
        r = np.arange(lead)
        i, j = np.minimum.outer(r, r), np.maximum.outer(r, r)
        self._idx_lead = i * n - i * (i - 1) // 2 + (j - i)
        d = np.arange(n)
        self._idx_diag = d * n - d * (d - 1) // 2

    def _imu_death(self) -> float | None:
        """The first instant an IMU input was declared dead at, while the IMU is in use."""
        imu = self.stream.imu
        if not self.imu_in_use or imu is None or not imu.dead:
            return None
        return min(t0 for _, t0, _ in imu.dead)

    def _fall_back_to_pressure(self, t0: float) -> None:
        """From ``t0`` on, the pressure-only model: restarted there from a fit of the taps
        (an IMU input held with no information makes the IMU-aided model wrong, not just
        uncertain; measured in docs/replay.md, Limits)."""
        assert self.model is not None
        imu = self.stream.imu
        assert imu is not None
        names = ", ".join(name for name, t, _ in imu.dead if t == t0)
        self.imu_in_use = False
        self.model = self.model.with_kind(KIND_NCR)
        self._index_model()
        self.stepper = None
        self.prev = -1
        self.model_changes.append({"t_s": t0, "to": "ncr", "why": f"IMU input {names} dead"})
        self.warnings.append(
            f"IMU input {names} dead from t = {t0:.4f} s: the filter goes on pressure-only "
            "(the ncr model, restarted there from the taps)"
        )

    def _choose_first_step(self) -> None:
        """An adaptive paced run with a known cost per epoch starts at the step predicted to
        keep up (see ``cost_per_epoch_s``)."""
        cost = self.opt.cost_per_epoch_s
        if not self.opt.adaptive or self.opt.speed is None or cost is None or not cost > 0:
            return
        period = 1.0 / (self.stream.frame_rate() * self.opt.speed)
        top = self.opt.max_frame_step
        m = self.step
        while m < top and START_OTHER_LOAD + cost / (m * period) > self.opt.util_target:
            m *= 2
        self.step = self.step_initial = min(m, top)
        self._cost_per_epoch = cost  # the first measured blocks refine it
        if self.step > 1:
            self.notes.append(
                f"frame step {self.step} at the start: the warm-up measured "
                f"{1e6 * cost:.0f} us per epoch against {1e6 * period:.0f} us per frame"
            )

    # --- blocks ---------------------------------------------------------------------------

    def note_ready(self) -> None:
        """Record the wall time at which the epochs that just became ready did."""
        k = self.stream.n_ready
        if k > self.noted:
            self.ready_wall.extend(np.full(k - self.noted, self.clock()))
            self.noted = k

    def _window(self, idx: np.ndarray) -> tuple[SampleStream, Prior, int]:
        st = self.stream
        first = st.first.view
        a = first[idx]
        counts = first[idx + 1] - a
        total = int(counts.sum())
        starts = np.repeat(a - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
        sidx = starts + np.arange(total)
        imu = None
        seg0 = 0
        if st.imu is not None and self.imu_in_use:
            seg0 = st.imu.segment_of(float(st.ep_t.view[idx[0]]))
            imu = st.imu.inputs(seg0)
        stream = SampleStream(
            st.ep_t.view[idx],
            np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            st.p_inf.view[idx],
            st.sound.view[idx],
            st.s_t.view[sidx],
            st.s_tap.view[sidx],
            st.s_p.view[sidx],
            st.s_ok.view[sidx],
            imu,
        )
        kk = idx.shape[0]
        x_mean = np.empty((kk, 3))
        x_mean[:, 0] = st.mach_radar.view[idx]
        x_mean[:, 1:] = self.ab_mean
        x_sigma = np.empty((kk, 3))
        x_sigma[:, 0] = st.mach_radar_sigma.view[idx]
        x_sigma[:, 1:] = self.ab_sigma
        return stream, Prior(x_mean, x_sigma, self.g_mean, self.g_sigma), seg0

    def count_skipped(self, k_a: int, k_b: int, keep: np.ndarray) -> None:
        """Count the samples of frames ``k_a .. k_b - 1`` not kept (``keep`` False) as skipped."""
        st = self.stream
        n_skip = int(keep.shape[0] - np.count_nonzero(keep))
        if n_skip == 0:
            return
        count_skipped_taps(st.first.view, st.s_tap.view, k_a, keep, self.samples["skipped"])
        self.frames_skipped += n_skip

    def _start(self, sel: np.ndarray) -> np.ndarray:
        """Start the filter at the first selected epoch that allows it; the epochs left."""
        assert self.model is not None
        while sel.size:
            win, prior, _ = self._window(sel[:1])
            try:
                self.stepper = Stepper.start(
                    self.model, win, prior, self.opt.method, reuse_outputs=True, lean=True
                )
                return sel
            except CevkfError as exc:
                # Fewer than 3 usable taps in that frame: start at the next one.
                self.start_skipped += 1
                if self.start_skipped <= 3:
                    self.warnings.append(str(exc))
                self.count_skipped(int(sel[0]), int(sel[0]) + 1, np.zeros(1, dtype=bool))
                sel = sel[1:]
        return sel

    def process(self, budget_s: float = math.inf) -> int:
        """Run the filter over the ready epochs (for about ``budget_s`` of wall time at most).

        Blocks hold about ``block_s`` of work each (from the measured cost per
        frame). Returns the number of frames taken (processed or skipped).
        """
        st = self.stream
        self.note_ready()
        t_begin = self.clock()
        taken = 0
        while self.next < st.n_ready and self.clock() - t_begin < budget_s:
            if self.model is None:
                t_model = self.clock()
                self._build_model()
                self.start_s += self.clock() - t_model
            t0 = self.clock()
            k_a = self.next
            per = min(self.opt.max_block_frames, 64)  # until the cost is known
            if np.isfinite(self._cost_per_frame) and self._cost_per_frame > 0:
                per = int(
                    min(self.opt.max_block_frames, max(8, self._block_s() / self._cost_per_frame))
                )
            k_b = min(st.n_ready, k_a + per)
            t_dead = self._imu_death()
            if t_dead is not None:
                k_dead = int(np.searchsorted(st.ep_t.view[: st.n_ready], t_dead))
                if k_a >= k_dead:
                    self._fall_back_to_pressure(t_dead)
                else:
                    k_b = min(k_b, k_dead)  # this block with the IMU, the next one without
            frames = st.frames(k_a, k_b)
            keep = frames % self.step == 0
            self.step_frames[self.step] = self.step_frames.get(self.step, 0) + (k_b - k_a)
            self.count_skipped(k_a, k_b, keep)
            sel = np.arange(k_a, k_b)[keep]
            first_block = self.stepper is None
            if first_block and sel.size:
                t_start = self.clock()
                sel = self._start(sel)
                self.start_s += self.clock() - t_start
            if sel.size:
                self._advance(sel, frames[sel - k_a], first_block)
            self.next = k_b
            taken += k_b - k_a
            t1 = self.clock()
            self.busy_s += t1 - t0
            if first_block:
                self._excluded_since += t1 - t0  # building the model, starting the filter
            else:
                self._filter_since += t1 - t0
                self._cost_per_frame = _ewma(
                    self._cost_per_frame, (t1 - t0) / (k_b - k_a), (k_b - k_a) / 256.0
                )
                if sel.size:
                    self._epochs_costed += int(sel.size)
                    per_epoch = (t1 - t0) / sel.size
                    if np.isfinite(self._cost_per_epoch):
                        # A block the machine interrupted (another process, the garbage
                        # collector) counts at most twice the current estimate: one such
                        # block must not double the step, a lasting rise still shows.
                        per_epoch = min(per_epoch, SPIKE_CLIP * self._cost_per_epoch)
                    self._cost_per_epoch = _ewma(self._cost_per_epoch, per_epoch, sel.size / 64.0)
                    marginal = self.opt.cost_per_epoch_s
                    if marginal is not None and marginal > 0:
                        # What the block cost beyond its epochs at the warm-up's marginal
                        # cost: the fixed cost of a block, which small blocks are made of.
                        cap = (SPIKE_CLIP * max(self._cost_per_block, marginal)
                               if np.isfinite(self._cost_per_block) else math.inf)  # fmt: skip
                        fixed = min(max(t1 - t0 - marginal * sel.size, 0.0), cap)
                        self._cost_per_block = _ewma(self._cost_per_block, fixed, 1.0 / 16.0)
                        self._blocks_since += 1
        if self.next >= st.n_ready and self.epochs_processed:
            self.caught_up = True
        return taken

    def _predicted(self, step: int) -> float:
        """Utilisation expected at frame step ``step``: the loop's own work plus the filter's.

        With the warm-up's marginal cost per epoch known (measured on large blocks), the
        filter's is that cost at one epoch per ``step`` frames plus the measured fixed cost
        of a block at the measured rate of blocks (at most one per epoch): at a slow
        sender the blocks are small, and a cost per epoch measured on them would count
        their fixed cost as if it grew with the epochs. Otherwise, the measured cost per
        processed epoch at one epoch per ``step`` frames.
        """
        speed = self._speed()
        assert speed is not None
        epochs_per_s = self.stream.frame_rate() * speed / step
        other = max(self._util - self._util_filter, 0.0)
        marginal = self.opt.cost_per_epoch_s
        if (
            marginal is not None
            and marginal > 0
            and np.isfinite(self._cost_per_block)
            and np.isfinite(self._block_rate)
        ):
            blocks = min(self._block_rate, epochs_per_s)
            return other + marginal * epochs_per_s + self._cost_per_block * blocks
        return other + self._cost_per_epoch * epochs_per_s

    def _speed(self) -> float | None:
        """The source's speed: measured when a source says, else the option (None: as
        fast as possible)."""
        if self.opt.speed is None:
            return None
        if self.speed_source is not None:
            measured = self.speed_source()
            if measured is not None:
                self.speed_measured = measured
        return self.speed_measured if self.speed_measured is not None else self.opt.speed

    def _block_s(self) -> float:
        """Work per block: ``block_s`` when paced, ten times that as fast as possible (the
        per-block overhead then matters, the latency not)."""
        return self.opt.block_s if self.opt.speed is not None else 10.0 * self.opt.block_s

    def note_load(self, busy_s: float, wall_s: float) -> None:
        """The source loop was busy ``busy_s`` of the last ``wall_s``: follow the utilisation.

        The utilisation is an exponential average (time constant ``util_tau_s``)
        of the busy fraction of the loop, and the filter's share of it. The
        load predicted at a frame step is the loop's other work plus the
        filter's measured cost per processed epoch at one epoch per step frames
        (the measured utilisation itself stays at 1 while a backlog is caught
        up, whatever the step). With ``adaptive``, when the load predicted at
        the current step exceeds ``util_high`` the step goes up to the smallest
        power of two predicted below ``util_target``; below ``util_low`` it
        halves, if the halved step is predicted below ``util_target`` too.
        Changes up wait ``util_tau_s`` after the last change, changes down
        ``hold_s``.
        """
        if wall_s <= 0:
            return
        # The start (model, first fit) is not load: it happens once.
        busy_s -= self._excluded_since
        wall_s -= self._excluded_since
        self._excluded_since = 0.0
        if wall_s <= 0:
            self._filter_since = 0.0
            return
        frac = min(max(busy_s / wall_s, 0.0), 1.0)
        self._block_rate = _ewma(self._block_rate, self._blocks_since / wall_s,
                                 min(1.0, wall_s / self.opt.util_tau_s))  # fmt: skip
        self._blocks_since = 0
        filt = min(self._filter_since / wall_s, frac)
        self._filter_since = 0.0
        w = min(1.0, wall_s / self.opt.util_tau_s)
        if not np.isfinite(self._util):
            self._util, self._util_filter = frac, filt
        else:
            self._util += w * (frac - self._util)
            self._util_filter += w * (filt - self._util_filter)
        now = self.clock()
        if (
            not self.opt.adaptive
            or self.opt.speed is None
            or not np.isfinite(self._cost_per_epoch)
            or self._epochs_costed < 16
        ):
            return
        since = now - self._last_change_wall
        old = self.step
        top = self.opt.max_frame_step
        # On the predicted load, not the measured one: catching up a backlog keeps the
        # loop busy whatever the step.
        load = self._predicted(self.step)
        if load > self.opt.util_high and self.step < top and since >= self.opt.util_tau_s:
            m = 2 * self.step
            while m < top and self._predicted(m) > self.opt.util_target:
                m *= 2
            m = min(m, top)
            # Where the fixed costs dominate a larger step hardly helps: the smallest
            # step predicted within 0.02 of the one chosen, and none if none helps.
            best = self._predicted(m)
            while m > 2 * self.step and self._predicted(m // 2) <= best + 0.02:
                m //= 2
            if load - self._predicted(m) > 0.02:
                self.step = m
        elif self.step > 1 and since >= self.opt.hold_s:
            half = self._predicted(self.step // 2)
            # A load of fixed costs never falls below util_low: halve also when the halved
            # step is predicted clearly below the target.
            if half < self.opt.util_target and (
                load < self.opt.util_low or half < self.opt.util_target - 0.05
            ):
                self.step //= 2
        if self.step != old:
            self._last_change_wall = now
            ep = self.stream.ep_t.view
            t = float(ep[max(self.next - 1, 0)]) if ep.size else float("nan")
            self.changes.append(StepChange(t, now, old, self.step, self._util))
        if (
            self.step >= top
            and self._predicted(top) > self.opt.util_high
            and not self.behind_warned
        ):
            self.behind_warned = True
            self.warnings.append(
                f"even at frame step {top} the filter is predicted busy "
                f"{100 * self._predicted(top):.0f} % of the time: it falls behind"
            )

    def _advance(self, sel: np.ndarray, frames: np.ndarray, first_block: bool) -> None:
        assert self.model is not None and self.stepper is not None
        idx = sel if first_block else np.concatenate([[self.prev], sel])
        win, prior, seg0 = self._window(idx)
        stp = self.stepper
        stp.k = 0 if first_block else 1
        stp.state[0] = max(self.hint - seg0, 0)
        # The estimate lines of the block, chosen before it runs: only their covariances
        # (and the last epoch's) are kept.
        rows, last_bin = self._output_rows(self.stream.ep_t.view[sel])
        try:
            res = stp.advance(win, prior, idx.shape[0], rows)
        except FilterDivergenceError as exc:
            if not self.opt.restart_on_divergence:
                raise
            self.restarts += 1
            self.warnings.append(f"{exc}; the filter restarts at the next epoch")
            self.stepper = None
            self.prev = -1
            return
        self.hint = int(stp.state[0]) + seg0
        self.prev = int(sel[-1])
        lay = self.model.state
        if lay.n_model:
            assert self._idx_diag is not None
            self.theta = res.x[-1, lay.lead : lay.cal].copy()
            var = res.p_packed[-1, self._idx_diag[lay.lead : lay.cal]]
            self.theta_sigma = np.sqrt(np.maximum(var, 0.0))
        self.epochs_processed += int(sel.size)
        self.nis.add(res.epoch_nis, res.epoch_m)
        status = res.sample_status
        taps = win.tap[int(win.first[0 if first_block else 1]) :]
        for key, code in (
            ("used", STATUS_USED),
            ("gated", STATUS_GATED),
            ("unusable", STATUS_UNUSABLE),
        ):
            cnt = self.samples[key]
            cnt += np.bincount(taps[status == code], minlength=cnt.shape[0])
        self._last_bin = last_bin
        self._outputs(res, sel, frames, win, first_block, rows)

    def _output_rows(self, t: FloatArray) -> tuple[np.ndarray, float]:
        """Which of the epochs at instants ``t`` get an estimate line (the first of every
        1/rate of shot time; all at rate 0), and the last time bin written."""
        if self.opt.output_rate_hz <= 0:
            return np.arange(t.shape[0]), self._last_bin
        bins = np.floor(t * self.opt.output_rate_hz)
        rows = []
        last = self._last_bin
        for r, b in enumerate(bins.tolist()):
            if b > last:
                rows.append(r)
                last = b
        return np.array(rows, dtype=np.int64), last

    def _outputs(
        self,
        res: FilterResult,
        sel: np.ndarray,
        frames: np.ndarray,
        win: SampleStream,
        first_block: bool,
        out: np.ndarray,
    ) -> None:
        assert self.model is not None and self._idx_lead is not None
        assert self._idx_diag is not None
        st = self.stream
        t = st.ep_t.view[sel]
        done = self.clock()
        waited = done - self.ready_wall.view[sel]
        self.latency.extend(waited)
        self.lat_ready.extend(self.ready_wall.view[sel])
        if self.to_wall is not None:
            to_wall = self.to_wall
            self.age.extend(done - np.array([to_wall(float(x)) for x in t]))
        if self.first_estimate_wall is not None and not self.late_warned:
            counted = self.ready_wall.view[sel] >= self.first_estimate_wall
            if counted.any() and float(waited[counted].max()) > self.opt.max_lag_s:
                i = int(np.argmax(np.where(counted, waited, -np.inf)))
                self.late_warned = True
                self.warnings.append(
                    f"fell behind: the epoch at t = {float(t[i]):.4f} s waited "
                    f"{1e3 * float(waited[i]):.1f} ms for the filter (more than "
                    f"{1e3 * self.opt.max_lag_s:.0f} ms)"
                )
        if self.first_estimate_wall is None:
            self.first_estimate_wall = done
        if out.size == 0:
            return
        lay = self.model.state
        cal = lay.cal  # the tap calibration follows the lead and any model states
        x = res.x[out]
        p_lead = res.p_packed[out][:, self._idx_lead]
        off = 0 if first_block else 1
        est = _flight(lay, x, win.sound_speed_m_s[off + out], p_lead)
        sig = est.sigma
        var = res.p_packed[out][:, self._idx_diag[cal:]]
        gsig = np.sqrt(np.maximum(var, 0.0))
        n = lay.n_taps
        frame_no = frames[out]
        t_frame = st.frame_start(frame_no)
        cols = self.columns()
        # Python numbers a column at a time (tolist), not an element at a time; every tap's
        # (scale, sigma, bias, sigma) interleaved in column order by one stack.
        c_t = t[out].tolist()
        c_frame = frame_no.tolist()
        c_tf = t_frame.tolist()
        deg = np.degrees(est.x[:, 1:3]).tolist()
        deg_sig = np.degrees(sig[:, 1:3]).tolist()
        c_mach = est.x[:, 0].tolist()
        c_msig = sig[:, 0].tolist()
        c_m = res.epoch_m[out].tolist()
        c_nis = res.epoch_nis[out].tolist()
        c_ready = self.ready_wall.view[sel[out]].tolist()
        c_cal = (
            np.stack(
                [x[:, cal : cal + n], gsig[:, :n], x[:, cal + n : cal + 2 * n], gsig[:, n:]], 2
            )
            .reshape(out.shape[0], 4 * n)
            .tolist()
        )
        lower = 1 if self.sigma_limits else 0
        c_dead = self._dead_at(c_t)
        for i in range(out.shape[0]):
            now = self.clock()
            head = [
                c_t[i],
                c_frame[i],
                c_tf[i],
                c_mach[i],
                c_msig[i],
                deg[i][0],
                deg_sig[i][0],
                deg[i][1],
                deg_sig[i][1],
                c_m[i],
                c_nis[i],
                self.step,
                1e3 * (now - c_ready[i]),
                None if self.to_wall is None else 1e3 * (now - self.to_wall(c_t[i])),
                lower,
                c_dead[i],
            ]
            row: dict[str, Any] = dict(zip(cols, head + c_cal[i], strict=True))
            self.last_row = row
            self.rows_written += 1
            if self.emit is not None:
                self.emit(row)

    def _dead_at(self, t: list[float]) -> list[int]:
        """IMU inputs declared dead at each instant (0 without an IMU)."""
        imu = self.stream.imu
        if imu is None or not imu.dead:
            return [0] * len(t)
        tt = np.asarray(t)
        n = np.zeros(tt.shape[0], dtype=np.int64)
        for _name, t0, t1 in imu.dead:
            n += (tt >= t0) & (tt < (np.inf if t1 is None else t1))
        return n.tolist()

    @functools.cached_property
    def sigma_limits(self) -> list[str]:
        """Why the filter's sigmas are a lower bound of its errors (empty: they are not).

        What the causal filter leaves out, measured (docs/replay.md, Limits): the
        single pass's first linearisation, always; the transducers' static error,
        taken as white noise, when the shot's calibration has one. A property of the
        shot's metadata: found once, not for every block of estimate lines.
        """
        out = [LIMIT_LINEARISATION]
        meta = self.stream.skeleton.meta
        bounds = meta.calibration.static_error_bounds(meta.layout.full_scale_pa)
        if np.any(np.asarray(bounds, dtype=float) > 0):
            out.append(LIMIT_STATIC_ERROR)
        return out

    # --- the end --------------------------------------------------------------------------

    def _model_report(self) -> dict[str, Any] | None:
        """The pressure-model parameters estimated in flight, at the last processed epoch."""
        if self.model is None or not self.model.state.n_model:
            return None
        lay = self.model.state
        mach, prior_sigma = model_parameter_table(self.model)
        knots = [float(m) if np.isfinite(m) else None for m in mach]
        prior = [float(v) for v in prior_sigma]
        have = self.theta.shape[0] == lay.n_model
        return {
            "parameters": lay.names()[lay.lead : lay.cal],
            "mach": knots,
            "estimate": [float(v) for v in self.theta] if have else None,
            "sigma": [float(v) for v in self.theta_sigma] if have else None,
            "prior_sigma": prior,
        }

    @property
    def cost_per_epoch(self) -> float:
        """Moving average of the filter's wall time per processed epoch (s; nan before)."""
        return self._cost_per_epoch

    @property
    def epochs_costed(self) -> int:
        """Epochs the cost per epoch was measured on (the start's block excluded)."""
        return self._epochs_costed

    @property
    def utilisation(self) -> float:
        """Moving average of the source loop's busy fraction (nan before it is measured)."""
        return self._util

    def report(self, wall_s: float, data_s: float) -> dict[str, Any]:
        """Throughput, latency, keeping up, degraded mode, sample counts."""
        n_samples = int(sum(int(v.sum()) for v in self.samples.values()))
        lat = 1e3 * self.latency.view
        age = 1e3 * self.age.view
        # Epochs that became ready before the first estimate waited for the model and the
        # filter's start (reported apart); all later ones count for keeping up.
        t_first = self.first_estimate_wall if self.first_estimate_wall is not None else np.inf
        steady = self.lat_ready.view >= t_first
        taps = self.stream.layout.tap_ids
        lag = float(lat[steady].max()) / 1e3 if steady.any() else 0.0
        start = lat[~steady]
        kept_up = bool(lag <= self.opt.max_lag_s)
        nis = self.nis.statistics()
        lo, hi = allowed_interval(nis, self.static_excess)
        # Innovations outside the band the noise model allows: warned, as offline.
        label = f"causal {self.opt.method.upper()}"
        warnings = [*self.warnings, *(nis_notes(nis, lo, hi, label) if self.nis.epochs else [])]
        dropped = self.stream.rows_out_of_order
        warnings += [
            f"{n} rows of table {table} dropped: some of their times were not after the row "
            "before (times running backwards, or not finite)"
            for table, n in sorted(dropped.items())
        ]
        dead = self.stream.imu.dead if self.stream.imu is not None else []
        warnings += [
            f"IMU input {name} silent from t = {t0:.4f} s"
            + (f" to {t1:.4f} s" if t1 is not None else "")
            + ": declared dead (held at its last value, a quarter of its range as noise)"
            for name, t0, t1 in dead
        ]
        first = (
            None
            if self.first_estimate_wall is None or self.ready_wall.view.size == 0
            else 1e3 * (self.first_estimate_wall - float(self.ready_wall.view[0]))
        )
        return {
            "method": self.opt.method,
            "process_model": None
            if self.model is None
            else ("imu" if self.stream.imu is not None else "ncr"),
            "process_model_changes": self.model_changes,
            "speed": self.opt.speed,
            "sender_speed_measured": self.speed_measured,
            "frames": self.next,
            "epochs_processed": self.epochs_processed,
            "frames_skipped": self.frames_skipped,
            "start_frames_skipped": self.start_skipped,
            "filter_restarts": self.restarts,
            "rows_written": self.rows_written,
            "pressure_samples": n_samples,
            "samples_used": int(self.samples["used"].sum()),
            "samples_gated": int(self.samples["gated"].sum()),
            "samples_unusable": int(self.samples["unusable"].sum()),
            "samples_skipped": int(self.samples["skipped"].sum()),
            "samples_by_tap": {
                tap: {k: int(v[j]) for k, v in self.samples.items()} for j, tap in enumerate(taps)
            },
            "wall_s": wall_s,
            "data_s": data_s,
            "filter_busy_s": self.busy_s,
            "samples_per_s": n_samples / wall_s if wall_s > 0 else None,
            "filter_samples_per_s": n_samples / self.busy_s if self.busy_s > 0 else None,
            "real_time_multiple": data_s / wall_s if wall_s > 0 else None,
            "real_time_multiple_after_start": data_s / (wall_s - self.start_s)
            if wall_s > self.start_s
            else None,
            "filter_real_time_multiple": data_s / self.busy_s if self.busy_s > 0 else None,
            "latency_ms": _percentiles(lat[steady]),
            "age_ms": _percentiles(age[steady[: age.size]]) if age.size else None,
            # Over every estimate, the start-up burst included (age_ms is the steady state).
            "age_max_ms": float(age.max()) if age.size else None,
            "startup": {
                "model_and_first_fit_ms": 1e3 * self.start_s,
                "first_estimate_ms": first,
                "epochs_before_the_first_estimate": int(start.size),
                "latency_max_ms": float(start.max()) if start.size else None,
            },
            "utilisation": None if not np.isfinite(self._util) else float(self._util),
            "max_lag_ms": 1e3 * lag,
            "max_lag_allowed_ms": 1e3 * self.opt.max_lag_s,
            "kept_up": kept_up,
            "model_error": self._model_report(),
            "sigma_lower_bound": self.sigma_limits,
            "frame_step_initial": self.step_initial,
            "frame_step_final": self.step,
            "frames_by_step": {str(k): v for k, v in sorted(self.step_frames.items())},
            "step_changes": [dataclasses.asdict(c) for c in self.changes],
            "rows_out_of_time_order": dict(sorted(dropped.items())),
            "imu_inputs_dead": [
                {"input": name, "from_t_s": t0, "to_t_s": t1} for name, t0, t1 in dead
            ],
            "nis": nis,
            "nis_allowed": {
                "nis_per_dof_interval": [lo, hi],
                "static_error_share": self.static_excess,
            },
            "warnings": warnings,
            "notes": self.notes,
        }


__all__ = ["RealtimeEstimator", "RealtimeOptions", "StepChange", "mach_prior_sigma"]
