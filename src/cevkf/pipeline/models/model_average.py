"""Averaging over the models of which pressure-model parameter groups are real (epsilon,
the stagnation-point shift, the shapes): each model's evidence, the averaged parameters
and their responses. Used by :func:`cevkf.pipeline.models.model_error.decide`.
"""

from __future__ import annotations

import numpy as np

from cevkf.core.types import FloatArray


def widened(post: FloatArray, prior_cov: FloatArray, noise_factor: float) -> FloatArray:
    """A posterior covariance with its noise part scaled by ``noise_factor``.

    ``P = (P0^-1 + I)^-1`` of a zero-mean a priori ``P0`` and the data's information
    ``I``; the noise reaches the estimate as ``P I P = P - P P0^-1 P``. Noise whose
    low-frequency level exceeds the white one the estimators assume
    (:func:`quantisation_factor`) scales that part: ``P + (f - 1) (P - P P0^-1 P)``.
    A parameter without a priori (an infinite variance) is all noise part. Where
    ``post`` exceeds the a priori (consider covariance added to it) the noise part's
    negative directions are dropped, so the result is never below ``post``.
    """
    if noise_factor <= 1.0 or post.size == 0:
        return post
    finite = np.all(np.isfinite(prior_cov))
    data = post - post @ np.linalg.solve(prior_cov, post) if finite else post
    # A covariance beyond its a priori in some direction (a held parameter's uncertainty
    # considered in it) is not a posterior there: no noise part to widen (the formula's
    # negative part clipped; it would otherwise subtract).
    w, v = np.linalg.eigh(0.5 * (data + data.T))
    data = (v * np.maximum(w, 0.0)) @ v.T
    out: FloatArray = post + (noise_factor - 1.0) * data
    return out


def parameter_groups(names: tuple[str, ...]) -> list[np.ndarray]:
    """Indices of the parameter groups a model includes or leaves out together.

    The FADS epsilon knots are one group (one departure from the table, in Mach),
    the stagnation-point shift another, the shape coefficients a third.
    """
    return [g for _, g in _named_groups(names)]


def _group_of(name: str) -> str:
    if name == "stagnation_shift":
        return "stagnation_shift"
    if name.startswith("nose_level_"):
        return "nose_level"
    return "shape" if name.startswith("model_shape_") else "epsilon"


def _named_groups(names: tuple[str, ...]) -> list[tuple[str, np.ndarray]]:
    """The groups of :func:`parameter_groups` with their names (epsilon, shift, shape)."""
    out = []
    for group in ("epsilon", "stagnation_shift", "shape", "nose_level"):
        idx = np.array([i for i, n in enumerate(names) if _group_of(n) == group], dtype=int)
        if idx.size:
            out.append((group, idx))
    return out


