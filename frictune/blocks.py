"""Per-interval derivative blocks scattered into the global sparse matrices of an NLP.

Both multiple-shooting NLPs (the tuning's, :mod:`frictune.tune.transcription.derivatives`,
and the dynamic identification's, :mod:`frictune.identify.dynamic.nlp`) evaluate one
interval's Jacobian or Hessian block as a CasADi function mapped over all intervals; the
global matrix is those blocks' nonzeros put at constant global indices, the entries that
recur (parameters, nodes two intervals share) summed by a constant sparse matrix.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["scatter"]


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
