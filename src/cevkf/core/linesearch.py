"""A line search for Gauss-Newton steps: the cost along the step, minimised by a parabola.

Shared by the batch estimator, the iterated smoother and the whole-trajectory
solution (:mod:`cevkf.estimators.trajectory`), so that all three accept a step
by the same rule.
"""

from __future__ import annotations

from collections.abc import Callable

# Relative precision of an evaluation of the cost (residuals of ~1e2 Pa of readings of
# ~1e5 Pa, summed over every sample), with a margin: a change within it is no change.
ROUNDING_COST = 1e-12
MAX_HALVINGS = 10


def line_search(
    f: Callable[[float], float], j0: float, band: float | None = None
) -> tuple[float, float]:
    """Step length ``t`` along a Gauss-Newton direction and the cost ``f(t)`` there.

    The cost along the direction is sampled at ``t = 1`` and ``1/2`` and the
    parabola through ``f(0), f(1/2), f(1)`` minimised (within ``[1/64, 2]``): in a
    weakly determined direction Gauss-Newton's curvature (``J^T J`` alone) can be
    far from the cost's, and the whole step then overshoots or falls short by a
    large factor, which plain halving corrects only one power of two at a time.
    The best point found is returned; if none lowers the cost beyond rounding,
    halving continues to ``2^-MAX_HALVINGS`` and ``(0, j0)`` is returned if that
    fails too. ``band``: a change of the cost within it is no change (default
    :data:`ROUNDING_COST` of the cost).
    """
    if band is None:
        band = ROUNDING_COST * max(abs(j0), 1.0)
    j1 = f(1.0)
    if abs(j1 - j0) <= band:
        return 1.0, j1  # a step too small for the cost to show: taken whole
    jh = f(0.5)
    tried = [(j1, 1.0), (jh, 0.5)]
    # Parabola through (0, j0), (1/2, jh), (1, j1): a t^2 + b t + j0.
    a = 2.0 * (j1 - 2.0 * jh + j0)
    b = j1 - j0 - a
    if a > 0.0:
        t_star = min(max(-b / (2.0 * a), 1.0 / 64.0), 2.0)
        if t_star not in (0.5, 1.0):
            tried.append((f(t_star), t_star))
    j_best, t_best = min(tried)
    t = 0.5
    halvings = 1
    while not j_best <= j0 + band and halvings < MAX_HALVINGS:
        t *= 0.5
        halvings += 1
        jt = f(t)
        if jt < j_best:
            j_best, t_best = jt, t
    if not j_best <= j0 + band:
        return 0.0, j0
    return t_best, j_best


__all__ = ["MAX_HALVINGS", "ROUNDING_COST", "line_search"]
