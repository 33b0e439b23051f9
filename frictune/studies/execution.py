"""How a study's chunks run: a chunk on the exact event-driven simulator, case by case
(:func:`_exact_batch`), and the progress bar over the chunks (:func:`_progress`). The
loop over the chunks is :func:`frictune.studies.study.run_study`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..model.friction import Friction, StribeckSide
from ..model.sampling import Sampling
from ..model.schemes import Plant, Scheme
from ..simulation.results import BatchResult


def _exact_batch(scheme: Scheme, plant: Plant, cases: pd.DataFrame, horizon: float, dt: float,
                 sampling: Sampling | None) -> BatchResult:
    """The cases of a chunk with the exact event-driven simulator, one by one, as one
    :class:`~frictune.simulation.results.BatchResult` on the common output grid (a run that stops, e.g.
    on a Zeno cascade of events, is NaN: a failed case); ``horizon``, ``dt`` and ``sampling``
    are the study's."""
    from ..simulation.simulate import simulate

    n = len(cases)
    qr = cases["step"].to_numpy(float)
    t = None
    Q = V = T = C = None
    for i in range(n):
        sch = scheme.with_gains(**{g: float(np.ravel(getattr(scheme, g))[i] if np.ndim(getattr(scheme, g)) else
                                            getattr(scheme, g)) for g in scheme.gain_names})
        pl = Plant(float(plant.J[i]), _pick(plant.friction, i))
        try:
            r = simulate(sch, pl, qr=float(qr[i]), horizon=horizon, dt_out=dt, sampling=sampling)
        except RuntimeError:
            r = None
        if t is None and r is not None:
            t = r.t
            Q, V, T = (np.full((n, t.size), np.nan) for _ in range(3))
            C = np.full((n, t.size, r.ctrl.shape[1]), np.nan)
        if r is not None:
            m = min(t.size, r.t.size)
            Q[i, :m], V[i, :m], T[i, :m], C[i, :m] = r.q[:m], r.v[:m], r.tau[:m], r.ctrl[:m]
    if t is None:  # every case stopped
        t = np.arange(0.0, horizon + 0.5 * dt, dt)
        Q = V = T = np.full((n, t.size), np.nan)
        C = np.full((n, t.size, 1), np.nan)
    return BatchResult(t, Q, V, T, C, qr, np.zeros(n), cases, info={"simulator": "event-driven"})


def _pick(friction: Friction, i: int) -> Friction:
    """Case ``i`` of a friction model whose parameters may be arrays (one per case)."""
    def one(x):
        return float(np.ravel(x)[i]) if np.ndim(x) else float(x)

    sides = [StribeckSide(*(one(getattr(getattr(friction, d), k)) for k in ("Fs", "Fc", "vs", "beta", "B")))
             for d in ("positive", "negative")]
    return Friction(sides[0], sides[1], one(friction.offset))


def _progress(enabled: bool | None):
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    console = Console(stderr=True)
    if enabled is None:
        enabled = console.is_terminal
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("chunks"),
                    TimeElapsedColumn(), TimeRemainingColumn(), console=console, disable=not enabled, transient=False)
