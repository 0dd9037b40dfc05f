"""Small dense linear algebra helpers: batched Cholesky solves, never an explicit inverse."""

from __future__ import annotations

import numpy as np

from cevkf.core.types import FloatArray


def batched_cholesky(m: FloatArray) -> tuple[FloatArray, np.ndarray]:
    """Cholesky factors of a stack of symmetric matrices ``(N, k, k)``.

    Returns
    -------
    L : ndarray (N, k, k)
        Lower factors; identity where the matrix is not positive definite.
    ok : ndarray of bool (N,)
        Which matrices were positive definite.
    """
    sym = 0.5 * (m + np.swapaxes(m, -1, -2))
    try:
        chol = np.asarray(np.linalg.cholesky(sym), dtype=float)
        return chol, np.ones(m.shape[0], dtype=bool)
    except np.linalg.LinAlgError:
        pass
    ok = np.all(np.linalg.eigvalsh(sym) > 0.0, axis=-1)
    safe = np.where(ok[:, None, None], sym, np.eye(m.shape[-1]))
    return np.asarray(np.linalg.cholesky(safe), dtype=float), np.asarray(ok, dtype=bool)


def batched_cho_solve(chol: FloatArray, b: FloatArray) -> FloatArray:
    """Solve ``(L L^T) x = b`` for stacks: ``L`` (N, k, k), ``b`` (N, k) or (N, k, m)."""
    vec = b.ndim == 2
    rhs = b[..., None] if vec else b
    k = chol.shape[-1]
    y = np.empty_like(rhs, dtype=float)
    for i in range(k):  # forward substitution, vectorised over the stack
        acc = rhs[:, i, :] - np.einsum("nj,njm->nm", chol[:, i, :i], y[:, :i, :])
        y[:, i, :] = acc / chol[:, i, i, None]
    x = np.empty_like(y)
    for i in range(k - 1, -1, -1):  # back substitution with L^T
        acc = y[:, i, :] - np.einsum("nj,njm->nm", chol[:, i + 1 :, i], x[:, i + 1 :, :])
        x[:, i, :] = acc / chol[:, i, i, None]
    return x[..., 0] if vec else x
