"""Re-verification of tuned gains with the exact, set-valued event-driven simulator.

With a :class:`~frictune.model.sampling.Sampling` the simulated loop is the drive's: the
controller runs every ``Ts`` on encoder counts with the torque held between samples.

Every tuning scenario and a denser grid over the inertia set (``dense_factor`` x as many
inertias, ends included, every friction level, move size and direction) is simulated with
:func:`frictune.simulation.simulate.simulate` over the verification horizon (30 s: long
enough to see hunting; rest phases cost little); the metrics come from
:mod:`frictune.simulation.metrics`, each move judged in its in-position window. Each row
is judged against the :class:`Spec`; for the tuning scenarios of the largest move the
NLP's prediction (trajectory and cost, at the final eps) is compared with the exact
simulation over the tuning horizon (the smoothed friction of the NLP creeps where the
exact law sticks, so on the small moves the two are not meant to agree). The linearised
loop of every verified inertia gets its sensitivity peak and margins
(:mod:`frictune.model.frequency`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from ..backends import InProcessBackend, ThreadBackend
from ..model.frequency import margins
from ..model.sampling import Sampling, angle_text, realisability
from ..simulation.batch import simulate_batch
from ..simulation.metrics import step_metrics
from ..simulation.simulate import simulate
from ..verification.verdict import reason_counts
from .problem import TuneProblem

__all__ = ["Verification", "verify", "verification_grid", "spec_margin", "scenario_cost", "side_by_side",
           "variant_check", "variant_runs", "variant_verdict", "variant_step", "presliding_verdicts"]


def scenario_cost(problem: TuneProblem, t, q, tau, qr, q0=0.0) -> float:
    """The tuning cost of one trajectory over the tuning horizon (as the NLP defines it).

    Tracking (ISE or ITAE from :func:`frictune.simulation.metrics.step_metrics`, trapezoidal),
    divided by ``move^2`` (ITAE ``|move|``), plus ``effort * int (tau/tau_max)^2 dt``.
    """
    t, q, tau = (np.asarray(a, float) for a in (t, q, tau))
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(tau))):
        return float("inf")  # a diverged run
    keep = t <= problem.horizon + 1e-12
    t, q, tau = t[keep], q[keep], tau[keep]
    m = step_metrics(t, q, np.zeros_like(q), tau, qr, q0)
    y = (tau / problem.tau_max) ** 2
    effort = float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))
    move = abs(float(qr) - float(q0))
    return float(m[problem.cost][0]) / move ** (2 if problem.cost == "ise" else 1) + problem.effort * effort


#: Integrator tolerances with a standstill band. Mallon's observer state z = vhat - L q is
#: about L |q|, so a relative tolerance on z is a much coarser one on vhat, and the band's
#: steep slope Fs/w turns that into torque noise at rest (false chatter): docs/design.md,
#: "Standstill band", and docs/performance.md for the measurement. Without a band (the
#: exact switching law) the simulator's own tolerances hold (1e-9, 1e-12): the tight ones
#: made Mallon's verification twice as slow for nothing.
RTOL, ATOL = 1e-12, 1e-15


def _run(args):
    """One scenario: its simulation, metrics, tuning cost and time at the torque limit, the result kept
    only up to its final rest (the rest is constant, or an Indri ramp inside the friction
    band, and would hold 30 s of samples per row)."""
    pr, scheme, plant, qr, horizon, dt, sampling, window = args
    tight = float(getattr(scheme, "standstill", 0.0) or 0.0) > 0.0
    tol = {"rtol": RTOL, "atol": ATOL} if tight else {}
    res = simulate(scheme, plant, qr=qr, horizon=horizon, dt_out=dt, sampling=sampling, **tol)
    m = res.metrics(band=window, stuck_tol=window).to_dict()
    m["cost"] = scenario_cost(pr, res.t, res.q, res.tau, res.qr, res.q0)  # on the whole run, not the compact one
    tm = float(getattr(scheme, "tau_max", np.inf))
    at_limit = np.abs(res.tau[:-1]) >= tm * (1 - 1e-9)
    m["time_at_limit"] = float(np.sum(np.diff(res.t)[at_limit])) if np.isfinite(tm) else 0.0
    m["rest_from"] = res.rest_from()
    return res.compact(), m


def _simulate_all(jobs, workers: int):
    """Run the scenarios in job order on ``workers`` threads (:class:`~frictune.backends.
    ThreadBackend`): the compiled engine's kernels release the GIL, so threads overlap them
    without a process pool's start-up and the pickling of every result (measured:
    benchmarks/bench_backends.py)."""
    backend = ThreadBackend(workers) if workers > 1 and len(jobs) > 1 else InProcessBackend()
    with backend:
        return backend.map(_run, jobs)


#: numeric columns of a verification row (NaN when the simulation could not be completed)
_NUMBERS = ("settling_time", "entry_time", "overshoot", "final_error", "max_torque", "ise", "itae", "chatter",
            "torque_rms", "time_at_limit", "rest_from", "cost", "nlp_cost", "cost_gap", "q_gap")


@dataclass
class Verification:
    """Outcome of the exact re-verification.

    Attributes
    ----------
    table : DataFrame
        One row per verified scenario: ``J``, ``scale``, ``qr``, ``grid`` ("tuning" or
        "dense"), the metrics, ``cost`` (exact, tuning horizon), the NLP gap columns
        (``nlp_cost``, ``cost_gap``, ``q_gap``; tuning rows only), ``passed`` and ``reason``.
    passed : bool
        Whether every row passed.
    failures : list of str
        One readable line per failed row.
    worst_cost : float
        Largest exact cost over all rows (the verified worst case).
    results : list
        The :class:`~frictune.simulation.results.SimulationResult` of every row (same order; None
        where the simulation stopped, e.g. on a Zeno cascade of events).
    label : str
        Name of the design.
    sampling : Sampling or None
        The digital implementation simulated (None: continuous time).
    realisability : list of str
        Why the gains are too fast for ``sampling.Ts`` on some verified plant (poles beyond
        ``POLE_LIMIT / Ts``); empty when they are not, or in continuous time.
    margins : list of Margins
        The linearised loop's sensitivity peak and margins at every verified inertia
        (:func:`frictune.model.frequency.margins`; the sampled loop's for a drive).
    variant : str
        What the moves also ran on (:func:`variant_check`: "on the two-mass axis", "with
        LuGre presliding of ..."; empty: the rigid axis only); the table's
        ``variant_settling`` and ``variant_passed`` columns.
    variant_simulator : str
        Which simulator ran the variant ("exact sampled simulator" or "batch simulator").
    """

    table: pd.DataFrame
    passed: bool
    failures: list
    worst_cost: float
    results: list = field(default_factory=list, repr=False)
    label: str = ""
    sampling: Sampling | None = None
    realisability: list = field(default_factory=list)
    margins: list = field(default_factory=list)
    variant: str = ""
    variant_simulator: str = "batch simulator"

    @property
    def loop(self) -> str:
        """``"continuous"`` or ``"sampled"``."""
        return "continuous" if self.sampling is None else "sampled"

    def to_dict(self) -> dict:
        rows = self.table.to_dict(orient="records")
        return {"loop": self.loop, "sampling": None if self.sampling is None else self.sampling.to_dict(),
                "passed": self.passed, "worst_cost": self.worst_cost, "failures": self.failures,
                "realisability": self.realisability, "margins": [m.to_dict() for m in self.margins],
                "slowest": self.slowest(), "scenarios": rows}

    def slowest(self) -> dict:
        """Per move size [rad]: the worst settling time [s] (None: some scenario never
        settles) and the largest ``|final error|`` [rad] over the verified scenarios."""
        out = {}
        for move, g in self.table.groupby("move", sort=True):
            st = g.settling_time
            out[f"{move:.6g}"] = {"settle": None if st.isna().any() else float(st.max()),
                                  "final_error": float(g.final_error.abs().max()),
                                  "time_at_limit": float(g.time_at_limit.max())}
        return out

    def summary(self) -> str:
        t = self.table
        n_fail = int((~t["passed"]).sum())
        per = "; ".join(f"{float(m):.3g} rad: " + ("never (some)" if v["settle"] is None else f"{v['settle']:.3g} s")
                        for m, v in reversed(list(self.slowest().items())))
        ms = max((m.ms for m in self.margins), default=np.nan)
        return (
            f"{len(t)} scenarios ({int((t.grid == 'tuning').sum())} tuning + {int((t.grid == 'dense').sum())} dense), "
            f"{n_fail} failed; slowest settling per move {per}; max |final error| {t.final_error.abs().max():.2e} "
            f"rad, max |tau| {t.max_torque.max():.3g} N m, max chatter {t.chatter.max():.3g} sign changes/s after "
            f"settling, Ms <= {ms:.3g}, verified worst cost {self.worst_cost:.5g}" + self._variant_summary()
        )

    def _variant_summary(self) -> str:
        t = self.table
        if "variant_passed" not in t:
            return ""
        st, n_fail = t.variant_settling, int((~t.variant_passed).sum())
        slow = f", slowest settling {st.max():.3g} s" if not st.isna().any() else ""
        why = f" ({reason_counts(t.variant_reason)})" if n_fail and "variant_reason" in t else ""
        return f"; {self.variant or 'on the variant axis'} ({self.variant_simulator}): {n_fail} failed{why}{slow}"

    def __repr__(self) -> str:
        t = self.table
        return (f"Verification({self.label + ', ' if self.label else ''}{self.loop} loop, "
                f"{'PASSED' if self.passed else 'FAILED'}, {len(t)} scenarios, {int((~t['passed']).sum())} failed, "
                f"worst cost {self.worst_cost:.4g})")

    def to_pandas(self) -> pd.DataFrame:
        """The verification table (a copy): one row per scenario, see ``table``."""
        return self.table.copy()

    def _draw(self, ax, scale=None) -> None:
        """The exact responses on two axes: error over ``scale`` (default ``|q_r|`` of each
        row) and torque; colour by J on a log scale, failed rows red, tuning rows thicker."""
        import matplotlib

        cmap = matplotlib.colormaps["viridis"]
        Js = self.table.J.to_numpy(float)
        lo, hi = np.log(Js.min()), np.log(Js.max())
        for r, res in zip(self.table.itertuples(), self.results):
            if res is None:
                continue
            col = "C3" if not r.passed else cmap(0.5 if hi == lo else (np.log(r.J) - lo) / (hi - lo))
            lw = 1.2 if r.grid == "tuning" else 0.6
            ax[0].plot(res.t, (res.q - res.qr) / (abs(r.qr) if scale is None else scale), color=col, lw=lw)
            ax[1].plot(res.t, res.tau, color=col, lw=lw)
        for a in ax:  # the motion, not the 30 s of rest after it
            a.set_xlim(0.0, self.motion_end())

    def motion_end(self) -> float:
        """A time [s] after which every verified response rests (at least the settling spec)."""
        t = self.table
        ends = pd.concat([t.rest_from, t.settling_time]).dropna()
        return float(min(max(1.2 * ends.max(), 0.1) if len(ends) else 1.0, t.rest_from.max() if
                         t.rest_from.notna().all() else np.inf, max((r.t[-1] for r in self.results if r is not None),
                                                                    default=1.0)))

    def plot(self, path=None):
        """Exact error (relative to the step) and torque of every verified scenario, coloured
        by J (light = large), failed scenarios red. Saved to ``path`` when given."""
        from ..plotting import finish, stacked

        fig, ax = stacked(2, path)
        self._draw(ax)
        ax[0].set_ylabel("(q - q_r)/|q_r|")
        ax[0].set_ylim(-1.05, 1.05)
        ax[1].set_ylabel("tau [N m]")
        ax[1].set_xlabel("t [s]  (colour: J, light = large; red: failed)")
        n_fail = int((~self.table["passed"]).sum())
        loop = self.loop + ("" if self.sampling is None else f" ({self.sampling.describe()})")
        fig.suptitle(f"verification{' of ' + self.label if self.label else ''}, {loop} loop: "
                     f"{'PASSED' if self.passed else 'FAILED'}, {n_fail} of {len(self.table)} scenarios fail",
                     fontsize=9)
        return finish(fig, path)

    def __str__(self) -> str:
        return self.report()

    def report(self) -> str:
        """Verdict, summary, the table of every scenario, realisability notes and failures."""
        cols = ["grid", "J", "scale", "qr", "window", "settling_time", "overshoot", "final_error", "max_torque",
                "time_at_limit", "stuck", "limit_cycle", "diverged", "chatter", "cost", "cost_gap", "q_gap", "passed"]
        cols = [c for c in cols if c in self.table]
        with pd.option_context("display.width", 160, "display.max_rows", 200, "display.float_format", "{:.4g}".format):
            body = self.table[cols].to_string(index=False)
        loop = "continuous loop" if self.sampling is None else f"sampled loop ({self.sampling.describe()})"
        head = f"verification{' of ' + self.label if self.label else ''}, {loop}: {'PASSED' if self.passed else 'FAILED'}"
        lines = [head, self.summary(), body]
        if self.margins:
            lines.append("linear loop per inertia (sensitivity peak, margins): " + "; ".join(
                f"J={m.J:.4g}: Ms {m.ms:.3g} at {m.w_ms:.3g} rad/s, GM {m.gain_margin:.3g}, PM {m.phase_margin:.3g} deg, "
                f"DM {1e3 * m.delay_margin:.3g} ms" for m in self.margins))
        if self.realisability:
            lines.append("not realisable at this sample time:")
            lines += [f"  - {m}" for m in self.realisability]
        if self.failures:
            lines.append("failures:")
            lines += [f"  - {f}" for f in self.failures]
        return "\n".join(lines)


def verification_grid(problem: TuneProblem, scenarios: pd.DataFrame | None = None, dense: bool = True) -> pd.DataFrame:
    """The scenarios verification simulates: the tuning ones (``scenarios``, default the
    problem's) as grid "tuning", and the dense inertia grid over every friction level and
    direction as grid "dense" (those not already tuned for)."""
    pr = problem.resolve()
    tun = pr.with_windows(pr.scenarios() if scenarios is None else scenarios)
    frames = [tun[["J", "scale", "fc_scale", "qr", "move", "window"]].assign(grid="tuning")]
    if dense:
        d = pr.scenarios(pr.dense_inertias())
        key = set(zip(*(np.round(tun[c].to_numpy(float), 12) for c in ("J", "scale", "fc_scale", "qr"))))
        keep = [k not in key for k in zip(*(np.round(d[c].to_numpy(float), 12) for c in ("J", "scale", "fc_scale", "qr")))]
        if any(keep):
            frames.append(d[keep].assign(grid="dense"))
    return pd.concat(frames, ignore_index=True)


#: the verification's output step: 1 ms, finer on a tuning horizon shorter than this many ms
#: (the response's settling and overshoot are read on it)
OUTPUT_STEPS = 320


def verify(problem: TuneProblem, gains: dict, nlp=None, dense: bool = True, workers: int | None = None,
           label: str = "", check_gap: bool = True, sampling: Sampling | None = None,
           scenarios: pd.DataFrame | None = None, grid: pd.DataFrame | None = None,
           variant: bool = True) -> Verification:
    """Simulate ``gains`` exactly on every scenario and judge them against the spec.

    Parameters
    ----------
    problem : TuneProblem
        The task (scenarios, spec, horizons).
    gains : dict
        Gains of ``problem.scheme``.
    nlp : NLPSolution, optional
        The NLP's prediction on the tuning scenarios (in the order of ``scenarios``); its
        cost and trajectory are compared with the simulation (``cost_gap`` relative,
        ``q_gap`` max |dq| [rad]).
    dense : bool
        Also verify on the dense grid (:meth:`TuneProblem.dense_inertias`).
    workers : int, optional
        Workers for the simulations (default: up to 2).
    label : str
        Name of the design (for the report).
    check_gap : bool
        Count a cost gap above ``spec.gap_tol`` as a failure (only with ``nlp``).
    sampling : Sampling, optional
        Simulate the drive's sampled, quantised loop instead of the continuous one (the
        plant and its set-valued friction stay exact between samples).
    scenarios : DataFrame, optional
        The tuning scenarios (default: the problem's); the NLP's when it was given more.
    grid : DataFrame, optional
        Exactly these rows instead (columns ``J``, ``scale``, ``fc_scale``, ``qr``,
        ``grid``, optionally ``move`` and ``window``), e.g. the points of an interval search.
    variant : bool
        Also run every move on the axis the rigid model leaves out (``problem.resonance``,
        ``problem.presliding``: :func:`variant_check`); the tuner asks it of the deciding
        loop only (the drive's sampled one when there is one).

    Returns
    -------
    Verification
    """
    pr = problem.resolve()
    spec = pr.spec
    scheme = pr.make_scheme(gains)
    table = verification_grid(pr, scenarios, dense) if grid is None else pr.with_windows(grid.reset_index(drop=True))
    dt = min(1e-3, pr.horizon / OUTPUT_STEPS)
    if sampling is not None:  # output on the samples (or a divisor of Ts)
        dt = sampling.output_step(dt)
    jobs = [(pr, scheme, pr.plant(r.J, r.scale, r.fc_scale), r.qr, pr.verify_horizon, dt, sampling, r.window)
            for r in table.itertuples()]
    if workers is None:
        workers = min(2, os.cpu_count() or 1)
    runs = _simulate_all(jobs, workers)
    lin = {J: margins(scheme, pr.plant(J), sampling, pr.resonance) for J in dict.fromkeys(float(j) for j in table.J)}

    largest = float(pr.moves[-1])
    rows, results = [], []
    for i, (r, (res, m)) in enumerate(zip(table.itertuples(), runs)):
        results.append(res)
        m["settling_time"] = np.nan if m["settling_time"] is None else m["settling_time"]
        m["entry_time"] = np.nan if m["entry_time"] is None else m["entry_time"]
        m["ms"] = lin[float(r.J)].ms
        m["nlp_cost"] = m["cost_gap"] = m["q_gap"] = np.nan
        gap_row = nlp is not None and r.grid == "tuning" and float(r.move) == largest
        if gap_row:
            m["nlp_cost"] = float(nlp.cost[i])
            m["cost_gap"] = abs(m["nlp_cost"] - m["cost"]) / max(m["cost"], 1e-300)
            m["q_gap"] = float(np.max(np.abs(np.interp(nlp.t, res.t, res.q) - nlp.q[i])))
        m["gap_row"] = check_gap and gap_row
        m["margin"] = spec_margin(m, pr, float(r.window))
        rows.append(m)
    mt = pd.DataFrame(rows)
    mt["reason"] = _reasons(pr, mt.assign(J=table.J.to_numpy(float), band=table.window.to_numpy(float)), results,
                            sampling)
    variant = variant_label(pr, sampling) if variant else ""
    variant_sim = "batch simulator"
    if variant:  # the same moves on what the rigid axis leaves out
        runs = variant_runs(pr, scheme, table, sampling)
        if any(dt is None for _, _, dt in runs):  # the runs say which simulator ran (dt: the batch's step)
            variant_sim = "exact sampled simulator"
        var = variant_verdict(pr, runs, table, sampling)
        mt["variant_settling"] = var.settling_time.to_numpy()
        mt["variant_passed"] = var.reason.to_numpy() == ""
        mt["variant_reason"] = var.reason.to_numpy()
        mt["variant_only"] = (mt.reason.to_numpy() == "") & (var.reason.to_numpy() != "")  # passes on the rigid axis
        mt["reason"] = ["; ".join(x for x in (a, f"{variant}: {b}" if b else "") if x)
                        for a, b in zip(mt.reason, var.reason)]
    mt["passed"] = mt.reason == ""
    keep = ["settling_time", "entry_time", "overshoot", "final_error", "max_torque", "time_at_limit", "rest_from",
            "ise", "itae",
            "at_rest", "stuck", "limit_cycle", "diverged", "chatter", "torque_rms", "ms", "cost", "nlp_cost",
            "cost_gap", "q_gap", "margin", "passed", "reason"]
    keep += [k for k in ("variant_settling", "variant_passed", "variant_reason", "variant_only") if k in mt]
    table = pd.concat([table, mt[keep]], axis=1)
    failures = [f"{describe_row(r)}: {r.reason}" for r in table.itertuples() if not r.passed]
    notes = []
    if sampling is not None:
        for J in dict.fromkeys(table.J):
            notes += [f"J={J:.4g}: {m}" for m in realisability(scheme, pr.plant(J), sampling)]
    return Verification(table=table, passed=not failures, failures=failures, worst_cost=float(table.cost.max()),
                        results=results, label=label, sampling=sampling, realisability=notes,
                        margins=list(lin.values()), variant=variant, variant_simulator=variant_sim)


#: the variant check's plant step resolves the resonance and the bristle spring: w dt at most this
VARIANT_STEP = 0.15


def variant_step(resonance, sampling: Sampling | None, presliding=None, plant=None) -> float:
    """The batch simulator's step [s] on the axis the rigid model leaves out: ``w dt <=
    VARIANT_STEP`` for the first resonance ``w_r`` and the bristle spring ``sqrt(sigma0 /
    Jm)`` (the smallest motor inertia of ``plant``), a divisor of the sample time for a
    drive, at most 1 ms."""
    base = 1e-3 if sampling is None else sampling.Ts
    w = 0.0 if resonance is None else resonance.frequency
    if presliding is not None:  # on the motor: the lightest one of the plants
        Jm = plant.J if resonance is None else resonance.inertias(np.asarray(plant.J))[0]
        w = max(w, presliding.frequency(plant.friction, Jm))
    return base / max(1, math.ceil(base * w / VARIANT_STEP))


def variant_label(pr: TuneProblem, sampling: Sampling | None) -> str:
    """``"on the two-mass axis"``, ``"with LuGre presliding of 10 counts"`` or both."""
    parts = [] if pr.resonance is None else ["on the two-mass axis"]
    if pr.presliding is not None:
        x = pr.presliding.displacement
        parts.append(f"with LuGre presliding of {_size(x, sampling)}")
    return " ".join(parts)


def variant_check(pr: TuneProblem, scheme, table: pd.DataFrame, sampling: Sampling | None) -> pd.DataFrame:
    """The verification's moves on the axis the rigid model leaves out: the first
    resonance (``pr.resonance``) and LuGre presliding (``pr.presliding``), together when
    both are given.

    Every row of ``table`` runs over the verification horizon (:func:`variant_runs`: the
    drive's loop on the two-mass axis on the exact sampled simulator, the rest on the batch
    simulator, first order, its step from :func:`variant_step`), and each move is judged
    by the problem's criteria in its window (the sensitivity peak is the verification's,
    already of the two-mass loop). Returns the rows' settling times, chatter and ``reason``
    ("" where it passes; it names the simulator).
    """
    return variant_verdict(pr, variant_runs(pr, scheme, table, sampling), table, sampling)


#: :func:`variant_runs`' simulators: "auto" (the exact one where it runs the variant faster), "exact", "batch"
VARIANT_SIMULATORS = ("auto", "exact", "batch")


def exact_variant(pr: TuneProblem, scheme, sampling: Sampling | None, faster: bool = True) -> bool:
    """Whether the exact sampled simulator runs the variant: the drive's loop (``sampling``)
    on the two-mass axis (a friction slope it bounds, ``beta >= 1``) or with LuGre
    presliding, and a loop the compiled engine represents (the reference engine in Python
    would be slower than the batch). With ``faster`` only where it is also the faster
    simulator (measured, docs/design.md): the two-mass axis without presliding, a loop
    without a friction compensation (Indri; its rest phases are jumped, where a
    compensation switching at rest keeps every sample stepped)."""
    from ..simulation.engine import NotCompilable, compile_loop
    from ..simulation.held import two_mass_substeps

    if sampling is None or (pr.resonance is None and pr.presliding is None):
        return False
    plant = pr.plant(float(pr.inertias[0]))
    sch = scheme.for_plant(plant)
    if faster and (pr.presliding is not None or sch.compensation() is not None):
        return False
    if pr.presliding is None and not two_mass_substeps(plant, pr.resonance, sampling.Ts, 1):
        return False
    try:
        compile_loop(sch, plant, float(pr.moves[0]))
    except NotCompilable:
        return False
    return True


def _exact_variant_rows(pr: TuneProblem, scheme, rows: pd.DataFrame, plant, sampling: Sampling, workers: int):
    """The rows of one friction level on the exact sampled loop (two-mass, presliding), as one
    :class:`~frictune.simulation.results.BatchResult` on the samples (a run that stopped
    is NaN after the stop: the metrics call it diverged)."""
    from ..model.schemes import Plant
    from ..simulation.results import BatchResult

    J, qr = rows.J.to_numpy(float), rows.qr.to_numpy(float)

    def one(i):
        return simulate(scheme, Plant(float(J[i]), plant.friction), qr=float(qr[i]), horizon=pr.verify_horizon,
                        dt_out=sampling.Ts, sampling=sampling, resonance=pr.resonance, presliding=pr.presliding)

    backend = ThreadBackend(workers) if workers > 1 and len(rows) > 1 else InProcessBackend()
    with backend:
        res = backend.map(one, range(len(rows)))
    t = np.arange(int(round(pr.verify_horizon / sampling.Ts)) + 1) * sampling.Ts
    n = len(rows)
    Q, V, TAU = (np.full((n, t.size), np.nan) for _ in range(3))
    C = np.full((n, scheme.n_ctrl, t.size), np.nan)
    for i, r in enumerate(res):
        m = r.t.size
        Q[i, :m], V[i, :m], TAU[i, :m], C[i, :, :m] = r.q, r.v, r.tau, r.ctrl.T
    info = {"simulator": "event-driven, sampled", "sampling": sampling.to_dict(),
            "resonance": None if pr.resonance is None else pr.resonance.to_dict(),
            "presliding": None if pr.presliding is None else pr.presliding.to_dict()}
    return BatchResult(t, Q, V, TAU, C, qr, np.zeros(n), rows.reset_index(drop=True), info)


def variant_runs(pr: TuneProblem, scheme, table: pd.DataFrame, sampling: Sampling | None,
                 simulator: str = "auto", workers: int | None = None) -> list:
    """The runs of :func:`variant_check`: ``(rows, BatchResult, dt)`` per friction level.

    ``simulator`` "auto" runs the exact sampled simulator where it runs the variant and is
    the faster (:func:`exact_variant`: the drive's loop on the two-mass axis, no presliding,
    no compensation; ``dt`` is then None) and the batch one otherwise (``dt`` its step);
    "exact" asks for the exact one wherever it runs (an
    :class:`~frictune.errors.InputError` where it does not), "batch" for the batch one.
    ``workers``: threads for the exact runs (default: up to 2).
    """
    from ..errors import InputError

    if simulator not in VARIANT_SIMULATORS:
        raise InputError(f"simulator must be one of {', '.join(VARIANT_SIMULATORS)}, got {simulator!r}")
    exact = simulator != "batch" and exact_variant(pr, scheme, sampling, faster=simulator == "auto")
    if simulator == "exact" and not exact:
        raise InputError("the exact simulator runs the variant in the drive's sampled loop only (the two-mass axis "
                         "with Stribeck beta >= 1, or presliding; a compiled loop)")
    workers = min(2, os.cpu_count() or 1) if workers is None else workers
    out = []
    for (fs, fc), rows in table.groupby(["scale", "fc_scale"], sort=False):
        plant = pr.plant(rows.J.to_numpy(float), float(fs), float(fc))
        if exact:
            out.append((rows, _exact_variant_rows(pr, scheme, rows, plant, sampling, workers), None))
            continue
        dt = variant_step(pr.resonance, sampling, pr.presliding, plant)
        res = simulate_batch(scheme, plant, qr=rows.qr.to_numpy(float), horizon=pr.verify_horizon, dt=dt,
                             sampling=sampling, resonance=pr.resonance, presliding=pr.presliding,
                             dt_out=sampling.Ts if sampling is not None else 1e-3)
        out.append((rows, res, dt))
    return out


def variant_verdict(pr: TuneProblem, runs: list, table: pd.DataFrame, sampling: Sampling | None) -> pd.DataFrame:
    """:func:`variant_check`'s verdict of its runs, each move in its window of ``table``
    (``settling_time``, ``chatter``, ``reason``, one row per row of ``table``; the reason
    names the simulator: the batch one with its step, or the exact sampled one)."""
    parts, steps = [], set()
    for rows, res, dt in runs:
        steps.add(dt)
        w = table.window.loc[rows.index].to_numpy(float)
        parts.append(res.metrics(band=w, stuck_tol=w).set_index(rows.index))
    m = pd.concat(parts).loc[table.index]
    crit = replace(pr.criteria(sampled=sampling is not None), max_sensitivity=None)
    why = crit.reasons(m, horizon=pr.verify_horizon, size=lambda x: _size(x, sampling))
    batch = sorted(d for d in steps if d is not None)
    sims = (["exact sampled simulator"] if None in steps else []) + \
        ([f"batch simulator, dt {', '.join(f'{d:g}' for d in batch)} s"] if batch else [])
    where = "; ".join(sims)
    out = pd.DataFrame(index=table.index)
    out["settling_time"] = m.settling_time.to_numpy()
    out["chatter"] = m.chatter.to_numpy()
    out["reason"] = [f"{'; '.join(r)} ({where})" if r else "" for r in why]
    return out


#: the presliding levels of a design's robustness card [encoder counts]
PRESLIDING_COUNTS = (1, 10, 100)


def presliding_verdicts(pr: TuneProblem, gains: dict, sampling: Sampling | None,
                        counts=PRESLIDING_COUNTS) -> list[dict]:
    """The tuning scenarios' moves under LuGre presliding of ``counts`` encoder counts each
    (:func:`variant_check` on the batch simulator, the verification's horizon and windows):
    per level the displacement [rad], the scenarios, how many fail and the slowest
    settling time [s] (None: some never settle). Empty without an encoder."""
    from ..model.lugre import Presliding

    if sampling is None or not sampling.step > 0:
        return []
    scheme = pr.make_scheme(gains)
    table = verification_grid(pr, dense=False)
    out = []
    for n in counts:
        level = Presliding(n * sampling.step)
        var = variant_check(replace(pr, resonance=None, presliding=level), scheme, table, sampling)
        st = var.settling_time
        out.append({"counts": float(n), "displacement": level.displacement, "scenarios": int(len(var)),
                    "failed": int((var.reason != "").sum()), "slowest": None if st.isna().any() else float(st.max()),
                    "why": reason_counts(var.reason)})
    return out


def _reasons(pr: TuneProblem, mt: pd.DataFrame, results, sampling) -> list[str]:
    """Why each verified scenario fails (an empty string: it passes): the problem's
    :meth:`~TuneProblem.criteria`, a simulation that stopped, and the NLP's cost gap on
    the rows compared with it."""
    crit = pr.criteria(sampled=sampling is not None)
    why = crit.reasons(mt, horizon=pr.verify_horizon, size=lambda x: _size(x, sampling))
    out = []
    for reasons, m, res in zip(why, mt.to_dict("records"), results):
        if res.stopped:  # the metrics of the part before the stop would judge nothing
            reasons = [f"simulation stopped: {res.stopped}"]
        elif m["gap_row"] and m["cost_gap"] > pr.spec.gap_tol:
            reasons.append(f"NLP cost {m['nlp_cost']:.4g} vs simulation {m['cost']:.4g} "
                           f"({100 * m['cost_gap']:.1f} % > {100 * pr.spec.gap_tol:g} %)")
        out.append("; ".join(reasons))
    return out


def _size(x: float, sampling: Sampling | None) -> str:
    return angle_text(x, 0.0 if sampling is None else sampling.step)


def describe_row(r) -> str:
    """``tuning J=0.013 friction x0.8 move -0.01``: one scenario row, for messages."""
    fs, fc = float(r.scale), float(getattr(r, "fc_scale", r.scale))
    fr = "" if fs == fc == 1.0 else (f" friction x{fs:g}" if fs == fc else f" friction Fs x{fs:g} Fc x{fc:g}")
    return f"{r.grid} J={r.J:.4g}{fr} move {r.qr:+g}"


def spec_margin(m: dict, problem: TuneProblem, window: float) -> float:
    """The smallest relative spec margin of one verified scenario (< 0: a violation).

    ``min((settle - t_s)/settle, (b - |e|)/b, (Ms_max - Ms)/Ms_max, torque
    margin (saturation "avoid"), overshoot margin)`` with ``b`` the window or the tighter
    final-error spec (:meth:`TuneProblem.error_bound`); -1 for a diverged run, hunting or a
    run that never settles (no finite measure of how far it is).
    """
    sp = problem.spec
    if m["diverged"] or m["limit_cycle"] or not np.isfinite(m["settling_time"]):
        return -1.0
    bound = float(problem.error_bound(window))
    out = [(sp.settle - m["settling_time"]) / sp.settle, (bound - abs(m["final_error"])) / bound]
    if sp.max_sensitivity is not None:
        out.append((sp.max_sensitivity - m["ms"]) / sp.max_sensitivity)
    if problem.saturation == "avoid":
        out.append((problem.tau_max * (1 + sp.tau_tol) - m["max_torque"]) / problem.tau_max)
    if sp.overshoot is not None:
        out.append((sp.overshoot - m["overshoot"]) / max(sp.overshoot, 1e-12))
    return float(min(out))


def side_by_side(continuous: Verification, sampled: Verification) -> pd.DataFrame:
    """Continuous and sampled verification of the same gains, one row per scenario.

    Columns: the scenario (``grid``, ``J``, ``scale``, ``qr``) and, for each loop, settling
    time, final error, max |tau|, limit cycle, chatter, cost and verdict (suffixes ``_cont`` and
    ``_sampled``).
    """
    key = ["grid", "J", "scale", "fc_scale", "qr"]
    cols = ["settling_time", "final_error", "max_torque", "time_at_limit", "limit_cycle", "chatter", "cost", "passed"]
    a = continuous.table[key + cols]
    b = sampled.table[key + cols]
    return a.merge(b, on=key, suffixes=("_cont", "_sampled"))
