"""What is achievable when a request is not: the verified frontier.

Two numbers answer an impossible request, each with the gains that achieve it and their
exact verification:

- **settle**: the smallest worst-case settling time reachable with the requested torque
  limit over the inertia set: the NLP with its settling time ``T`` free (minimised), then
  verified; what verification measures is the answer (the NLP's ``T`` is only its model's).
- **tau_max**: the smallest torque limit with which the requested settling time is met: the
  NLP with its torque limit ``lambda tau_max`` free (minimised), then verified; the verified
  largest ``|tau|`` is the answer.

Each is refined like a tuning solve (:class:`~frictune.tune.refine.Tuner`) for every spec
item but its own quantity, so a frontier design passes everything but that one. The
trade-off curve (:func:`tradeoff`) repeats the first at several torque limits.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from .nlp import NLPSolution
from .refine import Round, Tuner
from .verify import Verification

__all__ = ["Frontier", "FrontierPoint", "settle_frontier", "torque_frontier", "tradeoff", "spec_that_holds", "AXES"]

#: Frontier axes that --frontier may name.
AXES = ("settle", "tau_max")


def _ceil(x: float, digits: int = 3) -> float:
    """``x`` rounded up to ``digits`` significant digits (a spec that the design meets)."""
    if not (math.isfinite(x) and x > 0):
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return math.ceil(x / 10**e - 1e-9) * 10**e


@dataclass
class FrontierPoint:
    """One verified frontier design.

    Attributes
    ----------
    value : float or None
        The verified quantity (worst settling time [s] or largest |tau| [N m]); None when no
        design passing the rest of the spec was found.
    gains : dict or None
        Its gains.
    verification : list of Verification
        Its exact verification (every loop).
    solution : NLPSolution or None
        The NLP's solution.
    rounds : list of Round
        Refinement rounds of the frontier solve.
    passes_rest : bool
        Whether it meets every other spec item.
    """

    value: float | None
    gains: dict | None
    verification: list = field(default_factory=list, repr=False)
    solution: NLPSolution | None = field(default=None, repr=False)
    rounds: list = field(default_factory=list, repr=False)
    passes_rest: bool = False
    seconds: float = 0.0


@dataclass
class Frontier:
    """The verified answer to an impossible request (see the module docstring).

    Attributes
    ----------
    settle, tau_max : FrontierPoint or None
    curve : DataFrame or None
        The trade-off curve (``tau_max``, ``settle`` verified, gains), when asked for.
    """

    settle: FrontierPoint | None = None
    tau_max: FrontierPoint | None = None
    curve: pd.DataFrame | None = None
    hold: dict | None = None

    def to_dict(self) -> dict:
        def v(p):
            return None if p is None or not p.passes_rest else p.value

        def g(p):
            return None if p is None or not p.passes_rest else p.gains

        d = {"settle": v(self.settle), "settle_gains": g(self.settle),
             "tau_max": v(self.tau_max), "tau_max_gains": g(self.tau_max)}
        if self.curve is not None:
            d["curve"] = self.curve.to_dict(orient="records")
        if self.hold is not None:
            d.update(self.hold)
        return d

    def message(self, problem, request: str) -> str:
        """The answer in words: what is not reachable, and what is (with the rerun)."""
        pr = problem
        if self.hold is not None:
            h = self.hold
            return (f"{request} does not hold with {pr.scheme.capitalize()}'s scheme: the verified design ends up to "
                    f"{h['final_error']:.3g} rad from the target; the spec that holds: |final error| <= "
                    f"{h['final_error']:.3g} rad, settling into a {100 * h['band']:.3g} % band in {h['settle']:.3g} s "
                    f"(rerun with --final-error {h['final_error']:.3g} --band {100 * h['band']:.3g} --settle "
                    f"{_ceil(1.02 * h['settle']):.3g})")
        parts = [f"{request} is not reachable with {pr.scheme.capitalize()}'s scheme"]
        s, t = self.settle, self.tau_max
        if s is not None and s.passes_rest:
            g = ", ".join(f"{k} = {x:.4g}" for k, x in s.gains.items())
            parts.append(f"the best verified design settles in {s.value:.3g} s ({g}; rerun with --settle "
                         f"{_ceil(1.02 * s.value):.3g})")
        elif s is not None:
            parts.append("no design meeting the rest of the spec was found at this torque limit")
        if t is not None and t.passes_rest:
            parts.append(f"or settles in {pr.spec.settle:g} s with tau_max {t.value:.3g} N m "
                         f"(rerun with --tau-max {_ceil(t.value):.3g})")
        elif t is not None:
            parts.append(f"and no torque limit up to {20 * pr.tau_max:.3g} N m was found that settles in "
                         f"{pr.spec.settle:g} s")
        return "; ".join(parts[:2]) + ("" if len(parts) < 3 else ", " + parts[2])


def _refined(tuner: Tuner, objective: str, ignore: tuple, rounds: int, start: dict | None) -> FrontierPoint:
    """Solve the frontier problem ``objective``, verify, and refine every spec item but
    ``ignore``; the verified measure of the result."""
    t0 = time.perf_counter()
    tg = replace(tuner.targets, objective=objective)
    sol = tuner.solve(start=start, targets=tg)
    log: list[Round] = []
    vers: list[Verification] = []
    for k in range(rounds + 1):
        vers = tuner.verify(sol.gains, sol, label=f"{objective} frontier design")
        bad = [v for v in vers if not v.table.passed.all()]
        rnd = tuner.act(bad, k + 1, ignore=ignore) if bad else None
        if rnd is None or k == rounds:
            break
        sol = tuner.resolve_after(rnd, sol.gains)
        log.append(rnd)
    # the spec items other than the frontier's own quantity must hold
    rest_ok = all(_rest_passes(v, tuner, ignore) for v in vers)
    return FrontierPoint(value=None, gains=dict(sol.gains), verification=vers, solution=sol, rounds=log,
                         passes_rest=rest_ok, seconds=time.perf_counter() - t0)


def _rest_passes(v: Verification, tuner: Tuner, ignore: tuple) -> bool:
    pr, sp = tuner.problem, tuner.problem.spec
    t = v.table
    ok = ~t.diverged & ~t.limit_cycle & (t.final_error.abs() <= sp.final_error)
    if "settle" not in ignore:
        ok &= t.settling_time <= sp.settle
    else:
        ok &= t.settling_time.notna()
    if "torque" not in ignore:
        ok &= t.max_torque <= pr.tau_max * (1 + sp.tau_tol)
    return bool(ok.all())


def settle_frontier(tuner: Tuner, rounds: int = 3, start: dict | None = None) -> FrontierPoint:
    """The smallest verified worst-case settling time at the tuner's torque limit."""
    tuner.say("frontier: the smallest settling time at this torque limit")
    p = _refined(tuner, "settle", ("settle", "never_settles", "gap"), rounds, start)
    st = pd.concat([v.table.settling_time for v in p.verification])
    p.value = float(st.max()) if st.notna().all() else None
    p.passes_rest = p.passes_rest and p.value is not None
    return p


