"""The worst case over the inertia interval, not only on the verification grid.

The verification grid samples the inertia set; the spec margin of a design (the smallest
relative margin of settling time, final error, torque: :func:`~frictune.tune.verify.
spec_margin`) is a function of the continuous ``J`` that stick-slip makes rough and
non-monotone. :func:`interval_search` looks between the grid points: for the worst grid
rows of every friction level and direction it brackets the grid point by its neighbours
and refines twice with a batch of points inside the bracket (log-spaced, the worst one
kept), each point an exact simulation judged like a grid row.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..problem import TuneProblem
from ..verify import Verification, verify

__all__ = ["interval_search"]

_KEY = ["scale", "fc_scale", "qr"]


def _brackets(table: pd.DataFrame, candidates: int) -> list[tuple[float, float, dict]]:
    """``(J_lo, J_hi, level)`` around the worst grid rows: per family (friction level,
    direction), its worst row and the lowest interior local minimum, worst first."""
    out = []
    for key, grp in table.groupby(_KEY, sort=False):
        g = grp.sort_values("J")
        J, m = g.J.to_numpy(float), g.margin.to_numpy(float)
        if J.size < 2:
            continue
        level = dict(zip(_KEY, (float(k) for k in key)))
        mins = [i for i in range(J.size) if (i == 0 or m[i] <= m[i - 1]) and (i == J.size - 1 or m[i] <= m[i + 1])]
        for i in sorted(mins, key=lambda i: m[i])[:2]:
            out.append((float(m[i]), J[max(i - 1, 0)], J[min(i + 1, J.size - 1)], level))
    out.sort(key=lambda x: x[0])
    return [(lo, hi, lv) for _, lo, hi, lv in out[:candidates]]


def interval_search(problem: TuneProblem, gains: dict, grid: Verification, sampling=None, candidates: int = 2,
                    points: int = 4, levels: int = 2, workers: int | None = None,
                    variant: bool = True) -> Verification | None:
    """Search the inertia interval between the grid points of ``grid`` for the worst margin.

    Parameters
    ----------
    problem : TuneProblem
        The task.
    gains : dict
        The design.
    grid : Verification
        Its verification on the grid (in the loop of ``sampling``).
    sampling : Sampling, optional
        The loop to search in (None: continuous).
    candidates : int
        Brackets searched (the worst first).
    points, levels : int
        Points per refinement and refinements per bracket: ``candidates * points * levels``
        exact simulations in all.
    workers : int, optional
        Workers of the simulations.
    variant : bool
        Run the points on the axis variant too (:func:`~frictune.tune.verify.verify`).

    Returns
    -------
    Verification or None
        Every point simulated (grid label "search"), None when there was nothing to search.
    """
    pr = problem.resolve()
    brackets = _brackets(grid.table, candidates)
    if not brackets:
        return None
    found = []
    state = [(np.log(lo), np.log(hi), lv) for lo, hi, lv in brackets if hi > lo]
    for _ in range(levels):
        rows, spans = [], []
        for a, b, lv in state:
            x = np.linspace(a, b, points + 2)[1:-1]
            spans.append((x[1] - x[0]) if points > 1 else (b - a) / 2)
            rows += [{"J": float(np.exp(xi)), **lv, "grid": "search"} for xi in x]
        if not rows:
            break
        ver = verify(pr, gains, grid=pd.DataFrame(rows), sampling=sampling, workers=workers, check_gap=False,
                     variant=variant)
        found.append(ver)
        nxt = []
        for i, (a, b, lv) in enumerate(state):
            part = ver.table.iloc[i * points:(i + 1) * points]
            j = int(np.argmin(part.margin.to_numpy(float)))
            c = np.log(float(part.J.iloc[j]))
            nxt.append((max(a, c - spans[i]), min(b, c + spans[i]), lv))
        state = nxt
    table = pd.concat([v.table for v in found], ignore_index=True)
    results = [r for v in found for r in v.results]
    failures = [f for v in found for f in v.failures]
    return Verification(table=table, passed=not failures, failures=failures, worst_cost=float(table.cost.max()),
                        results=results, label=grid.label, sampling=sampling,
                        realisability=[m for v in found for m in v.realisability])
