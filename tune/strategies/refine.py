"""Verification in the loop: solve, verify exactly, act on what failed, solve again.

The NLP sees a smoothed model on its nodes; the verification sees exact stick-slip on a
dense grid, in continuous time and in the drive's sampled loop. When verification fails,
:class:`Tuner` turns every failure into a change of the NLP, by the measured excess:

=====================  ===================================================================
failure                what the next solve gets
=====================  ===================================================================
``|tau|`` above limit  the NLP's torque limit ``lambda`` lowered by the excess ratio
                       (``saturation="avoid"``; a drive that clips cannot exceed it)
settles late           the NLP's settling time ``T`` shortened by the excess ratio
never settles          ``T`` shortened by 10 %
stuck outside window   the final-error band of the NLP narrowed by the excess ratio
torque chatter         a switching compensation blended in its standstill band ("auto")
sensitivity peak       the NLP's bound on ``Ms`` lowered by the excess ratio
hunting (limit cycle)  the bound of the gain the scheme names (``Scheme.hunting_gain``):
                       Indri's observer ``mu`` (its integral action) capped at 0.7x its
                       value, Mallon's ``L`` raised to at least 1.5x its value
diverges               the design-rule margin raised, and for a drive the pole bound (``|pole|
                       Ts``) lowered by 20 %
NLP prediction gap     50 % more shooting intervals (at most 150)
=====================  ===================================================================

and the failing scenarios (its inertia, friction level and direction; the worst four) join
the NLP's scenarios. Each round is recorded as a :class:`Round`. The frontier problems of
:mod:`frictune.tune.strategies.frontier` use the same machinery with the settling time or the torque
limit free.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import pandas as pd

from ...shooting.method import TuneMethod
from ...model.schemes import SCHEMES
from ..problem import TuneProblem
from ..transcription.nlp import NLPSolution, RobustNLP, Targets
from ..verify import Verification, describe_row, verify
from .search import interval_search

__all__ = ["Round", "Tuner", "MAX_EXCESS"]

#: Largest verified torque excess (|tau| / tau_max) answered by lowering the NLP's limit:
#: beyond it the peaks are not the NLP's node spacing or the hold but, e.g., quantisation
#: chatter of a differenced coarse encoder, which a lower limit only trades for slowness.
MAX_EXCESS = 1.15
#: scenarios added to the NLP per round (the worst failing ones)
_ADD_PER_ROUND = 4
#: the largest number of shooting intervals a prediction gap may ask for
_MAX_INTERVALS = 150


@dataclass
class Round:
    """One refinement round: what verification found and what the next solve got.

    Attributes
    ----------
    index : int
        1 for the first re-solve.
    failed : list of str
        The failures that started it (scenario, loop and reason).
    added : list of dict
        Scenarios added to the NLP (``J``, ``scale``, ``fc_scale``, ``qr``, ``loop``).
    tightened : dict
        Quantity -> ``{"from": ..., "to": ..., "why": ...}``.
    gains : dict
        The gains the round's solve found.
    seconds : float
        Wall time of the round (solve and verification).
    """

    index: int
    failed: list
    added: list
    tightened: dict
    gains: dict = field(default_factory=dict)
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"round": self.index, "failed": self.failed, "added": self.added, "tightened": self.tightened,
                "gains": self.gains, "seconds": self.seconds}

    def __repr__(self) -> str:
        return (f"Round({self.index}: {len(self.failed)} failure(s), tightened {', '.join(self.tightened) or 'nothing'}, "
                f"{len(self.added)} scenario(s) added, {self.seconds:.2f} s)")

    def __str__(self) -> str:
        def num(x):
            return f"{x:.4g}" if isinstance(x, (int, float)) else str(x)

        what = [f"{k} {num(v['from'])} -> {num(v['to'])} ({v['why']})" for k, v in self.tightened.items()]
        if self.added:
            what.append("added " + ", ".join(f"J={a['J']:.4g} move {a['qr']:+g} ({a['loop']})" for a in self.added))
        g = ", ".join(f"{k}={v:.4g}" for k, v in self.gains.items())
        return (f"round {self.index}: {len(self.failed)} failure(s), first: {self.failed[0] if self.failed else '-'}; "
                f"{'; '.join(what) or 'nothing to change'} -> {g} ({self.seconds:.2f} s)")


#: relative inertia difference below which two scenarios of one level and direction are one
_NEAR = 0.03


def channels(progress) -> tuple[Callable[[str], None], Callable[[str], None]]:
    """``(step, detail)`` from a progress callback, or from an object with ``step`` and
    ``detail`` methods (steps: verification, rounds, frontier; details: NLP stages)."""
    if progress is None:
        return (lambda msg: None), (lambda msg: None)
    if hasattr(progress, "step"):
        return progress.step, getattr(progress, "detail", progress.step)
    return progress, progress


def _near(a, b) -> bool:
    return (abs(float(a.J) / float(b.J) - 1.0) < _NEAR and float(a.qr) == float(b.qr)
            and abs(float(a.scale) - float(b.scale)) < 1e-9 and abs(float(a.fc_scale) - float(b.fc_scale)) < 1e-9)


#: a re-solve's IPOPT wall-time budget: this many times the first solve's, at least RESOLVE_FLOOR s
RESOLVE_FACTOR, RESOLVE_FLOOR = 5.0, 10.0


class Tuner:
    """A tuning task with its current NLP, knobs and solution (the loop's state).

    Parameters
    ----------
    problem : TuneProblem
        The task (resolved).
    sampling : Sampling or None
        The drive's implementation; verification then also runs the sampled loop.
    workers : int, optional
        Workers of the verification simulations.
    hessian : str
        IPOPT's Hessian (see :class:`RobustNLP`).
    progress : callable, optional
        One-line progress messages.
    dense : bool
        Verify on the dense grid.
    search : bool
        Search between the grid points once the grid passes.
    method : TuneMethod, optional
        How the NLP is transcribed; a round may refine it (more shooting intervals).
    """

    def __init__(self, problem: TuneProblem, sampling=None, workers: int | None = None, hessian: str = "exact",
                 progress: Callable[[str], None] | None = None, dense: bool = True, search: bool = True,
                 method: TuneMethod | None = None):
        self.problem = problem.resolve()
        self.method = method or TuneMethod()
        self.sampling = sampling
        self.workers = workers
        self.hessian = hessian
        self.progress = progress
        self.say, self.detail = channels(progress)
        self.dense = dense
        self.search_enabled = search
        self.extra: list[dict] = []
        self.nlp: RobustNLP | None = None
        self.targets: Targets | None = None
        self.seconds = {"tune": 0.0, "verify": 0.0, "verify_sampled": 0.0, "search": 0.0}
        self.first_solve: float | None = None  # [s], the budget of a re-solve (build)

    # ------------------------------------------------------------------ solving
    def scenarios(self) -> pd.DataFrame:
        """The NLP's scenarios: the problem's and the ones verification added."""
        base = self.problem.scenarios()
        if not self.extra:
            return base
        add = pd.DataFrame([{k: a[k] for k in ("J", "scale", "fc_scale", "qr", "move", "window")} for a in self.extra])
        return pd.concat([base, add], ignore_index=True)

    def build(self) -> RobustNLP:
        # a re-solve may run RESOLVE_FACTOR times the first solve (at least RESOLVE_FLOOR s)
        # before it gives up and falls back to the linear design (resolve_after)
        first = self.first_solve
        budget = 60.0 if first is None else min(60.0, max(RESOLVE_FLOOR, RESOLVE_FACTOR * first))
        self.nlp = RobustNLP(self.problem, self.method, scenarios=self.scenarios(), hessian=self.hessian,
                             max_seconds=budget)
        if self.targets is None:
            self.targets = self.nlp.default_targets()
        return self.nlp

    def solve(self, start: dict | None = None, targets: Targets | None = None, rebuild: bool = False) -> NLPSolution:
        """Solve the NLP for ``targets`` (default: the current ones): from ``start`` with a
        new NLP when asked or when none exists, else from the last solution."""
        if targets is not None:
            self.targets = targets
        t0 = time.perf_counter()
        if self.nlp is None or rebuild:
            self.build()
        if not getattr(self.nlp, "_state", None):
            sol = self.nlp.solve(start=start, targets=self.targets, progress=self.detail)
        else:
            sol = self.nlp.resolve(self.targets, progress=self.detail)
        took = time.perf_counter() - t0
        self.seconds["tune"] += took
        if self.first_solve is None:
            self.first_solve = took
        self.solution = sol
        return sol

    # ------------------------------------------------------------------ checking
    def verify(self, gains: dict, nlp: NLPSolution | None = None, problem: TuneProblem | None = None,
               label: str = "tuned gains") -> list[Verification]:
        """Exact verification of ``gains`` in every loop (continuous, and sampled for a drive)."""
        pr = problem or self.problem
        scen = None if nlp is None else (nlp.scenarios if nlp.scenarios is not None else self.scenarios())
        out = []
        for loop, sampling in (("verify", None), ("verify_sampled", self.sampling)):
            if loop == "verify_sampled" and sampling is None:
                continue
            what = "continuous loop" if sampling is None else f"sampled loop ({sampling.describe()})"
            self.say(f"verifying {label} by exact simulation, {what}, {pr.verify_horizon:g} s horizon")
            t0 = time.perf_counter()
            out.append(verify(pr, gains, nlp, dense=self.dense, workers=self.workers, label=label,
                              check_gap=sampling is None, sampling=sampling, scenarios=scen,
                              variant=self._deciding(sampling)))
            self.seconds[loop] += time.perf_counter() - t0
        return out

    def search(self, gains: dict, vers: list[Verification], problem: TuneProblem | None = None) -> list[Verification]:
        """The interval search in every loop; the verifications of the points it simulated."""
        if not self.search_enabled:
            return []
        pr = problem or self.problem
        out = []
        t0 = time.perf_counter()
        for v in vers:
            self.say(f"searching the inertia interval between the grid points ({v.loop} loop)")
            s = interval_search(pr, gains, v, sampling=v.sampling, workers=self.workers,
                                variant=self._deciding(v.sampling))
            if s is not None:
                out.append(s)
        self.seconds["search"] += time.perf_counter() - t0
        return out

    def _deciding(self, sampling) -> bool:
        """Whether the loop of ``sampling`` decides for the drive (the sampled one when the
        drive is given): the axis variant's batch check runs there only, the continuous
        loop being the ideal controller's (and the check a batch simulation per move)."""
        return sampling is not None or self.sampling is None

    # ------------------------------------------------------------------ acting
    def act(self, vers: list[Verification], index: int, ignore: tuple = ()) -> Round | None:
        """Turn the failures of ``vers`` into the next solve's changes (see the module
        docstring); None when nothing can be changed. ``ignore``: failure kinds left alone
        (a frontier's own quantity)."""
        pr, tg = self.problem, self.targets
        sp = pr.spec
        rows = []
        for v in vers:
            t = v.table[~v.table.passed]
            for r in t.itertuples():
                rows.append((v.loop, r))
        if not rows:
            return None
        failed = [f"{describe_row(r)} ({loop}): {r.reason}" for loop, r in rows]
        tight, changes, rebuild = {}, {}, False
        new = replace(tg)

        def kind(r) -> set:
            k = set()
            if r.diverged:
                k.add("diverged")
            late = np.isnan(r.settling_time) or r.settling_time > sp.settle
            if r.limit_cycle or (late and r.entry_time <= sp.settle and not r.diverged):
                # hunting, or stick-slip that leaves the window it reached in time: its late
                # settling and final error follow from it (a shorter T is no answer)
                k.add("limit_cycle")
            elif not r.diverged:
                if abs(r.final_error) > r.window or (sp.final_error is not None and abs(r.final_error) > sp.final_error):
                    k.add("final_error")
                if np.isnan(r.settling_time) and not r.stuck:
                    k.add("never_settles")
                elif not np.isnan(r.settling_time) and r.settling_time > sp.settle:
                    k.add("settle")
            if pr.saturation == "avoid" and r.max_torque > pr.tau_max * (1 + sp.tau_tol):
                k.add("torque")
            if sp.max_sensitivity is not None and r.ms > sp.max_sensitivity * (1 + 1e-3):
                k.add("sensitivity")
            if isinstance(r.reason, str) and "torque chatters" in r.reason:
                k.add("chatter")
            if isinstance(r.reason, str) and "NLP cost" in r.reason:
                k.add("gap")
            if isinstance(r.reason, str) and r.reason.startswith("simulation stopped"):
                k.add("stopped")
            return k - set(ignore)

        kinds = {}
        for loop, r in rows:
            for k in kind(r):
                kinds.setdefault(k, []).append(r)
        if "torque" in kinds:
            x = max(r.max_torque for r in kinds["torque"]) / pr.tau_max
            if x <= MAX_EXCESS:
                new = replace(new, torque=tg.torque / x * 0.995)
                tight["torque limit [tau_max]"] = {"from": tg.torque, "to": new.torque,
                                                   "why": f"verified |tau| peaks at {x:.4g} tau_max"}
            else:
                self.say(f"verified |tau| peaks at {x:.4g} tau_max: more than lowering the NLP's limit should absorb "
                         f"(> {MAX_EXCESS:g})")
        if "settle" in kinds or "never_settles" in kinds:
            t_v = max((r.settling_time for r in kinds.get("settle", [])), default=0.0)
            ratio = sp.settle / t_v * 0.99 if t_v > 0 else 1.0
            if "never_settles" in kinds:
                ratio = min(ratio, 0.9)
            T_new = max(tg.settle * ratio, 0.05 * pr.horizon)
            if T_new < tg.settle:
                new = replace(new, settle=T_new)
                why = f"verified settling {t_v:.4g} s > {sp.settle:g} s" if t_v > 0 else "a scenario never settles"
                tight["settling time in the NLP [s]"] = {"from": tg.settle, "to": T_new, "why": why}
        if "final_error" in kinds:
            def bound(r):  # what the row's final error must meet (TuneProblem.error_bound)
                return float(pr.error_bound(r.window))

            worst = max(kinds["final_error"], key=lambda r: abs(r.final_error) / bound(r))
            x = abs(worst.final_error) / bound(worst)
            cur = tg.final_error if tg.final_error is not None else tg.band
            fe = cur / max(x, 1.0 + 1e-6) * 0.9
            new = replace(new, final_error=fe)
            tight["final-error band in the NLP [window]"] = {
                "from": cur, "to": fe, "why": f"verified |final error| {abs(worst.final_error):.3g} rad, {x:.3g} x its "
                                              f"{bound(worst):.3g} rad bound"}
        if "sensitivity" in kinds:
            x = max(r.ms for r in kinds["sensitivity"]) / sp.max_sensitivity
            cur = self.nlp.sensitivity_bound(tg) if self.nlp is not None else sp.max_sensitivity
            to = max(1.0 + 0.5 * (cur - 1.0), cur / x * 0.99)
            new = replace(new, sensitivity=to)
            tight["sensitivity bound in the NLP"] = {"from": cur, "to": to,
                                                     "why": f"verified Ms {x * sp.max_sensitivity:.3g} > "
                                                            f"{sp.max_sensitivity:g}"}
        if "limit_cycle" in kinds:
            # hunting: the scheme names the gain that drives it (Indri's observer, the
            # integral action, lowered; Mallon's observer raised above its stuck rule)
            name, factor = SCHEMES[pr.scheme].hunting_gain
            value = float(self.solution.gains[name]) if getattr(self, "solution", None) else None
            lo, hi = pr.bounds[name]
            if value is not None:
                new_b = (lo, max(lo, min(hi, value * factor))) if factor < 1 else (min(hi, max(lo, value * factor)), hi)
                if new_b != (lo, hi):
                    changes["bounds"] = {**pr.bounds, name: new_b}
                    side = "upper" if factor < 1 else "lower"
                    tight[f"{side} bound of {name}"] = {"from": hi if factor < 1 else lo,
                                                       "to": new_b[1] if factor < 1 else new_b[0],
                                                       "why": "hunting (stick-slip around the target)"}
        if "chatter" in kinds and pr.standstill in (0, 0.0) and pr.make_scheme(self.solution.gains).switches:
            # the exact compensation flips at standstill on a quantised drive: blend it in a
            # band tied to the smallest window (docs/design.md, "Standstill band")
            changes["standstill"] = "auto"
            tight["standstill band"] = {"from": 0.0, "to": "auto", "why": "torque chatter at standstill"}
        if "diverged" in kinds or "stopped" in kinds:
            m = pr.rule_margin * 1.5
            changes["rule_margin"] = m
            tight["design-rule margin"] = {"from": pr.rule_margin, "to": m, "why": "divergence"}
        if ("diverged" in kinds or "stopped" in kinds) and self.sampling is not None:
            pl = pr.pole_limit * 0.8
            changes["pole_limit"] = pl
            tight["pole bound |pole| Ts"] = {"from": pr.pole_limit, "to": pl, "why": "divergence in the sampled loop"}
        method = self.method
        if "gap" in kinds and method.intervals < _MAX_INTERVALS:
            n = min(int(method.intervals * 1.5), _MAX_INTERVALS)
            method = replace(method, intervals=n)
            tight["shooting intervals"] = {"from": self.method.intervals, "to": n, "why": "NLP prediction gap"}
        # the failing scenarios join the NLP (the worst first), once each: one within
        # _NEAR of a scenario of the same level and direction adds nothing but a nearly
        # repeated trajectory (an ill-conditioned KKT system)
        have = list(self.scenarios().itertuples())
        bad = sorted(((r.margin, loop, r) for loop, r in rows if kind(r)), key=lambda x: x[0])
        added = []
        for _, loop, r in bad:
            if len(added) >= _ADD_PER_ROUND or any(_near(r, h) for h in have):
                continue
            have.append(r)
            added.append({"J": float(r.J), "scale": float(r.scale), "fc_scale": float(r.fc_scale), "qr": float(r.qr),
                          "move": float(r.move), "window": float(r.window), "loop": loop})
        if not tight and not added:
            return None
        if changes:
            self.problem = pr.with_(**changes)
            rebuild = True
        if method != self.method:
            self.method = method
            rebuild = True
        if added:
            self.extra += added
            rebuild = True
        self.targets = new
        self._rebuild = rebuild
        return Round(index=index, failed=failed, added=added, tightened=tight)

    def resolve_after(self, rnd: Round, gains: dict) -> NLPSolution:
        """The solve a round asked for: a new NLP (more scenarios, other rules) from the
        current gains, or the same NLP with new targets."""
        t0 = time.perf_counter()
        sol = self.solve(start=gains, rebuild=getattr(self, "_rebuild", False))
        if not sol.success:  # far from its answer (IPOPT failed or ran out of its time): the linear design
            self.say(f"the re-solve from the current gains ended '{sol.status}' after {time.perf_counter() - t0:.3g} s: "
                     "solving again from the linear design")
            t1 = time.perf_counter()
            again = self.nlp.solve(start=None, targets=self.targets, progress=self.detail)
            self.seconds["tune"] += time.perf_counter() - t1
            if again.success or (again.met_band and not sol.met_band):
                sol = self.solution = again
        rnd.gains = dict(sol.gains)
        rnd.seconds = time.perf_counter() - t0
        return sol
