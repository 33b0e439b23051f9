"""Running a study: its chunks on a backend, each appended to the results file as it
finishes (:func:`run_study`); a chunk on the exact event-driven simulator (:func:`_exact_batch`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from ..model.friction import Friction, StribeckSide
from ..model.schemes import Plant, Scheme
from ..simulation.results import BatchResult
from .results import StudyResult
from .store import _Store

if TYPE_CHECKING:
    from .study import Study


def _exact_batch(scheme: Scheme, plant: Plant, cases: pd.DataFrame, study: "Study") -> BatchResult:
    """The cases of a chunk with the exact event-driven simulator, one by one, as one
    :class:`~frictune.simulation.results.BatchResult` on the common output grid (a run that stops, e.g.
    on a Zeno cascade of events, is NaN: a failed case)."""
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
            r = simulate(sch, pl, qr=float(qr[i]), horizon=study.horizon, dt_out=study.dt, sampling=study.sampling)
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
        t = np.arange(0.0, study.horizon + 0.5 * study.dt, study.dt)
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


def run_study(study: Study, out: "str | Path | None" = None, backend: Any = None, workers: int | None = None,
              scheduler: str | None = None, progress: bool | None = None, force: bool = False) -> "StudyResult":
    """Run a study on a backend, writing each finished chunk to ``out`` (resumable).

    Parameters
    ----------
    study : Study
    out : path, optional
        Results CSV; an existing file of the same study is resumed.
    backend : {"pool", "inprocess", "dask"} or Backend, optional
        See :func:`frictune.backends.get_backend` (default: a local process pool). A
        Backend instance is used as is and not closed.
    workers : int, optional
        Processes of the pool or workers of a local Dask cluster.
    scheduler : str, optional
        ``"local"`` or ``tcp://host:port``: run on Dask.
    progress : bool, optional
        Show a progress bar (default: when stderr is a terminal).
    force : bool
        Start ``out`` afresh instead of resuming.

    Returns
    -------
    StudyResult
    """
    from ..backends import Backend, get_backend

    store = _Store(out, study) if out is not None else None
    done = store.open(force) if store is not None else set()
    todo = [c for c in range(study.n_chunks) if c not in done]
    parts: list[pd.DataFrame] = []
    t0 = time.perf_counter()
    owned = not isinstance(backend, Backend)
    try:
        be = get_backend(backend, workers, scheduler) if todo or not owned else None
    except BaseException:
        if store is not None and not store.path.exists():
            store.meta.unlink(missing_ok=True)  # nothing written: leave no trace
        raise
    try:
        with _progress(progress) as bar:
            task = bar.add_task("study", total=study.n_chunks, completed=len(done))
            if todo:
                for _, df in be.imap_unordered(study.run_chunk, todo):
                    if store is not None:
                        store.append(df)
                    else:
                        parts.append(df)
                    bar.advance(task)
    finally:
        if be is not None and owned:
            be.close()
    elapsed = time.perf_counter() - t0
    if store is not None:
        table = store.finish()
    else:
        table = pd.concat(parts).sort_values("case", kind="stable").reset_index(drop=True)
    info = {"backend": repr(be) if be is not None else "none (all chunks on disk)", "elapsed": elapsed,
            "chunks_run": len(todo), "chunks_resumed": len(done), "out": None if out is None else str(out),
            "scenario_steps": sum(len(study.chunk_cases(c)) for c in todo) * int(round(study.horizon / study.dt))}
    return StudyResult(table, study, info)
