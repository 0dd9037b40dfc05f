"""The block-arrow normal equations: per-instant reduction kernels, the global step and
the back-substitution."""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
from scipy.linalg import cho_factor, cho_solve

from cevkf.core.linalg import chol3, chol3_inverse, chol3_solve
from cevkf.core.types import FloatArray


@dataclass(frozen=True)
class _Step:
    dg: FloatArray
    dx: FloatArray
    cov_g: FloatArray
    cov_x: FloatArray
    v: FloatArray  # (N, 3, n) N_t^-1 w_i B_i: the bias columns of the gain
    p: FloatArray  # (N, n) model pressure: the scale columns are P_i v_i
    # Model parameters (none: m = 0): their step, covariances with g and themselves, the
    # per-instant gain N_t^-1 B^T W E (N, 3, m) and Cov(x_t, theta) (N, 3, m).
    dtheta: FloatArray = field(default_factory=lambda: np.zeros(0))
    cov_gt: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    cov_t: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    vf: FloatArray = field(default_factory=lambda: np.zeros((0, 3, 0)))
    cov_xt: FloatArray = field(default_factory=lambda: np.zeros((0, 3, 0)))

    @property
    def gain(self) -> FloatArray:
        """``K_t = N_t^-1 B^T W A``, (N, 3, 2n): ``dx_t = N_t^-1 rho_t - K_t dg``."""
        out: FloatArray = np.concatenate([self.v * self.p[:, None, :], self.v], axis=2)
        return out


# Instants per chunk of the compiled block-arrow kernels: the chunks (not the
# threads) fix the order of the sums, so results do not depend on the thread count.
_CHUNK = 256


_MAX_CHUNKS = 64


