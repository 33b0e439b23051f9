"""Exact derivatives of the tuning NLP assembled from per-interval blocks.

Every shooting interval's constraints (Radau residual, running-cost chain, torque at the
node, the inner stage and the end) depend only on that interval's variables
``z = (x_k, K_1, x_{k+1}, theta, C_k, C_{k+1})``. CasADi's MX derivatives of the mapped
step evaluate ~12 dense forward directions per interval; here the interval's Jacobian
(10 x 14) and the triangle of its Lagrangian Hessian are SX functions, mapped over all
intervals, and scattered into the global sparse matrices with constant index arrays
(the Hessian's shared entries, ``theta`` and the nodes two intervals share, summed by a
constant sparse matrix). The rows that are not per interval (design rules, epigraph) keep
CasADi's MX derivatives; they are small.

The result is the same matrix as CasADi's (tested to rounding, ``tests/test_tune_nlp.py``),
evaluated faster (measured: Indri, 5 inertias, 60 intervals: Jacobian 6.7 -> 1.8 ms, Hessian
9.9 -> 1.8 ms per evaluation; NLP build 0.36 -> 0.07 s).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["interval_blocks", "assemble"]

#: rows of one interval: 6 Radau residuals, cost chain, tau_k, tau_1, tau_n (the last only at a scenario's end)
_NROW = 10


def interval_blocks(step: ca.Function, ng: int, effort: float) -> tuple[ca.Function, ca.Function]:
    """Jacobian and Hessian triangle of one interval's constraint rows (SX).

    Parameters
    ----------
    step : casadi.Function
        The Radau step ``(xk, K1, xn, theta, p) -> (res, tau_k, tau_1, tau_n, dtrack, deff)``.
    ng : int
        Number of gains.
    effort : float
        Weight of the effort integral in the running cost.

    Returns
    -------
    jac, hess : casadi.Function
        ``jac(z, p, tmi)`` (10 rows x nz, sparse) and ``hess(z, p, tmi, lam)`` (upper
        triangle, nz x nz) of the rows ``(Radau residual, cost chain, tau_k, tau_1, tau_n)``
        with ``tmi = 1 / torque limit``.
    """
    nz = 9 + ng + 2
    z = ca.SX.sym("z", nz)
    p = ca.SX.sym("p", step.size1_in(4))
    tmi = ca.SX.sym("tmi")
    lam = ca.SX.sym("lam", _NROW)
    res, t0, t1, t2, dtr, dfe = step(z[0:3], z[3:6], z[6:9], z[9:9 + ng], p)
    rows = ca.vertcat(res, z[nz - 1] - z[nz - 2] - dtr - effort * dfe, t0 * tmi, t1 * tmi, t2 * tmi)
    hess = ca.triu(ca.hessian(ca.dot(lam, rows), z)[0])
    return (ca.Function("interval_jac", [z, p, tmi], [ca.jacobian(rows, z)]),
            ca.Function("interval_hess", [z, p, tmi, lam], [hess]))


def _local_index(S: int, N: int, ng: int) -> np.ndarray:
    """Global variable index of every local variable of every interval, ``-1`` for a constant.

    ``w = (theta, gamma, vec K, vec X, vec C)``; the first interval of a scenario starts at
    the constant initial state with zero running cost.
    """
    M = S * N
    j = np.arange(M)
    first = (j % N) == 0
    iK, iX, iC = ng + 1, ng + 1 + 3 * M, ng + 1 + 6 * M
    cols = []
    for r in range(3):  # x_k = X[:, j-1]
        cols.append(np.where(first, -1, iX + 3 * (j - 1) + r))
    cols += [iK + 3 * j + r for r in range(3)]
    cols += [iX + 3 * j + r for r in range(3)]
    cols += [np.full(M, i) for i in range(ng)]
    cols.append(np.where(first, -1, iC + j - 1))
    cols.append(iC + j)
    return np.stack(cols, axis=1)  # (M, nz)


def _row_index(S: int, N: int) -> np.ndarray:
    """Global row (in the per-interval part of g) of every local row, ``-1`` if absent."""
    M = S * N
    j = np.arange(M)
    rows = [6 * j + r for r in range(6)]
    rows += [6 * M + j, 7 * M + j, 8 * M + j]
    rows.append(np.where((j % N) == N - 1, 9 * M + j // N, -1))
    return np.stack(rows, axis=1)  # (M, 10)


def _global_entries(sp: ca.Sparsity, row_of: np.ndarray, col_of: np.ndarray):
    """Global (row, column) of every interval's nonzero of a mapped block with sparsity ``sp``,
    and its index among the mapped nonzeros; entries on a constant (``-1``) are dropped."""
    r_l, c_l = (np.array(i) for i in sp.get_triplet())
    gr, gc = row_of[:, r_l], col_of[:, c_l]  # (M, nnz of one block)
    src = np.arange(gr.size).reshape(gr.shape)  # block j's nonzeros are contiguous in the map's output
    keep = (gr >= 0) & (gc >= 0)
    return gr[keep], gc[keep], src[keep]


def assemble(jac: ca.Function, hess: ca.Function, Z: ca.MX, P: ca.MX, tmi: ca.MX, lam_rows: ca.MX,
             S: int, N: int, ng: int, nw: int) -> tuple[ca.MX, ca.MX]:
    """Global Jacobian of the per-interval rows and their Hessian triangle.

    Parameters
    ----------
    jac, hess : casadi.Function
        From :func:`interval_blocks`.
    Z : MX (nz, S*N)
        Local variables of every interval (scenario-major).
    P : MX (np, S*N)
        Interval parameters.
    tmi : MX
        ``1 / torque limit``.
    lam_rows : MX (9*S*N + S, 1)
        Multipliers of the per-interval rows, in their order in ``g``.
    S, N, ng, nw : int
        Scenarios, intervals, gains, NLP variables.

    Returns
    -------
    J : MX (9*S*N + S, nw)
    H : MX (nw, nw), upper triangle
    """
    M = S * N
    cols = _local_index(S, N, ng)
    rows = _row_index(S, N)
    # Jacobian: every entry belongs to one row, so the scatter is a permutation
    gr, gc, src = _global_entries(jac.sparsity_out(0), rows, cols)
    order = np.lexsort((gr, gc))
    spJ = ca.Sparsity.triplet(9 * M + S, nw, gr[order].tolist(), gc[order].tolist())
    assert spJ.nnz() == len(order), "duplicate Jacobian entries"
    Jv = jac.map(M)(Z, P, tmi)
    J = ca.MX(spJ, Jv.nz[src[order].tolist()])
    # Hessian: entries of theta and of shared nodes recur; summed by a constant matrix
    lam_l = ca.vertcat(ca.reshape(lam_rows[:6 * M], 6, M), lam_rows[6 * M:7 * M].T, lam_rows[7 * M:8 * M].T,
                       lam_rows[8 * M:9 * M].T,
                       ca.mtimes(lam_rows[9 * M:].T, ca.DM(ca.Sparsity.triplet(S, M, list(range(S)),
                                                                              [s * N + N - 1 for s in range(S)]), 1.0)))
    a, b, src = _global_entries(hess.sparsity_out(0), cols, cols)
    lo, hi = np.minimum(a, b), np.maximum(a, b)  # upper triangle: row <= column
    lin, inv = np.unique(hi.astype(np.int64) * nw + lo, return_inverse=True)  # sorted by column, then row
    spH = ca.Sparsity.triplet(nw, nw, (lin % nw).tolist(), (lin // nw).tolist())
    add = ca.DM(ca.Sparsity.triplet(len(lin), len(src), inv.tolist(), list(range(len(src)))), 1.0)
    Hv = hess.map(M)(Z, P, tmi, lam_l)
    H = ca.MX(spH, ca.mtimes(add, Hv.nz[src.tolist()]))
    return J, H