def _group_names(names: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(g for g, _ in _named_groups(names))


def _models(n_groups: int) -> list[tuple[bool, ...]]:
    """Every model: which groups it includes (the first is the table, the last the full one)."""
    return [tuple(bool(k >> g & 1) for g in range(n_groups)) for k in range(2**n_groups)]


def model_weights(
    est: FloatArray,
    post: FloatArray,
    prior: FloatArray,
    extra: FloatArray,
    noise_factor: float,
    groups: list[np.ndarray],
) -> FloatArray:
    """Posterior probabilities of the models that include or leave out each group.

    With the data's information ``I = P^-1 - P0^-1`` the estimate is
    ``theta_hat = A theta + n``, ``A = I - P P0^-1``, ``n ~ N(0, P I P)`` (the
    noise's part, widened for the quantisation, plus the static error's
    ``extra``: the correction test's spread). A model that includes the groups
    ``J`` has ``theta_J ~ N(0, P0_J)`` and the rest zero, so under it
    ``theta_hat ~ N(0, S + A_J P0_J A_J^T)``: the models' evidence, compared in
    the directions the data inform (those of the test), with equal a priori
    probabilities. The Occam factor of a wide a priori favours the table when
    the estimate is within noise; a real departure, even one the 1 % test does
    not find, takes most of the weight.
    """
    m = est.shape[0]
    spread = widened(post, prior, noise_factor) - post @ np.linalg.solve(prior, post) + extra
    spread = 0.5 * (spread + spread.T)
    w, v = np.linalg.eigh(spread)
    keep = w > 1e-9 * max(float(w.max()), 0.0)
    models = _models(len(groups))
    if not np.any(keep):
        out = np.zeros(len(models))
        out[-1] = 1.0
        return out
    basis = v[:, keep]
    z = basis.T @ est
    a = np.eye(m) - np.linalg.solve(prior, post).T  # I - P P0^-1 (both symmetric)
    logs = []
    for inc in models:
        chosen = [g for g, on in zip(groups, inc, strict=True) if on]
        sel = np.concatenate(chosen) if chosen else np.zeros(0, dtype=int)
        c = spread.copy()
        if sel.size:
            a_j = a[:, sel]
            c = c + a_j @ prior[np.ix_(sel, sel)] @ a_j.T
        cz = basis.T @ c @ basis
        cz = 0.5 * (cz + cz.T)
        lower = np.linalg.cholesky(cz)
        y = np.linalg.solve(lower, z)
        logs.append(-0.5 * float(y @ y) - float(np.sum(np.log(np.diag(lower)))))
    lg = np.array(logs)
    out_w = np.exp(lg - lg.max())
    res: FloatArray = out_w / out_w.sum()
    return res


def averaged_parameters(
    est: FloatArray, post: FloatArray, groups: list[np.ndarray], weights: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Mean and covariance of the parameters averaged over the models.

    Under the model that leaves out the groups ``L`` the parameters are the
    run's posterior conditioned on ``theta_L = 0`` (exact: holding is
    conditioning), mean ``mu`` and covariance ``Sigma``; the mixture has mean
    ``sum w mu`` and covariance ``sum w (Sigma + (mu - mean)(mu - mean)^T)``.
    :func:`decide` holds the parameters at that mean (the flight is then the
    models' average, to first order in the parameters), but with the full model's
    posterior about its estimate, offset by the average's move, as the held
    value's covariance: the mixture's own covariance takes a left-out group as
    exactly zero, which the a priori does not say. The full model alone (weight
    1) leaves the run as it is either way.
    """
    m = est.shape[0]
    means, covs = [], []
    for inc in _models(len(groups)):
        out = [g for g, on in zip(groups, inc, strict=True) if not on]
        if not out:
            means.append(est.copy())
            covs.append(post.copy())
            continue
        o = np.concatenate(out)
        gain = np.linalg.solve(post[np.ix_(o, o)], post[o, :]).T  # P[:, o] P[o, o]^-1
        mu = est - gain @ est[o]
        sig = post - gain @ post[o, :]
        mu[o] = 0.0
        sig[o, :] = 0.0
        sig[:, o] = 0.0
        means.append(mu)
        covs.append(0.5 * (sig + sig.T))
    mean = np.sum([w * mu for w, mu in zip(weights, means, strict=True)], axis=0)
    cov = np.zeros((m, m))
    for w, mu, sig in zip(weights, means, covs, strict=True):
        d = mu - mean
        cov += w * (sig + np.outer(d, d))
    return mean, 0.5 * (cov + cov.T)


def averaged_response(
    post: FloatArray, groups: list[np.ndarray], weights: FloatArray
) -> FloatArray:
    """``d mean / d estimate`` of :func:`averaged_parameters` with the weights fixed.

    Each model's mean is linear in the estimate, ``mu = (I - P[:, o] P[o, o]^-1 E_o^T)
    theta_hat`` with its rows ``o`` zero, so the average's is ``sum w`` of those maps.
    """
    m = post.shape[0]
    out = np.zeros((m, m))
    for w, inc in zip(weights, _models(len(groups)), strict=True):
        left = [g for g, on in zip(groups, inc, strict=True) if not on]
        a = np.eye(m)
        if left:
            o = np.concatenate(left)
            a[:, o] -= np.linalg.solve(post[np.ix_(o, o)], post[o, :]).T
            a[o, :] = 0.0
        out += w * a
    return out
