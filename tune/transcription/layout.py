"""Where every variable and constraint row of the tuning NLP lives.

One object names the blocks of the decision vector ``w`` and of the per-interval rows of
``g``; the NLP builder (:mod:`frictune.tune.transcription.nlp`), the derivative blocks
(:mod:`frictune.tune.transcription.derivatives`) and the warm start all take their indices from it, so
reordering a block is one change here.

Decision vector ``w`` (``S`` scenarios, ``N`` intervals each, ``M = S N``)::

    theta   (nth)   log gains, then log T (settling time [s]) and log lambda (torque limit
                    as a fraction of tau_max): shared by every interval
    gamma   (1)     epigraph of the worst-case cost
    sigma   (1)     elastic slack of the settling band (in units of the band scale)
    K       (3 M)   inner Radau stage of every interval, scenario-major
    X       (3 M)   end node of every interval
    C       (M)     running cost at the end of every interval (a lifted chain)

Per-interval rows of ``g`` (first in ``g``), in this order: the Radau residual (6 per
interval), the running-cost chain (1), the torque at the node, at the inner stage (1
each), and the torque at the last node of every scenario (1 per scenario).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Layout", "NX", "LOCAL_ROWS"]

#: closed-loop state of one scenario in the NLP: (q, v, y) with y the controller's signal
NX = 3
#: rows of one interval: Radau residual (2 NX), cost chain, tau_k, tau_1, tau_end
LOCAL_ROWS = 2 * NX + 4


@dataclass(frozen=True)
class Layout:
    """Index layout of the tuning NLP (see the module docstring).

    Parameters
    ----------
    ng : int
        Number of gains.
    S, N : int
        Scenarios and intervals per scenario.
    """

    ng: int
    S: int
    N: int

    # ------------------------------------------------------------------ variables
    @property
    def M(self) -> int:
        return self.S * self.N

    @property
    def nth(self) -> int:
        """Shared design variables: gains, log T, log lambda."""
        return self.ng + 2

    @property
    def i_T(self) -> int:
        return self.ng

    @property
    def i_lam(self) -> int:
        return self.ng + 1

    @property
    def i_gamma(self) -> int:
        return self.nth

    @property
    def i_sigma(self) -> int:
        return self.nth + 1

    @property
    def K0(self) -> int:
        return self.nth + 2

    @property
    def X0(self) -> int:
        return self.K0 + NX * self.M

    @property
    def C0(self) -> int:
        return self.X0 + NX * self.M

    @property
    def nw(self) -> int:
        return self.C0 + self.M

    def K(self) -> slice:
        return slice(self.K0, self.X0)

    def X(self) -> slice:
        return slice(self.X0, self.C0)

    def C(self) -> slice:
        return slice(self.C0, self.nw)

    def x_index(self, j, r):
        """Index in ``w`` of component ``r`` of node ``j`` (interval ``j``'s end)."""
        return self.X0 + NX * np.asarray(j) + r

    def interval(self, s: int, k: int) -> int:
        """Global interval number of interval ``k`` of scenario ``s``."""
        return s * self.N + k

    # ------------------------------------------------------------------ per-interval rows
    @property
    def n_local(self) -> int:
        """Number of per-interval rows (they come first in ``g``)."""
        return (LOCAL_ROWS - 1) * self.M + self.S

    def local_columns(self) -> np.ndarray:
        """``(M, nz)``: the ``w`` index of every local variable of every interval, ``-1`` for
        a constant. Local variables: ``(x_k, K_1, x_{k+1}, theta, C_k, C_{k+1})``; the first
        interval of a scenario starts at its constant initial state with zero cost."""
        M, N = self.M, self.N
        j = np.arange(M)
        first = (j % N) == 0
        cols = [np.where(first, -1, self.X0 + NX * (j - 1) + r) for r in range(NX)]
        cols += [self.K0 + NX * j + r for r in range(NX)]
        cols += [self.X0 + NX * j + r for r in range(NX)]
        cols += [np.full(M, i) for i in range(self.nth)]
        cols.append(np.where(first, -1, self.C0 + j - 1))
        cols.append(self.C0 + j)
        return np.stack(cols, axis=1)

    def local_rows(self) -> np.ndarray:
        """``(M, LOCAL_ROWS)``: the row of ``g`` of every local row, ``-1`` where absent
        (the end torque exists only for a scenario's last interval)."""
        M, N = self.M, self.N
        j = np.arange(M)
        rows = [2 * NX * j + r for r in range(2 * NX)]
        base = 2 * NX * M
        rows += [base + j, base + M + j, base + 2 * M + j]
        rows.append(np.where((j % N) == N - 1, base + 3 * M + j // N, -1))
        return np.stack(rows, axis=1)

    @property
    def nz(self) -> int:
        """Local variables of one interval."""
        return 3 * NX + self.nth + 2