def _n_chunks(n_inst: int) -> int:
    return max(1, min(n_inst // _CHUNK, _MAX_CHUNKS))


@numba.njit(cache=True)
def _arrow_reduce_chunk(
    lo: int,
    hi: int,
    p: FloatArray,
    jac: FloatArray,
    w: FloatArray,
    r: FloatArray,
    x_info: FloatArray,
    x_dev: FloatArray,
    vout: FloatArray,
    n_rho: FloatArray,
    n_inv: FloatArray,
    ok: np.ndarray,
    s_acc: FloatArray,
    rhs_acc: FloatArray,
) -> None:
    """Instants ``lo:hi`` of :func:`_arrow_reduce_kernel`; sums go to ``s_acc``, ``rhs_acc``.

    With ``u_i = w_i B_i`` (the bias row of ``C_t = A^T W B``; the scale row is
    ``P_i u_i``) and ``v_i = N_t^-1 u_i``, the instant's share of the reduced
    matrix is ``-P_i P_j u_i.v_j`` (scale-scale), ``-P_i u_i.v_j`` (scale-bias)
    and ``-u_i.v_j`` (bias-bias), plus the data terms of ``A^T W A``. Only the
    upper triangle of ``s_acc`` is accumulated.
    """
    n = p.shape[1]
    u = np.zeros((n, 3))
    v = np.zeros((n, 3))
    for t in range(lo, hi):
        a00 = x_info[t, 0]
        a11 = x_info[t, 1]
        a22 = x_info[t, 2]
        a10 = 0.0
        a20 = 0.0
        a21 = 0.0
        g0 = x_info[t, 0] * x_dev[t, 0]
        g1 = x_info[t, 1] * x_dev[t, 1]
        g2 = x_info[t, 2] * x_dev[t, 2]
        for i in range(n):
            wi = w[t, i]
            if wi == 0.0:
                u[i, 0] = 0.0
                u[i, 1] = 0.0
                u[i, 2] = 0.0
                continue
            b0 = jac[t, i, 0]
            b1 = jac[t, i, 1]
            b2 = jac[t, i, 2]
            u0 = wi * b0
            u1 = wi * b1
            u2 = wi * b2
            u[i, 0] = u0
            u[i, 1] = u1
            u[i, 2] = u2
            a00 += u0 * b0
            a10 += u1 * b0
            a11 += u1 * b1
            a20 += u2 * b0
            a21 += u2 * b1
            a22 += u2 * b2
            ri = r[t, i]
            pi = p[t, i]
            g0 += u0 * ri
            g1 += u1 * ri
            g2 += u2 * ri
            wp = wi * pi
            s_acc[i, i] += wp * pi
            s_acc[i, n + i] += wp
            s_acc[n + i, n + i] += wi
            rhs_acc[i] += wp * ri
            rhs_acc[n + i] += wi * ri
        good, f = chol3(a00, a10, a11, a20, a21, a22)
        ok[t] = good
        if not good:
            continue
        c00, c10, c11, c20, c21, c22 = chol3_inverse(f)
        n_inv[t, 0, 0] = c00
        n_inv[t, 1, 0] = c10
        n_inv[t, 0, 1] = c10
        n_inv[t, 1, 1] = c11
        n_inv[t, 2, 0] = c20
        n_inv[t, 0, 2] = c20
        n_inv[t, 2, 1] = c21
        n_inv[t, 1, 2] = c21
        n_inv[t, 2, 2] = c22
        q0, q1, q2 = chol3_solve(f, g0, g1, g2)
        n_rho[t, 0] = q0
        n_rho[t, 1] = q1
        n_rho[t, 2] = q2
        for i in range(n):
            v0, v1, v2 = chol3_solve(f, u[i, 0], u[i, 1], u[i, 2])
            v[i, 0] = v0
            v[i, 1] = v1
            v[i, 2] = v2
            pi = p[t, i]
            vout[t, 0, i] = v0
            vout[t, 1, i] = v1
            vout[t, 2, i] = v2
            d = u[i, 0] * q0 + u[i, 1] * q1 + u[i, 2] * q2
            rhs_acc[i] -= pi * d
            rhs_acc[n + i] -= d
        for i in range(n):
            pi = p[t, i]
            for j in range(i, n):
                q = u[i, 0] * v[j, 0] + u[i, 1] * v[j, 1] + u[i, 2] * v[j, 2]
                pj = p[t, j]
                s_acc[i, j] -= pi * pj * q
                s_acc[n + i, n + j] -= q
                s_acc[i, n + j] -= pi * q
                if j > i:
                    s_acc[j, n + i] -= pj * q


@numba.njit(cache=True, parallel=True)
def _arrow_reduce_kernel(
    p: FloatArray,
    jac: FloatArray,
    w: FloatArray,
    r: FloatArray,
    x_info: FloatArray,
    x_dev: FloatArray,
    v: FloatArray,
    n_rho: FloatArray,
    n_inv: FloatArray,
    ok: np.ndarray,
    s_part: FloatArray,
    rhs_part: FloatArray,
) -> None:
    """Per-instant blocks and the chunks' shares of the reduced system (see :func:`arrow_step`).

    Writes ``v_i = N_t^-1 w_i B_i`` (N, 3, n) — the gain ``K_t = N_t^-1 C_t^T``
    is ``[P_i v_i, v_i]`` — ``N_t^-1 rho_t`` (N, 3), ``N_t^-1``
    (N, 3, 3) and ``ok`` (``N_t`` positive definite); ``s_part`` (chunks, 2n,
    2n) and ``rhs_part`` (chunks, 2n) receive each chunk's sums (zeroed here).
    """
    n_inst = p.shape[0]
    n_chunks = s_part.shape[0]
    for c in numba.prange(n_chunks):
        lo = c * n_inst // n_chunks
        hi = (c + 1) * n_inst // n_chunks
        s_part[c, :, :] = 0.0
        rhs_part[c, :] = 0.0
        _arrow_reduce_chunk(
            lo, hi, p, jac, w, r, x_info, x_dev, v, n_rho, n_inv, ok, s_part[c], rhs_part[c]
        )


@numba.njit(cache=True, parallel=True)
def _arrow_back_kernel(
    v: FloatArray,
    p: FloatArray,
    n_rho: FloatArray,
    n_inv: FloatArray,
    dg: FloatArray,
    cov_g: FloatArray,
    n_chunks: int,
    dx: FloatArray,
    cov_x: FloatArray,
) -> None:
    """Back-substitution ``dx_t = N_t^-1 rho_t - K_t dg``; ``Cov(x_t) = N_t^-1 + K_t Cov(g) K_t^T``.

    ``K_t = [P_i v_i, v_i]`` (3, 2n) from ``v`` (N, 3, n) and ``p`` (N, n) of
    :func:`_arrow_reduce_kernel`: with ``D_t = P Cov(g)[s, :] + Cov(g)[b, :]``
    (n, 2n), ``K_t Cov(g) = v_t D_t``.
    """
    n_inst, n = p.shape
    m = 2 * n
    for c in numba.prange(n_chunks):
        lo = c * n_inst // n_chunks
        hi = (c + 1) * n_inst // n_chunks
        d = np.empty((n, m))
        tmp = np.empty((3, m))
        for t in range(lo, hi):
            for i in range(n):
                pi = p[t, i]
                for col in range(m):
                    d[i, col] = pi * cov_g[i, col] + cov_g[n + i, col]
            for k in range(3):
                acc = n_rho[t, k]
                for col in range(m):
                    tmp[k, col] = 0.0
                for i in range(n):
                    vki = v[t, k, i]
                    acc -= vki * (p[t, i] * dg[i] + dg[n + i])
                    for col in range(m):
                        tmp[k, col] += vki * d[i, col]
                dx[t, k] = acc
            # (K Cov(g) K^T)[k, q] = tmp_k . K_q with K_q = [P v_q, v_q].
            for k in range(3):
                for q in range(k, 3):
                    s = 0.0
                    for i in range(n):
                        pi = p[t, i]
                        s += (tmp[k, i] * pi + tmp[k, n + i]) * v[t, q, i]
                        s += (tmp[q, i] * pi + tmp[q, n + i]) * v[t, k, i]
                    e = 0.5 * (n_inv[t, k, q] + n_inv[t, q, k]) + 0.5 * s
                    cov_x[t, k, q] = e
                    cov_x[t, q, k] = e


def arrow_step(
    lin_p: FloatArray,
    lin_b: FloatArray,
    w: FloatArray,
    r: FloatArray,
    x: FloatArray,
    g: FloatArray,
    x_info: FloatArray,
    x_mean: FloatArray,
    g_info: FloatArray,
    g_mean: FloatArray,
    free_g: np.ndarray,
    lin_e: FloatArray | None = None,
    theta: FloatArray | None = None,
    theta_info: FloatArray | None = None,
) -> _Step:
    """One Gauss-Newton step of the block-arrow normal equations by back-substitution.

    Parameters
    ----------
    lin_p : (N, n)
        ``dh/ds`` = model pressure.
    lin_b : (N, n, 3)
        ``dh/dx``.
    w : (N, n)
        Weights ``1/sigma^2``.
    r : (N, n)
        Residuals ``y - h``.
    x, g : current estimates; ``x_info`` (N, 3), ``g_info`` (2n,) or (2n, 2n) prior
        information (zeros for none) with means ``x_mean``, ``g_mean``.
    free_g : bool (2n,)
        Global parameters that are estimated; the others stay fixed.
    lin_e : (N, n, m), optional
        ``dh/dtheta`` of ``m`` pressure-model parameters, estimated as further
        globals about the current ``theta`` with a zero-mean a priori of
        information ``theta_info`` (m,). Their rows and columns of the reduced
        matrix are dense (every instant informs them): ``E^T W E - F^T N^-1 F``
        with ``F = B^T W E``, and across to the scales and biases
        ``A^T W E - A^T W B N^-1 F``; in the back-substitution
        ``dx_t -= N_t^-1 F_t dtheta``.

    Returns
    -------
    _Step
        Increments and the covariances of the linearised problem.
    """
    n_inst, n = lin_p.shape
    m = 2 * n
    pc = np.ascontiguousarray(lin_p, dtype=float)
    v = np.empty((n_inst, 3, n))
    n_rho = np.empty((n_inst, 3))
    n_inv = np.empty((n_inst, 3, 3))
    ok = np.zeros(n_inst, dtype=bool)
    n_chunks = _n_chunks(n_inst)
    s_part = np.empty((n_chunks, m, m))
    rhs_part = np.empty((n_chunks, m))
    _arrow_reduce_kernel(
        pc,
        np.ascontiguousarray(lin_b, dtype=float),
        np.ascontiguousarray(w, dtype=float),
        np.ascontiguousarray(r, dtype=float),
        np.ascontiguousarray(x_info, dtype=float),
        np.ascontiguousarray(x_mean - x, dtype=float),
        v,
        n_rho,
        n_inv,
        ok,
        s_part,
        rhs_part,
    )
    if not ok.all():
        raise np.linalg.LinAlgError(f"{int((~ok).sum())} instants have a singular local block")
    # Reduced matrix S (upper triangle accumulated) and right-hand side, summed over
    # the chunks in a fixed order.
    upper = s_part.sum(axis=0)
    g_mat = g_info if g_info.ndim == 2 else np.diag(g_info)
    s_mat = np.triu(upper) + np.triu(upper, 1).T + g_mat
    rhs = rhs_part.sum(axis=0) + g_mat @ (g_mean - g)
    fi = np.flatnonzero(free_g)
    dg = np.zeros(m)
    cov_g = np.zeros((m, m))
    if lin_e is not None and lin_e.shape[2] > 0:
        assert theta is not None and theta_info is not None
        return _theta_step(s_mat, rhs, fi, v, pc, n_rho, n_inv, n_chunks, lin_b, lin_e, w, r,
                           theta, theta_info)  # fmt: skip
    if fi.size:
        sub = 0.5 * (s_mat[np.ix_(fi, fi)] + s_mat[np.ix_(fi, fi)].T)
        factor = cho_factor(sub, lower=True)
        dg[fi] = cho_solve(factor, rhs[fi])
        cov_g[np.ix_(fi, fi)] = cho_solve(factor, np.eye(fi.size))
    # dx_t = N^-1 rho_t - K_t dg and Cov(x_t) = N_t^-1 + K_t Cov(g) K_t^T, K = N^-1 C^T.
    dx = np.empty((n_inst, 3))
    cov_x = np.empty((n_inst, 3, 3))
    _arrow_back_kernel(v, pc, n_rho, n_inv, dg, np.ascontiguousarray(cov_g), n_chunks, dx, cov_x)
    return _Step(dg, dx, cov_g, cov_x, v, pc)


def _theta_step(
    s_mat: FloatArray,
    rhs: FloatArray,
    fi: np.ndarray,
    v: FloatArray,
    pc: FloatArray,
    n_rho: FloatArray,
    n_inv: FloatArray,
    n_chunks: int,
    lin_b: FloatArray,
    e: FloatArray,
    w: FloatArray,
    r: FloatArray,
    theta: FloatArray,
    theta_info: FloatArray,
) -> _Step:
    """:func:`arrow_step` with model parameters: the reduced system grows by ``m`` dense rows."""
    n_inst, n = pc.shape
    m2, mt = 2 * n, e.shape[2]
    f = np.einsum("tnk,tn,tnm->tkm", lin_b, w, e, optimize=True)  # B^T W E
    vf = np.einsum("tkn,tnm->tkm", v, e, optimize=True)  # N^-1 F (v = N^-1 w B)
    we = w[..., None] * e
    uvf = np.einsum("tnk,tkm->tnm", w[..., None] * lin_b, vf, optimize=True)
    s_bt = np.sum(we - uvf, axis=0)  # (n, m): bias rows
    s_st = np.einsum("tn,tnm->nm", pc, we - uvf, optimize=True)  # scale rows
    s_gt = np.concatenate([s_st, s_bt])
    s_tt = np.einsum("tnm,tnq->mq", we, e, optimize=True)
    s_tt -= np.einsum("tkm,tkq->mq", f, vf, optimize=True)
    s_tt += np.diag(theta_info)
    rhs_t = np.einsum("tnm,tn->m", we, r) - np.einsum("tkm,tk->m", f, n_rho) - theta_info * theta
    nf = fi.size
    big = np.empty((nf + mt, nf + mt))
    big[:nf, :nf] = s_mat[np.ix_(fi, fi)]
    big[:nf, nf:] = s_gt[fi]
    big[nf:, :nf] = s_gt[fi].T
    big[nf:, nf:] = s_tt
    big = 0.5 * (big + big.T)
    factor = cho_factor(big, lower=True)
    sol = cho_solve(factor, np.concatenate([rhs[fi], rhs_t]))
    cov = cho_solve(factor, np.eye(nf + mt))
    dg = np.zeros(m2)
    cov_g = np.zeros((m2, m2))
    cov_gt = np.zeros((m2, mt))
    dg[fi] = sol[:nf]
    dtheta = sol[nf:]
    cov_g[np.ix_(fi, fi)] = cov[:nf, :nf]
    cov_gt[fi] = cov[:nf, nf:]
    cov_t = 0.5 * (cov[nf:, nf:] + cov[nf:, nf:].T)
    dx = np.empty((n_inst, 3))
    cov_x = np.empty((n_inst, 3, 3))
    _arrow_back_kernel(v, pc, n_rho, n_inv, dg, np.ascontiguousarray(cov_g), n_chunks, dx, cov_x)
    # dx_t = N^-1 rho - K dg - VF dtheta: the theta columns of the gain add their share.
    dx -= np.einsum("tkm,m->tk", vf, dtheta)
    kc = np.einsum("tki,ti,im->tkm", v, pc, cov_gt[:n], optimize=True)
    kc += np.einsum("tki,im->tkm", v, cov_gt[n:], optimize=True)  # K_t Cov(g, theta)
    cross = np.einsum("tkm,tqm->tkq", kc, vf, optimize=True)
    cov_x += cross + np.swapaxes(cross, 1, 2)
    cov_x += np.einsum("tkm,mq,tlq->tkl", vf, cov_t, vf, optimize=True)
    cov_xt = -(kc + np.einsum("tkm,mq->tkq", vf, cov_t))
    return _Step(dg, dx, cov_g, cov_x, v, pc, dtheta, cov_gt, cov_t, vf, cov_xt)