def torque_frontier(tuner: Tuner, rounds: int = 3, start: dict | None = None) -> FrontierPoint:
    """The smallest verified torque limit with which the requested settling time holds."""
    tuner.say("frontier: the smallest torque limit for this settling time")
    p = _refined(tuner, "torque", ("torque", "gap"), rounds, start)
    p.value = float(max(v.table.max_torque.max() for v in p.verification))
    return p


def tradeoff(tuner: Tuner, taus: np.ndarray, start: dict | None = None) -> pd.DataFrame:
    """Verified worst settling time against the torque limit: one settle frontier per value
    of ``taus`` [N m], each on the task with that limit (the tuner's added scenarios kept)."""
    rows = []
    gains = start
    for tau in np.asarray(taus, float):
        t = Tuner(tuner.problem.with_(tau_max=float(tau)), sampling=tuner.sampling, workers=tuner.workers,
                  hessian=tuner.hessian, progress=tuner.say, dense=tuner.dense, search=False)
        t.extra = list(tuner.extra)
        t.build()
        t.targets = replace(t.targets, band=tuner.targets.band, final_error=tuner.targets.final_error)
        t.say(f"trade-off curve: tau_max = {tau:.4g} N m")
        p = settle_frontier(t, rounds=1, start=gains)
        gains = p.gains or gains
        rows.append({"tau_max": float(tau), "settle": p.value if p.passes_rest else np.nan,
                     "nlp_settle": p.solution.settle if p.solution is not None else np.nan, **(p.gains or {})})
        for k in tuner.seconds:
            tuner.seconds[k] += t.seconds[k]
    return pd.DataFrame(rows)


def spec_that_holds(problem, gains: dict, vers: list[Verification]) -> dict | None:
    """The final-error spec a design meets, measured (for a stuck band no gains remove,
    e.g. Mallon's compensation under a friction spread): the largest verified ``|final
    error|``, the settling band that it fits in and the settling time into that band.

    None when some scenario diverges or cycles (no final-error spec holds then).
    """
    pr = problem
    rows = pd.concat([v.table for v in vers], ignore_index=True)
    if rows.diverged.any() or rows.limit_cycle.any() or rows.final_error.isna().any():
        return None
    fe = _ceil(1.05 * float(rows.final_error.abs().max()))
    band = max(pr.spec.band, _ceil(1.05 * fe / pr.step, 2))
    settle = 0.0
    for v in vers:
        for res in v.results:
            if res is None:
                return None
            st = res.metrics(band=band * pr.step, stuck_tol=fe).settling_time
            if st is None:
                return None
            settle = max(settle, st)
    return {"final_error": fe, "band": band, "settle": settle, "final_error_gains": dict(gains)}
