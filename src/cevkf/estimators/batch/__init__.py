"""The thesis's batch estimators (chapter 6), with the memory-saving back-substitution.

Measurement model (eq. 6.1), tap ``i`` at instant ``t``::

    y_ti = s_i P_i(M_t, alpha_t, beta_t; P_inf,t) + b_i + e_ti,   e_ti ~ N(0, sigma_i^2)

Local parameters ``x_t = (M, alpha, beta)``, global ``g = (s_1..s_n, b_1..b_n)``.
Each Gauss-Newton step linearises ``y_t = A_t dg + B_t dx_t + e_t`` with
``A_t = [diag(P_t), I]`` and ``B_t = diag(s) dP/dx``, and solves the block-arrow
normal equations by eliminating every ``dx_t`` (a Schur complement: eqs.
6.6-6.9 without a priori, 6.12-6.16 with it)::

    S dg = sum_t [A^T W r_t - A^T W B N_t^-1 rho_t] + G^-1 (mu_g - g)
    S    = sum_t [A^T W A - A^T W B N_t^-1 B^T W A] + G^-1
    N_t  = B^T W B + Gamma_t^-1,    rho_t = B^T W r_t + Gamma_t^-1 (mu_t - x_t)
    dx_t = N_t^-1 (rho_t - B^T W A dg)

so memory is O(N n + n^2); the dense Jacobian is never formed. Covariances
come from the same blocks: ``Cov(g) = S^-1`` and
``Cov(x_t) = N_t^-1 + K_t Cov(g) K_t^T`` with ``K_t = N_t^-1 B^T W A``.

Least squares (``method="ls"``) is the same with ``G^-1 = Gamma_t^-1 = 0``.

Modules: ``types`` (data types), ``model`` (the pressure model at an iterate),
``localfit`` (per-instant fits), ``arrow`` (the block-arrow normal equations),
``solve`` (the Gauss-Newton iteration, linear responses), ``screen`` (outliers,
weak directions).
"""

from __future__ import annotations

from cevkf.estimators.batch.arrow import arrow_step
from cevkf.estimators.batch.localfit import initial_mach
from cevkf.estimators.batch.solve import linear_responses, solve_batch
from cevkf.estimators.batch.types import (
    BatchOptions,
    BatchSolution,
    EstimationWarning,
    ModelParameters,
    PressureData,
    Prior,
)

__all__ = [
    "BatchOptions",
    "BatchSolution",
    "EstimationWarning",
    "ModelParameters",
    "PressureData",
    "Prior",
    "arrow_step",
    "initial_mach",
    "linear_responses",
    "solve_batch",
]
