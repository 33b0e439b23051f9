"""Robustness studies at scale: Monte Carlo or grid verification with the batch simulator.

A :class:`Study` is a table of cases defined by a seed: inertias, friction variations,
steps and (optionally) a grid of gains around a scheme. It is cut into chunks of
``chunk_size`` cases; chunk ``c`` draws its random numbers from
``numpy.random.SeedSequence([seed, c])``, so a chunk's cases depend only on the study and
the chunk index, never on which worker ran it or when. Each chunk is one call of the
vectorised exact-friction simulator (:func:`frictune.simulation.batch.simulate_batch`) and of
:func:`frictune.simulation.metrics.step_metrics`.

Sampling (case ``i`` of ``samples``):

- Inertia ``J``: ``design="random"`` draws it uniformly over ``[min, max]`` of the inertia
  set; ``design="grid"`` takes the set's values in turn.
- Friction: every parameter named in ``friction_spread`` (``Fs``, ``Fc``, ``vs``, ``B``) is
  multiplied, in both directions, by a factor drawn uniformly in ``[1 - s, 1 + s]``. Where
  that would make ``Fc > Fs`` the ``Fc`` factor is capped (static friction >= Coulomb); the
  factors written to the table are the ones simulated.
- Step: a fixed size, or uniform over ``(lo, hi)``.
- ``gain_grid``: gains taken in turn from a grid (all combinations), e.g. for a stability
  map over two gains. Grid axes (gains, and ``J`` for ``design="grid"``) are enumerated by
  the case index, the last axis fastest.
- The controller's model inertia ``Jhat`` is the scheme's (``None``: the plant's ``J``);
  Mallon's compensation uses the nominal friction, not the perturbed one.

A case fails (column ``failed``) by :class:`~frictune.verification.verdict.Criteria` (the rules
a tuned design is verified by): by default when it does not settle
within the horizon, ends stuck with an error, hunts in a limit cycle or diverges.

The parts: the design and its run (this module: :class:`Study`, the
spreads, :func:`run_study`), how a chunk runs on the exact simulator and the progress bar
(:mod:`.execution`), the resumable results file (:mod:`.store`) and the results with their
statistics and plots (:mod:`.results`: :class:`StudyResult`, :class:`FailureRate`,
:func:`summary_dict`). The three modules do not import this one (each gets what it needs
of a study), so the package's imports have no circle.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd

from ..errors import InputError
from ..model.friction import Friction
from ..model.sampling import Sampling
from ..model.schemes import Mallon, Plant, Scheme, load_gains
from ..outputs import to_jsonable
from ..simulation.batch import simulate_batch
from ..validate import parse_pairs, real_text
from ..verification.verdict import SYMPTOMS, Criteria
from .execution import _exact_batch, _progress
from .results import FailureRate, StudyResult, summary_dict  # noqa: F401 - public, importable from here
from .store import _Store


__all__ = ["Study", "Criteria", "StudyResult", "FailureRate", "parse_spread", "run_study", "summary_dict", "growing", "SPREAD_KEYS", "SYMPTOMS"]

#: Friction parameters a study may spread.
SPREAD_KEYS = ("Fs", "Fc", "vs", "B")


def parse_spread(spec: "str | float | Mapping[str, float] | None") -> dict[str, float]:
    """Relative friction spreads from ``"0.2"`` (Fs and Fc), ``"Fs=0.2,Fc=0.1,B=0.3"`` or a dict.

    Returns
    -------
    dict
        Parameter -> relative half-width ``s`` in ``[0, 1)`` (factor uniform in ``[1-s, 1+s]``).
    """
    def spread(raw: Any, where: str) -> float:
        s = real_text(raw, where, nonnegative=True)
        if not s < 1.0:
            raise InputError(f"{where}: {s:g} must be in [0, 1) (a relative half-width)")
        return s

    if spec is None or spec == "":
        return {}
    if isinstance(spec, (Mapping, int, float)):
        items = dict(spec) if isinstance(spec, Mapping) else {"Fs": spec, "Fc": spec}
        text = ",".join(f"{k}={v}" for k, v in items.items())
    else:
        text = str(spec).strip()
        if "=" not in text:  # one spread for Fs and Fc
            text = f"Fs={text},Fc={text}"
    return parse_pairs(text, "--friction-spread", SPREAD_KEYS, spread, unknown="cannot be spread", example="Fs=0.2")


def growing(t: np.ndarray, q: np.ndarray, qr, window: float = 0.2) -> np.ndarray:
    """Whether the error is not decaying: its peak ``|e|`` over the last ``window`` of the
    horizon is larger than over the ``window`` before it (non-finite counts as growing).

    For a linear loop whose slowest mode is an oscillation this is the sign of its growth
    rate as soon as each window holds one of its peaks: it separates stable from unstable
    loops without the settling-band margin of ``settling_time``.
    """
    e = np.abs(np.atleast_2d(q) - np.asarray(qr, float).reshape(-1, 1))
    T = t[-1] - t[0]
    last = t >= t[-1] - window * T
    prev = (t >= t[-1] - 2 * window * T) & ~last
    with np.errstate(invalid="ignore"):
        a_last, a_prev = e[:, last].max(axis=1), e[:, prev].max(axis=1)
        return ~np.isfinite(a_last) | (a_last > a_prev)


def task_moves(task: Mapping[str, Any]) -> tuple[float, ...]:
    """The signed moves a GAINS.json's task was tuned and verified for (every size in each
    direction; empty when the file has none)."""
    sizes, signs = task.get("moves") or (), task.get("directions") or (1.0,)
    return tuple(float(m) * float(d) for m in sizes for d in signs)


def _inertia_values(inertia: Any) -> tuple[float, ...]:
    if isinstance(inertia, str):
        try:
            from ..tune import parse_inertia_set
        except ImportError:
            from ..tune.problem import parse_inertia_set

        inertia = parse_inertia_set(inertia)
    vals = tuple(float(j) for j in np.atleast_1d(np.asarray(inertia, dtype=float)))
    if not vals or not all(math.isfinite(j) and j > 0 for j in vals):
        raise InputError(f"inertia set {inertia!r}: needs positive, finite values")
    return vals


@dataclass(frozen=True)
class Study:
    """A robustness study: what to simulate, how many cases, how they are drawn.

    Parameters
    ----------
    scheme : Indri or Mallon
        The controller with its gains (and ``Jhat``/``bhat``/``r``).
    inertia : sequence of float or str
        The inertia set [kg m^2/rad] (a string goes through
        :func:`frictune.tune.parse_inertia_set`, e.g. ``"0.013:0.052:5"``).
    samples : int
        Number of cases (rows of the result).
    friction : Friction
        Nominal friction (default: the seed's Table 1).
    friction_spread : dict or str
        Relative spreads, see :func:`parse_spread`.
    step : float or (float, float)
        Step size ``qr - q0`` [rad], fixed or uniform over a range.
    moves : sequence of float, optional
        Signed move sizes [rad] taken in turn instead of ``step`` (a grid axis, the fastest),
        e.g. a tuning's moves in both directions (:meth:`from_gains` takes them from the file).
    horizon, dt : float
        Simulated time and step of the batch simulator [s].
    design : {"random", "grid"}
        Inertias drawn uniformly over the set's range, or taken from the set in turn.
    gain_grid : dict of str to sequence
        Gains varied over a grid (all combinations), e.g. ``{"Kp": [...], "mu": [...]}``.
    seed : int
        Study seed; chunk ``c`` uses ``SeedSequence([seed, c])``.
    chunk_size : int
        Cases per chunk (one vectorised simulation each).
    criteria : Criteria
        Failure definition.
    inertia_sampling : {"uniform", "log"}
        Distribution of random inertias over ``[min, max]`` of the set.
    sampling : Sampling, optional
        Verify the digital controller (:mod:`frictune.model.sampling`: period ``Ts``, encoder,
        delay); ``dt`` is then the plant's substep and must divide ``Ts``. Default: the
        continuous-time controller.
    simulator : {"batch", "exact"}
        ``"batch"``: the vectorised first-order simulator (:func:`frictune.simulation.batch.
        simulate_batch`, step ``dt``): fast for large maps, but its torque peaks and event
        times carry an O(dt) error. ``"exact"``: the event-driven simulator with exact
        set-valued friction (:func:`frictune.simulation.simulate.simulate`, outputs every ``dt``),
        case by case: the reference every tuning answer is verified with.
    """

    scheme: Scheme
    inertia: Any
    samples: int
    friction: Friction = field(default_factory=lambda: Friction.preset("table1"))
    friction_spread: Any = field(default_factory=dict)
    step: Any = 1.0
    horizon: float = 2.0
    dt: float = 1e-3
    design: str = "random"
    gain_grid: Any = field(default_factory=dict)
    seed: int = 0
    chunk_size: int = 500
    criteria: Criteria = field(default_factory=Criteria)
    inertia_sampling: str = "uniform"
    sampling: Sampling | None = None
    simulator: str = "batch"
    moves: Any = ()

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.simulator not in ("batch", "exact"):
            raise InputError(f"--simulator '{self.simulator}': use batch or exact")
        set_(self, "inertia", _inertia_values(self.inertia))
        set_(self, "friction_spread", parse_spread(self.friction_spread))
        if len({"Fs", "Fc"} & set(self.friction_spread)) == 1:
            raise InputError("friction spread: spread Fs and Fc together (static friction must stay >= Coulomb)")
        if not isinstance(self.samples, (int, np.integer)) or self.samples < 1:
            raise InputError(f"--samples must be a positive integer, got {self.samples!r}")
        if not isinstance(self.chunk_size, (int, np.integer)) or self.chunk_size < 1:
            raise InputError(f"--chunk-size must be a positive integer, got {self.chunk_size!r}")
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise InputError(f"--seed must be a non-negative integer, got {self.seed!r}")
        if self.design not in ("random", "grid"):
            raise InputError(f"design '{self.design}': use random or grid")
        if self.inertia_sampling not in ("uniform", "log"):
            raise InputError(f"inertia sampling '{self.inertia_sampling}': use uniform or log")
        step = tuple(float(s) for s in np.atleast_1d(self.step))
        if len(step) not in (1, 2) or not all(math.isfinite(s) and s != 0 for s in step):
            raise InputError(f"step {self.step!r}: give a non-zero size or a (lo, hi) range")
        set_(self, "step", step[0] if len(step) == 1 else step)
        try:
            moves = tuple(float(s) for s in np.atleast_1d(np.asarray(self.moves, float)))
        except (TypeError, ValueError):
            moves = (math.nan,)
        if not all(math.isfinite(s) and s != 0 for s in moves):
            raise InputError(f"moves {self.moves!r}: give non-zero, finite sizes [rad]")
        set_(self, "moves", moves)
        grid = {}
        for k, vals in dict(self.gain_grid).items():
            if k not in self.scheme.gain_names:
                raise InputError(f"--gain-grid: '{k}' is not a gain of the {self.scheme.name} scheme "
                                 f"(use {', '.join(self.scheme.gain_names)})")
            vals = tuple(float(v) for v in np.atleast_1d(vals))
            if not vals or not all(math.isfinite(v) and v > 0 for v in vals):
                raise InputError(f"gain grid {k}: needs positive, finite values")
            grid[k] = vals
        set_(self, "gain_grid", grid)
        for name in ("horizon", "dt"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise InputError(f"--{name} must be a positive number, got {val!r}")
        if self.sampling is not None:
            k = self.sampling.Ts / self.dt
            if abs(k - round(k)) > 1e-9 * k or round(k) < 1:
                raise InputError(f"--dt {self.dt:g} must divide the sample time {self.sampling.Ts:g} s "
                                 f"(e.g. --dt {self.sampling.Ts / max(1, round(k)):g})")

    # ------------------------------------------------------------------ definition
    @property
    def n_chunks(self) -> int:
        """Number of chunks."""
        return -(-self.samples // self.chunk_size)

    def chunk_cases(self, chunk: int) -> range:
        """Case indices of chunk ``chunk``."""
        return range(chunk * self.chunk_size, min((chunk + 1) * self.chunk_size, self.samples))

    def _grid_axes(self) -> list[tuple[str, tuple[float, ...]]]:
        axes = [("J", self.inertia)] if self.design == "grid" else []
        return axes + list(self.gain_grid.items()) + ([("step", self.moves)] if self.moves else [])

    def cases(self, chunk: int) -> pd.DataFrame:
        """The cases of one chunk (a pure function of the study and ``chunk``)."""
        idx = np.arange(self.chunk_cases(chunk).start, self.chunk_cases(chunk).stop)
        n = idx.size
        rng = np.random.default_rng(np.random.SeedSequence([int(self.seed), int(chunk)]))
        cols: dict[str, np.ndarray] = {"case": idx, "chunk": np.full(n, chunk)}
        # random draws, always in the same order
        lo, hi = min(self.inertia), max(self.inertia)
        J = None
        if self.design == "random" and self.inertia_sampling == "uniform":
            J = rng.uniform(lo, hi, n)
        elif self.design == "random":
            J = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
        factors = {k: rng.uniform(1 - s, 1 + s, n) for k, s in sorted(self.friction_spread.items())}
        step = rng.uniform(*self.step, n) if isinstance(self.step, tuple) else np.full(n, self.step)
        # grid axes by mixed radix of the case index, last axis fastest
        rest = idx.copy()
        grid = {}
        for name, vals in reversed(self._grid_axes()):
            grid[name] = np.asarray(vals)[rest % len(vals)]
            rest = rest // len(vals)
        cols["J"] = grid.pop("J") if J is None else J
        jhat = getattr(self.scheme, "Jhat", None)
        cols["Jhat"] = cols["J"] if jhat is None else np.full(n, float(jhat))
        cols["step"] = grid.pop("step") if self.moves else step
        if "Fc" in factors:
            # keep Fs >= Fc on both sides
            pos, neg = self.friction.positive, self.friction.negative
            ratio = min(pos.Fs / pos.Fc if pos.Fc else np.inf, neg.Fs / neg.Fc if neg.Fc else np.inf)
            # (1 - 1e-12): the capped Fc must not exceed Fs by a rounding error
            factors["Fc"] = np.minimum(factors["Fc"], factors["Fs"] * ratio * (1 - 1e-12))
        for k, f in factors.items():
            cols[f"{k}_factor"] = f
        for g in self.scheme.gain_names:
            cols[g] = grid[g] if g in grid else np.full(n, float(getattr(self.scheme, g)))
        return pd.DataFrame(cols)

    def run_chunk(self, chunk: int) -> pd.DataFrame:
        """Simulate one chunk: its cases with all metrics and the ``failed`` column."""
        cases = self.cases(chunk)
        factors = {k: cases[f"{k}_factor"].to_numpy() for k in self.friction_spread}
        friction = self.friction.scaled(**factors) if factors else self.friction
        scheme = self.scheme.with_gains(**{g: cases[g].to_numpy() for g in self.scheme.gain_names})
        if isinstance(scheme, Mallon) and scheme.model_friction is None:
            scheme = replace(scheme, model_friction=self.friction)
        plant = Plant(cases["J"].to_numpy(), friction)
        with np.errstate(over="ignore", invalid="ignore"):
            if self.simulator == "exact":
                res = _exact_batch(scheme, plant, cases, self.horizon, self.dt, self.sampling)
            else:
                res = simulate_batch(scheme, plant, qr=cases["step"].to_numpy(), q0=0.0, horizon=self.horizon,
                                     dt=self.dt, scenarios=cases, sampling=self.sampling)
            band, stuck_tol = self.criteria.tolerances(cases["step"].to_numpy())
            df = res.metrics(band=band, stuck_tol=stuck_tol)
            df["growing"] = growing(res.t, res.q, res.qr)
        df["failed"] = self.criteria.failed(df)
        return df

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (what a resumed run must match)."""
        return to_jsonable({
            **self.scheme.to_dict(), "inertia": list(self.inertia), "samples": int(self.samples),
            "friction": self.friction.to_dict(), "friction_spread": self.friction_spread, "step": self.step,
            **({"moves": list(self.moves)} if self.moves else {}),
            "horizon": self.horizon, "dt": self.dt, "design": self.design, "gain_grid": self.gain_grid,
            "seed": int(self.seed), "chunk_size": int(self.chunk_size), "criteria": self.criteria.to_dict(),
            "inertia_sampling": self.inertia_sampling,
            "sampling": None if self.sampling is None else self.sampling.to_dict(), "simulator": self.simulator,
        })

    @classmethod
    def from_gains(cls, gains: "str | Path | dict", **kwargs: Any) -> "Study":
        """A study of the gains in a GAINS.json (``friction`` from the file unless given)."""
        scheme, doc = load_gains(str(gains) if isinstance(gains, Path) else gains)
        if "friction" not in kwargs and isinstance(doc.get("friction"), dict):
            kwargs["friction"] = Friction.from_dict(doc["friction"])
        if "step" not in kwargs and "moves" not in kwargs:
            kwargs["moves"] = task_moves(doc.get("task") or {})
        return cls(scheme, **kwargs)

    def __str__(self) -> str:
        J = f"J {min(self.inertia):.4g}..{max(self.inertia):.4g}" + (" (grid)" if self.design == "grid" else "")
        spread = ", ".join(f"{k} +-{100 * s:.3g} %" for k, s in self.friction_spread.items()) or "nominal friction"
        grid = "; grid " + " x ".join(f"{k}[{len(v)}]" for k, v in self.gain_grid.items()) if self.gain_grid else ""
        digital = f"; {self.sampling.describe()}" if self.sampling is not None else ""
        return (f"{self.scheme}: {self.samples} cases, {J}, {spread}, {self._moves_text()}, "
                f"{self.horizon:g} s at dt {self.dt:g} s, seed {self.seed}{grid}{digital}")

    def _moves_text(self) -> str:
        if self.moves:
            return "moves " + ", ".join(f"{m:+g}" for m in self.moves) + " rad"
        return f"step {self.step}"

    # ------------------------------------------------------------------ execution
    def run(self, out: "str | Path | None" = None, backend: Any = None, workers: int | None = None,
            scheduler: str | None = None, progress: bool | None = None, force: bool = False,
            before: Callable[[], None] | None = None) -> "StudyResult":
        """Run the study (see :func:`run_study`)."""
        return run_study(self, out, backend, workers, scheduler, progress, force, before)


def run_study(study: Study, out: "str | Path | None" = None, backend: Any = None, workers: int | None = None,
              scheduler: str | None = None, progress: bool | None = None, force: bool = False,
              before: Callable[[], None] | None = None) -> "StudyResult":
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
    before : callable, optional
        Called once every check has passed (the store recognised, the backend reached),
        before the first chunk: what a command says about the run, after its refusals.

    Returns
    -------
    StudyResult
    """
    from ..backends import Backend, get_backend

    store = _Store(out, study.to_dict(), study.chunk_cases, study.cases(0).columns) if out is not None else None
    # every check before any file changes: the store recognised, the backend reached
    keep = store.check(force) if store is not None else None
    parts: list[pd.DataFrame] = []
    t0 = time.perf_counter()
    owned = not isinstance(backend, Backend)
    be = get_backend(backend, workers, scheduler)
    try:
        done = store.prepare(force, keep) if store is not None else set()
        todo = [c for c in range(study.n_chunks) if c not in done]
        if before is not None:
            before()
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
