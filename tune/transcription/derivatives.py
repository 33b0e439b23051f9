"""Exact derivatives of the tuning NLP assembled from per-interval blocks.

Every shooting interval's constraints (Radau residual, running-cost chain, torque at the
node, the inner stage and the end) depend only on that interval's variables
``z = (x_k, K_1, x_{k+1}, theta, C_k, C_{k+1})`` (:class:`~frictune.tune.transcription.layout.Layout`
says where each lives in ``w`` and in ``g``). CasADi's MX derivatives of the mapped step
evaluate ~12 dense forward directions per interval; here the interval's Jacobian and the
triangle of its Lagrangian Hessian are SX functions, mapped over all intervals, and
scattered into the global sparse matrices with constant index arrays
(:mod:`frictune.shooting.blocks`, shared with the dynamic identification: the Hessian's shared entries, ``theta`` and the nodes two
intervals share, summed by a constant sparse matrix).
The rows that are not per interval (design rules, epigraph, settling band) keep CasADi's
MX derivatives; they are small.

The result is the same matrix as CasADi's (tested to rounding, ``tests/test_tune_nlp.py``),
cheaper to evaluate and to build (docs/performance.md).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ...shooting.blocks import interval_derivatives, scatter
from .layout import NX, Layout

__all__ = ["interval_blocks", "assemble"]


def interval_blocks(step: ca.Function, lay: Layout, effort: float) -> tuple[ca.Function, ca.Function]:
    """Jacobian and Hessian triangle of one interval's constraint rows (SX).

    Parameters
    ----------
    step : casadi.Function
        The Radau step ``(xk, K1, xn, theta, p) -> (res, tau_k, tau_1, tau_n, dtrack, deff)``.
    lay : Layout
        The NLP's layout (sizes of ``theta`` and of ``z``).
    effort : float
        Weight of the effort integral in the running cost.

    Returns
    -------
    jac, hess : casadi.Function
        ``jac(z, p, tmi)`` (``LOCAL_ROWS`` x nz, sparse) and ``hess(z, p, tmi, lam)``
        (upper triangle, nz x nz) of the rows ``(Radau residual, cost chain, tau_k, tau_1,
        tau_n)``, the torques divided by the NLP's limit ``lambda tau_max`` with ``tmi =
        1 / tau_max`` and ``lambda = exp(theta[i_lam])``.
    """
    nz, nth = lay.nz, lay.nth
    z = ca.SX.sym("z", nz)
    p = ca.SX.sym("p", step.size1_in(4))
    tmi = ca.SX.sym("tmi")
    theta = z[3 * NX:3 * NX + nth]
    res, t0, t1, t2, dtr, dfe = step(z[0:NX], z[NX:2 * NX], z[2 * NX:3 * NX], theta, p)
    scale = tmi * ca.exp(-theta[lay.i_lam])
    rows = ca.vertcat(res, z[nz - 1] - z[nz - 2] - dtr - effort * dfe, t0 * scale, t1 * scale, t2 * scale)
    d = interval_derivatives(z, rows)
    return (ca.Function("interval_jac", [z, p, tmi], [d["jac"]]),
            ca.Function("interval_hess", [z, p, tmi, d["lam"]], [d["hess"]]))


def assemble(jac: ca.Function, hess: ca.Function, Z: ca.MX, P: ca.MX, tmi: ca.MX, lam_rows: ca.MX,
             lay: Layout) -> tuple[ca.MX, ca.MX]:
    """Global Jacobian of the per-interval rows and their Hessian triangle.

    Parameters
    ----------
    jac, hess : casadi.Function
        From :func:`interval_blocks`.
    Z : MX (nz, M)
        Local variables of every interval (scenario-major).
    P : MX (np, M)
        Interval parameters.
    tmi : MX
        ``1 / tau_max``.
    lam_rows : MX (lay.n_local, 1)
        Multipliers of the per-interval rows, in their order in ``g``.
    lay : Layout

    Returns
    -------
    J : MX (lay.n_local, nw)
    H : MX (nw, nw), upper triangle
    """
    M, S, N, nw = lay.M, lay.S, lay.N, lay.nw
    cols = lay.local_columns()
    rows = lay.local_rows()
    # Jacobian: every entry belongs to one row, so the scatter is a permutation
    J = scatter(jac.sparsity_out(0), jac.map(M)(Z, P, tmi), rows, cols, (lay.n_local, nw))
    # Hessian: entries of theta and of shared nodes recur; summed by a constant matrix.
    # The multipliers of every interval's local rows, in the order of the rows of `jac`:
    r0 = 2 * NX * M
    end = ca.DM(ca.Sparsity.triplet(S, M, list(range(S)), [s * N + N - 1 for s in range(S)]), 1.0)
    lam_l = ca.vertcat(ca.reshape(lam_rows[:r0], 2 * NX, M), lam_rows[r0:r0 + M].T,
                       lam_rows[r0 + M:r0 + 2 * M].T, lam_rows[r0 + 2 * M:r0 + 3 * M].T,
                       ca.mtimes(lam_rows[r0 + 3 * M:].T, end))
    H = scatter(hess.sparsity_out(0), hess.map(M)(Z, P, tmi, lam_l), cols, cols, (nw, nw), upper=True)
    return J, H
