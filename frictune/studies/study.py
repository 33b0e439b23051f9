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

A case fails (column ``failed``) by :class:`Criteria`: by default when it does not settle
within the horizon, ends stuck with an error, hunts in a limit cycle or diverges.

With ``out=`` the results are appended to a CSV file chunk by chunk (with a
``<out>.study.json`` beside it describing the study). Running the same study again on the
same file resumes: complete chunks are kept, a chunk cut by an interruption is dropped and
run again, and the finished file is sorted by case, so it is identical to an
uninterrupted run.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from ..errors import InputError
from ..model.friction import Friction, StribeckSide
from ..model.sampling import Sampling
from ..model.schemes import Mallon, Plant, Scheme, load_gains
from ..outputs import atomic_write, to_jsonable, write_json
from ..plotting import finish, stacked
from ..simulation.batch import simulate_batch
from ..simulation.metrics import METRIC_NAMES
from ..simulation.results import BatchResult
from ..validate import parse_pairs, real_text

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


#: Failure symptoms a :class:`Criteria` can count (columns of the result table).
SYMPTOMS = ("not_settled", "stuck", "limit_cycle", "diverged", "growing")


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


@dataclass(frozen=True)
class Criteria:
    """When a case counts as a failure.

    Parameters
    ----------
    symptoms : tuple of str
        Which symptoms fail a case, from :data:`SYMPTOMS`: ``not_settled`` (outside the
        settling band at the end of the horizon), ``stuck`` (at rest with an error),
        ``limit_cycle``, ``diverged`` (see :mod:`frictune.simulation.metrics`) and ``growing`` (see
        :func:`growing`). Default: all but ``growing``.
    max_settling_time : float, optional
        Largest acceptable settling time [s].
    max_overshoot : float, optional
        Largest acceptable overshoot [%].
    max_torque : float, optional
        Actuator limit [N m]: a larger ``max |tau|`` fails.
    max_final_error : float, optional
        Largest acceptable ``|final_error|`` [rad] at the end of the horizon (a tuning
        spec's ``final_error``; then leave ``stuck`` out of ``symptoms`` to accept a final
        stick within it).
    band : float, optional
        Settling band as a fraction of ``|step|`` for ``settling_time`` and ``not_settled``
        (default 2 %, :mod:`frictune.simulation.metrics`).
    stuck_tol : float, optional
        Final error [rad] above which a final rest counts as ``stuck`` (default 1e-4
        ``|step|``); a tuning spec's ``final_error``.

    A non-finite result always fails.
    """

    symptoms: tuple[str, ...] = ("not_settled", "stuck", "limit_cycle", "diverged")
    max_settling_time: float | None = None
    max_overshoot: float | None = None
    max_torque: float | None = None
    max_final_error: float | None = None
    band: float | None = None
    stuck_tol: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "symptoms", tuple(self.symptoms))
        bad = [s for s in self.symptoms if s not in SYMPTOMS]
        if bad:
            raise InputError(f"unknown failure symptom(s) {', '.join(bad)}: use {', '.join(SYMPTOMS)}")

    def failed(self, df: pd.DataFrame) -> np.ndarray:
        """Boolean array: which rows of a study's table fail."""
        ts = df["settling_time"].to_numpy(float)
        bad = ~np.isfinite(df["final_error"].to_numpy(float))
        for s in self.symptoms:
            bad |= np.isnan(ts) if s == "not_settled" else df[s].to_numpy(bool)
        if self.max_settling_time is not None:
            bad |= ~(ts <= self.max_settling_time)
        if self.max_overshoot is not None:
            bad |= ~(df["overshoot"].to_numpy(float) <= self.max_overshoot)
        if self.max_torque is not None:
            bad |= ~(df["max_torque"].to_numpy(float) <= self.max_torque)
        if self.max_final_error is not None:
            bad |= ~(np.abs(df["final_error"].to_numpy(float)) <= self.max_final_error)
        return bad

    def to_dict(self) -> dict[str, Any]:
        return {"symptoms": list(self.symptoms), "max_settling_time": self.max_settling_time,
                "max_overshoot": self.max_overshoot, "max_torque": self.max_torque,
                "max_final_error": self.max_final_error, "band": self.band, "stuck_tol": self.stuck_tol}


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
        grid = {}
        for k, vals in dict(self.gain_grid).items():
            if k not in self.scheme.gain_names:
                raise InputError(f"gain grid: '{k}' is not a gain of the {self.scheme.name} scheme "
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
        return axes + list(self.gain_grid.items())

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
        cols["step"] = step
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
                res = _exact_batch(scheme, plant, cases, self)
            else:
                res = simulate_batch(scheme, plant, qr=cases["step"].to_numpy(), q0=0.0, horizon=self.horizon,
                                     dt=self.dt, scenarios=cases, sampling=self.sampling)
            crit = self.criteria
            band = None if crit.band is None else crit.band * np.abs(cases["step"].to_numpy())
            df = res.metrics(band=band, stuck_tol=crit.stuck_tol)
            df["growing"] = growing(res.t, res.q, res.qr)
        df["failed"] = self.criteria.failed(df)
        return df

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (what a resumed run must match)."""
        return to_jsonable({
            **self.scheme.to_dict(), "inertia": list(self.inertia), "samples": int(self.samples),
            "friction": self.friction.to_dict(), "friction_spread": self.friction_spread, "step": self.step,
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
        return cls(scheme, **kwargs)

    def __str__(self) -> str:
        J = f"J {min(self.inertia):.4g}..{max(self.inertia):.4g}" + (" (grid)" if self.design == "grid" else "")
        spread = ", ".join(f"{k} +-{100 * s:.3g} %" for k, s in self.friction_spread.items()) or "nominal friction"
        grid = "; grid " + " x ".join(f"{k}[{len(v)}]" for k, v in self.gain_grid.items()) if self.gain_grid else ""
        digital = f"; {self.sampling.describe()}" if self.sampling is not None else ""
        return (f"{self.scheme}: {self.samples} cases, {J}, {spread}, step {self.step}, "
                f"{self.horizon:g} s at dt {self.dt:g} s, seed {self.seed}{grid}{digital}")

    # ------------------------------------------------------------------ execution
    def run(self, out: "str | Path | None" = None, backend: Any = None, workers: int | None = None,
            scheduler: str | None = None, progress: bool | None = None, force: bool = False) -> "StudyResult":
        """Run the study (see :func:`run_study`)."""
        return run_study(self, out, backend, workers, scheduler, progress, force)


# ---------------------------------------------------------------------- incremental store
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


def _read_csv(path: Path) -> pd.DataFrame:
    """Read a results CSV with floats exactly as written (pandas >= 3 does by default)."""
    if int(pd.__version__.split(".")[0]) < 3:
        return pd.read_csv(path, float_precision="round_trip")
    return pd.read_csv(path)


class _Store:
    """Chunks appended to a CSV file; a sidecar JSON holds the study they belong to."""

    def __init__(self, path: "str | Path", study: Study) -> None:
        self.path = Path(path)
        self.meta = self.path.with_name(self.path.name + ".study.json")
        self.study = study
        self.columns: list[str] | None = None

    def open(self, force: bool) -> set[int]:
        """Prepare the file; return the chunks already complete in it."""
        if self.path.suffix.lower() != ".csv":
            raise InputError(f"--out {self.path}: use a .csv file name")
        if self.path.parent and not self.path.parent.exists():
            raise InputError(f"{self.path}: folder {self.path.parent} does not exist")
        want = self.study.to_dict()
        if force:
            for p in (self.path, self.meta):
                p.unlink(missing_ok=True)
        if self.path.exists():
            if not self.meta.exists():
                raise InputError(f"{self.path}: file exists and is not a study's results; pass --force to overwrite it")
            if json.loads(self.meta.read_text()) != want:
                raise InputError(f"{self.path}: holds results of a different study; pass --force to start over "
                                 "or choose another --out")
            return self._repair()
        write_json(self.meta, want, force=True)
        return set()

    def _repair(self) -> set[int]:
        """Cut a half-written last line, drop incomplete chunks, return the complete ones."""
        with open(self.path, "rb+") as fh:
            data = fh.read()
            if data and not data.endswith(b"\n"):
                fh.truncate(data.rfind(b"\n") + 1)
        if self.path.stat().st_size == 0:
            self.path.unlink()
            return set()
        df = self._read()
        self.columns = list(df.columns)
        done = set()
        for chunk, rows in df.groupby("chunk"):
            expect = self.study.chunk_cases(int(chunk))
            if len(rows) == len(expect) and set(rows["case"]) == set(expect):
                done.add(int(chunk))
        keep = df["chunk"].isin(done)
        if not keep.all():
            atomic_write(self.path, lambda p: df[keep].to_csv(p, index=False), force=True)
        return done

    def _read(self) -> pd.DataFrame:
        return _read_csv(self.path)

    def append(self, df: pd.DataFrame) -> None:
        """Append one chunk in a single write, flushed to disk."""
        header = not self.path.exists()
        if self.columns is None:
            self.columns = list(df.columns)
        text = df[self.columns].to_csv(index=False, header=header)
        with open(self.path, "a") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    def finish(self) -> pd.DataFrame:
        """The whole table sorted by case (the file is rewritten in that order)."""
        df = self._read().sort_values("case", kind="stable").reset_index(drop=True)
        atomic_write(self.path, lambda p: df.to_csv(p, index=False), force=True)
        return df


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


# ---------------------------------------------------------------------- results
@dataclass(frozen=True)
class FailureRate:
    """A failure-rate estimate with its confidence interval.

    Attributes
    ----------
    failures, n : int
        Failed cases and cases.
    rate : float
        ``failures / n``.
    low, high : float
        Confidence interval of the rate.
    confidence : float
        Its level (e.g. 0.95).
    method : str
        ``"wilson"`` or ``"exact"`` (Clopper-Pearson).
    """

    failures: int
    n: int
    rate: float
    low: float
    high: float
    confidence: float
    method: str

    @classmethod
    def estimate(cls, failures: int, n: int, confidence: float = 0.95, method: str = "wilson") -> "FailureRate":
        """From counts, with :meth:`scipy.stats.binomtest(...).proportion_ci`."""
        from scipy.stats import binomtest

        if method not in ("wilson", "exact"):
            raise InputError(f"confidence interval method '{method}': use wilson or exact")
        if n < 1:
            raise InputError("failure rate of an empty set of cases")
        ci = binomtest(int(failures), int(n)).proportion_ci(confidence_level=confidence, method=method)
        return cls(int(failures), int(n), failures / n, float(ci.low), float(ci.high), confidence, method)

    def __str__(self) -> str:
        name = "Wilson" if self.method == "wilson" else "Clopper-Pearson"
        return (f"{100 * self.rate:.3g} % ({self.failures} of {self.n}; {100 * self.confidence:.3g} % {name} CI "
                f"{100 * self.low:.3g}-{100 * self.high:.3g} %)")


_UNITS = {"settling_time": "s", "overshoot": "%", "final_error": "rad", "max_torque": "N m", "ise": "rad^2 s",
          "itae": "rad s^2"}
_SUMMARY = (("settling_time", "settling time [s]"), ("overshoot", "overshoot [%]"),
            ("abs_final_error", "|final error| [rad]"), ("max_torque", "max |tau| [N m]"), ("ise", "ISE [rad^2 s]"))


@dataclass
class StudyResult:
    """The result table of a study (one row per case: parameters, metrics, ``failed``).

    Attributes
    ----------
    table : DataFrame
        Sorted by ``case``.
    study : Study or None
        The study (None when read from a file alone).
    info : dict
        Backend, elapsed time, chunks run and resumed, output file.
    """

    table: pd.DataFrame
    study: Study | None = None
    info: dict = field(default_factory=dict)

    @classmethod
    def from_csv(cls, path: "str | Path") -> "StudyResult":
        """Read a results CSV written by a study."""
        p = Path(path)
        if not p.is_file():
            raise InputError(f"{p}: results file not found")
        return cls(_read_csv(p), None, {"out": str(p)})

    def __len__(self) -> int:
        return len(self.table)

    def to_pandas(self) -> pd.DataFrame:
        """The result table (a copy)."""
        return self.table.copy()

    def failure_rate(self, confidence: float = 0.95, method: str = "wilson", where=None) -> FailureRate:
        """Failure rate with a Wilson (default) or Clopper-Pearson (``"exact"``) interval.

        ``where`` (a boolean mask or a query string) restricts the cases.
        """
        df = self._select(where)
        return FailureRate.estimate(int(df["failed"].sum()), len(df), confidence, method)

    def _select(self, where) -> pd.DataFrame:
        if where is None:
            return self.table
        return self.table.query(where) if isinstance(where, str) else self.table[np.asarray(where, bool)]

    def summary(self, where=None) -> pd.DataFrame:
        """Statistics of the main metrics over all cases (NaN settling times excluded)."""
        df = self._select(where).assign(abs_final_error=lambda d: d["final_error"].abs())
        rows = {}
        for key, label in _SUMMARY:
            x = df[key].to_numpy(float)
            x = x[np.isfinite(x)]
            stats = (x.size, *(np.percentile(x, [50, 95]) if x.size else (np.nan, np.nan)),
                     x.mean() if x.size else np.nan, x.max() if x.size else np.nan)
            rows[label] = dict(zip(("cases", "median", "p95", "mean", "max"), stats))
        return pd.DataFrame(rows).T.astype({"cases": int})

    def counts(self, where=None) -> pd.Series:
        """How many cases fail, and by which symptom."""
        df = self._select(where)
        return pd.Series({"cases": len(df), "failed": int(df["failed"].sum()),
                          "not settled": int(df["settling_time"].isna().sum()),
                          "stuck": int(df["stuck"].sum()), "limit cycle": int(df["limit_cycle"].sum())})

    def by(self, column: str = "J", bins: int | Sequence[float] = 10, confidence: float = 0.95) -> pd.DataFrame:
        """Failure rate (with CI) and median metrics per bin of ``column`` (or per value when few)."""
        df = self.table
        if column not in df:
            raise InputError(f"no column '{column}' in the results (have {', '.join(df.columns)})")
        values = np.unique(df[column])
        if isinstance(bins, int) and values.size <= bins:
            key = df[column]
        else:
            key = pd.cut(df[column], bins, include_lowest=True)
        rows = []
        for k, g in df.groupby(key, observed=True):
            fr = FailureRate.estimate(int(g["failed"].sum()), len(g), confidence)
            mid = k.mid if isinstance(k, pd.Interval) else k
            rows.append({column: mid, "cases": len(g), "failure_rate": fr.rate, "low": fr.low, "high": fr.high,
                         "median_settling_time": g["settling_time"].median(),
                         "median_abs_final_error": g["final_error"].abs().median()})
        return pd.DataFrame(rows)

    def __str__(self) -> str:
        return self.report()

    def report(self) -> str:
        """The study, the failure rate with its interval, the symptoms, the metric
        statistics (:meth:`summary`) and how it ran."""
        head = str(self.study) if self.study is not None else f"{len(self)} cases from {self.info.get('out')}"
        c = self.counts()
        lines = [head, f"failure rate: {self.failure_rate()}",
                 f"  not settled {c['not settled']}, stuck {c['stuck']}, limit cycle {c['limit cycle']}",
                 self.summary().to_string(float_format=lambda x: f"{x:.4g}")]
        if "elapsed" in self.info:
            lines.append(f"{self.info['chunks_run']} chunks run in {self.info['elapsed']:.3g} s on "
                         f"{self.info['backend']}, {self.info['chunks_resumed']} resumed from disk")
        return "\n".join(lines)

    def __repr__(self) -> str:
        if not len(self):
            return "StudyResult(no cases)"
        what = f"{self.study.scheme.name}, " if self.study is not None else ""
        st = self.table["settling_time"]
        settle = f", median settling {st.median():.3g} s" if st.notna().any() else ""
        return f"StudyResult({what}{len(self)} cases, failure rate {self.failure_rate()}{settle})"

    # ------------------------------------------------------------------ plots
    def plot(self, metric: str = "settling_time", x: str = "J", path=None, bins: int = 12, title: str | None = None):
        """Metric vs inertia (failed cases marked) above the failure rate per bin with its CI."""
        if metric not in self.table:
            raise InputError(f"no metric '{metric}' (use one of {', '.join(METRIC_NAMES)})")
        df = self.table
        fig, ax = stacked(2, path)
        ok, bad = df[~df["failed"]], df[df["failed"]]
        y = (lambda d: d[metric].abs()) if metric == "final_error" else (lambda d: d[metric])
        ax[0].plot(ok[x], y(ok), ".", ms=3, alpha=0.6, label=f"passed ({len(ok)})")
        ax[0].plot(bad[x], y(bad), "x", ms=3, color="C3", alpha=0.6, label=f"failed ({len(bad)})")
        if metric in ("final_error", "ise", "itae"):
            ax[0].set_yscale("log")
        label = "|final error|" if metric == "final_error" else metric.replace("_", " ")
        ax[0].set_ylabel(f"{label} [{_UNITS[metric]}]" if metric in _UNITS else label)
        ax[0].legend(fontsize=8)
        b = self.by(x, bins)
        ax[1].errorbar(b[x], b["failure_rate"], yerr=[b["failure_rate"] - b["low"], b["high"] - b["failure_rate"]],
                       fmt="o-", capsize=3)
        ax[1].set_ylim(-0.03, 1.03)
        ax[1].set_ylabel("failure rate (95 % CI)")
        ax[1].set_xlabel(f"{x} [kg m^2/rad]" if x == "J" else x)
        fig.suptitle(title or (str(self.study.scheme) if self.study is not None else metric))
        return finish(fig, path)

    def plot_map(self, x: str, y: str, path=None, title: str | None = None, log: bool = True):
        """Stability map: failure rate over a grid of two gains (or any two grid columns)."""
        for c in (x, y):
            if c not in self.table:
                raise InputError(f"no column '{c}' in the results")
        rate = self.table.pivot_table(index=y, columns=x, values="failed", aggfunc="mean")
        fig, ax = stacked(1, path)
        fig.set_size_inches(7, 4.5)
        xs, ys = rate.columns.to_numpy(float), rate.index.to_numpy(float)
        m = ax.pcolormesh(xs, ys, rate.to_numpy(float), shading="nearest", cmap="RdYlGn_r", vmin=0, vmax=1)
        fig.colorbar(m, ax=ax, label="failure rate")
        if log:
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        n = int(self.table.groupby([x, y]).size().min())
        ax.set_title(title or f"failure rate over {x} and {y} ({n}+ cases per cell)")
        return finish(fig, path)


def summary_dict(result: StudyResult, confidence: float = 0.95, method: str = "wilson") -> dict[str, Any]:
    """JSON-ready summary: study, failure rate with CI, counts, metric statistics."""
    fr = result.failure_rate(confidence, method)
    return to_jsonable({
        "study": result.study.to_dict() if result.study is not None else None,
        "failure_rate": {"rate": fr.rate, "low": fr.low, "high": fr.high, "confidence": fr.confidence,
                         "method": fr.method, "failures": fr.failures, "cases": fr.n},
        "counts": result.counts().to_dict(), "metrics": result.summary().to_dict(orient="index"),
        "run": result.info,
    })

