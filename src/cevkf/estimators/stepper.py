"""The compiled EKF or UKF driven a block of epochs at a time, its state carried
between blocks: what the live filter runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from cevkf.core.types import FloatArray
from cevkf.estimators.batch import Prior
from cevkf.estimators.filtermodel import (
    FilterModel,
    ForwardOutputs,
    kernel_inputs,
)
from cevkf.estimators.initial import initial_prior
from cevkf.estimators.results import FilterResult
from cevkf.estimators.sequential import _check_state, _forward
from cevkf.estimators.stream import SampleStream


@dataclass
class Stepper:
    """Drive the compiled EKF or UKF a block of epochs at a time (live replay).

    ``advance(k1)`` processes epochs up to ``k1`` (exclusive) of ``stream``,
    which may grow between calls as telemetry arrives; the state is carried
    in between. Create it with :meth:`start`.

    With ``reuse_outputs`` the arrays of the result are the stepper's own,
    overwritten by the next :meth:`advance` (copy what is kept): a block then
    allocates nothing, which spares a live run the cost of touching fresh
    memory for every block (a page fault per 4 KiB, more than the filter's
    own work on some machines). With ``lean`` the result has no predicted
    means, transitions or process noises (zero rows: no smoother can follow)
    and covariances only at the epochs :meth:`advance` is asked for (and the
    last one): :class:`~cevkf.estimators.filtermodel.ForwardOutputs`.
    """

    model: FilterModel
    method: str
    x: FloatArray
    p: FloatArray
    k: int = 0
    state: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=np.int64))
    reuse_outputs: bool = False
    lean: bool = False
    _out: ForwardOutputs | None = field(default=None, repr=False)

    @classmethod
    def start(
        cls,
        model: FilterModel,
        stream: SampleStream,
        prior: Prior,
        method: str = "ekf",
        *,
        reuse_outputs: bool = False,
        lean: bool = False,
    ) -> Stepper:
        """A stepper positioned before the first epoch."""
        x0, p0 = initial_prior(model, stream, prior)
        return cls(model, method, x0.copy(), p0.copy(), reuse_outputs=reuse_outputs, lean=lean)

    def _outputs(self, kk: int, ns: int) -> ForwardOutputs:
        """Outputs for ``kk`` epochs and ``ns`` samples: new, or the kept ones (cleared as
        :meth:`ForwardOutputs.allocate` leaves them) when they are large enough."""
        st = self.model.state
        if not self.reuse_outputs:
            return ForwardOutputs.allocate(kk, st.n, st.lead, ns, self.method, lean=self.lean)
        buf = self._out
        if buf is None or buf.x.shape[0] < kk or buf.s_nis.shape[0] < ns:
            k_cap = kk if buf is None else max(kk, buf.x.shape[0])
            s_cap = ns if buf is None else max(ns, buf.s_nis.shape[0])
            buf = self._out = ForwardOutputs.allocate(
                k_cap, st.n, st.lead, s_cap, self.method, lean=self.lean
            )
        out = ForwardOutputs(
            buf.x[:kk], buf.p[:kk], buf.xpred[:kk], buf.f[:kk], buf.q[:kk],
            buf.s_nis[:ns], buf.s_status[:ns], buf.ep_nis[:kk], buf.ep_m[:kk],
            buf.p_keep[:kk],
        )  # fmt: skip
        out.p_keep.fill(False)
        out.f[:1] = 0.0
        out.q[:1] = 0.0
        out.s_nis.fill(np.nan)
        out.s_status.fill(1)
        out.ep_nis.fill(0.0)
        out.ep_m.fill(0)
        return out

    def advance(
        self, stream: SampleStream, prior: Prior, k1: int, p_rows: np.ndarray | None = None
    ) -> FilterResult:
        """Process epochs ``self.k .. k1 - 1``; returns their filtered estimates.

        ``p_rows`` (lean steppers): the rows of the result (epoch minus
        ``self.k``) whose covariance is wanted; the last row's always is.
        """
        k0 = self.k
        if k1 <= k0:
            raise ValueError("nothing to advance")
        t0 = time.perf_counter()
        ki = kernel_inputs(self.model, stream, prior)
        st = self.model.state
        # Epoch outputs for this block only (rows k - k0); sample outputs by sample.
        out = self._outputs(k1 - k0, stream.n_samples)
        if self.lean:
            if p_rows is not None:
                out.p_keep[p_rows] = True
            out.p_keep[-1] = True
        self.state[3] = k0
        _forward(self.model, self.method, ki, self.x, self.p, k0, k1, None, out, self.state)
        _check_state(self.state, ki.ep_t, self.method.upper())
        self.k = k1
        a, b = int(stream.first[k0]), int(stream.first[k1])
        return FilterResult(
            self.method, "compiled", st, stream.epoch_t_s[k0:k1], out.x, out.p, out.xpred,
            out.f, out.q, out.s_nis[a:b], out.s_status[a:b], out.ep_nis, out.ep_m,
            time.perf_counter() - t0,
        )  # fmt: skip
