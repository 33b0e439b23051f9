"""Per-interval derivative blocks scattered into the global sparse matrices of an NLP.

Both multiple-shooting NLPs (the tuning's, :mod:`frictune.tune.transcription.derivatives`,
and the dynamic identification's, :mod:`frictune.identify.dynamic.nlp`) build one
interval's derivative blocks from its local variables (:func:`interval_derivatives`: the
interval's constraint rows and residuals depend only on its nodes and the shared
parameters), evaluate them as CasADi functions mapped over all intervals, and put the
blocks' nonzeros at constant global indices (:func:`scatter`), the entries that recur
(parameters, nodes two intervals share) summed by a constant sparse matrix.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["scatter", "interval_derivatives"]


def interval_derivatives(v, rows, residuals=None, lam=None, lam_f=None) -> dict:
    """One interval's derivative blocks, of its local variables ``v``.

    The interval's Lagrangian is ``lam_f * 0.5 |residuals|^2 + lam . rows``; its upper
    triangle is what IPOPT's Hessian takes, and a local upper triangle is a global one when
    ``v`` lists the interval's variables in their global order.

    Parameters
    ----------
    v : SX or MX (n, 1)
        The interval's variables.
    rows : SX or MX (m, 1)
        Its constraint rows.
    residuals : SX or MX, optional
        Its least-squares residuals (the objective ``0.5 |r|^2``); none: the rows only.
    lam, lam_f : symbols, optional
        Multipliers of the rows and of the objective (default: new symbols).

    Returns
    -------
    dict
        ``jac`` (rows by ``v``), ``hess`` (the Lagrangian's upper triangle), ``lam`` and
        ``lam_f`` (the symbols used); with residuals also ``gn`` (the Gauss-Newton triangle
        ``J_r^T J_r``) and ``grad`` (of ``0.5 |r|^2``).
    """
    sym = type(v)
    lam = sym.sym("lam", rows.numel()) if lam is None else lam
    out = {"jac": ca.jacobian(rows, v), "lam": lam}
    lagrangian = ca.dot(lam, rows)
    if residuals is not None:
        lam_f = sym.sym("lam_f") if lam_f is None else lam_f
        half = 0.5 * ca.sumsqr(residuals)
        lagrangian = lam_f * half + lagrangian
        Jr = ca.jacobian(residuals, v)
        out.update(lam_f=lam_f, gn=ca.triu(ca.mtimes(Jr.T, Jr)), grad=ca.gradient(half, v))
    out["hess"] = ca.triu(ca.hessian(lagrangian, v)[0])
    return out


def scatter(sp: ca.Sparsity, values: ca.MX, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int],
            upper: bool = False) -> ca.MX:
    """The global sparse matrix of a mapped block.

    Parameters
    ----------
    sp : casadi.Sparsity
        One interval's block sparsity.
    values : MX
        The mapped block's output (interval ``i``'s nonzeros contiguous, in ``sp``'s order).
    rows, cols : ndarray of int, shape (M, block rows) and (M, block columns)
        Global row and column of each interval's local row and column; ``-1``: a constant,
        its entries dropped.
    shape : (int, int)
        The global matrix's shape.
    upper : bool
        The block is a symmetric matrix's triangle: each entry goes to the upper triangle
        of the global one (row <= column), whatever the local order.

    Returns
    -------
    MX
        Interval ``i``'s nonzero ``(a, b)`` at ``(rows[i, a], cols[i, b])``, recurring entries
        summed.
    """
    a, b = (np.array(x, dtype=np.int64) for x in sp.get_triplet())
    gr, gc = rows[:, a], cols[:, b]
    src = np.arange(gr.size).reshape(gr.shape)
    keep = (gr >= 0) & (gc >= 0)
    gr, gc, src = gr[keep].astype(np.int64), gc[keep].astype(np.int64), src[keep]
    if upper:
        gr, gc = np.minimum(gr, gc), np.maximum(gr, gc)
    lin, inv = np.unique(gc * shape[0] + gr, return_inverse=True)  # column-major order
    target = ca.Sparsity.triplet(shape[0], shape[1], (lin % shape[0]).tolist(), (lin // shape[0]).tolist())
    if len(lin) == len(inv):  # no entry recurs: a permutation
        return ca.MX(target, values.nz[src[np.argsort(inv)].tolist()])
    add = ca.DM(ca.Sparsity.triplet(len(lin), len(inv), inv.tolist(), list(range(len(inv)))), 1.0)
    return ca.MX(target, ca.mtimes(add, values.nz[src.tolist()]))
