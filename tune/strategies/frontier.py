"""What is achievable when a request is not: the verified frontier.

Two numbers answer an impossible request, each with the gains that achieve it and their
exact verification:

- **settle**: the smallest worst-case settling time reachable with the requested torque
  limit over the inertia set: the NLP with its settling time ``T`` free (minimised), then
  verified; what verification measures is the answer (the NLP's ``T`` is only its model's).
- **tau_max**: the smallest torque limit with which the requested settling time is met: the
  NLP with its torque limit ``lambda tau_max`` free (minimised), then verified; the verified
  largest ``|tau|`` is the answer.

Each is refined like a tuning solve (:class:`~frictune.tune.strategies.refine.Tuner`) for every spec
item but its own quantity, so a frontier design passes everything but that one. The
trade-off curve (:func:`tradeoff`) repeats the first at several torque limits.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from ..transcription.nlp import NLPSolution
from ..verify import Verification
from .refine import Round, Tuner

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

    def measured(self) -> dict:
        """The verified worst settling time [s], largest ``|tau|`` [N m] and largest
        ``|final error|`` [rad] of the design over every loop (NaN without verification)."""
        if not self.verification:
            return {"settle": np.nan, "max_torque": np.nan, "final_error": np.nan}
        t = pd.concat([v.table for v in self.verification], ignore_index=True)
        return {"settle": float(t.settling_time.max()), "max_torque": float(t.max_torque.max()),
                "final_error": float(t.final_error.abs().max())}

    def slowest_move(self) -> float | None:
        """The move size [rad] whose worst settling time is the design's (the move out of
        reach of a tighter settling time); None without verification."""
        per = {}  # per move, the worst over the loops (inf: some scenario never settles)
        for v in self.verification:
            for m, x in v.slowest().items():
                per[float(m)] = max(per.get(float(m), -np.inf), np.inf if x["settle"] is None else x["settle"])
        return max(per, key=per.get) if per else None

    def __repr__(self) -> str:
        g = ", ".join(f"{k}={v:.4g}" for k, v in (self.gains or {}).items())
        value = "none found" if self.value is None else f"value={self.value:.4g}"
        rest = "passes the rest" if self.passes_rest else "fails the rest"
        return f"FrontierPoint({value}, {rest}{', ' + g if g else ''}, {len(self.rounds)} round(s))"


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

    def to_pandas(self) -> pd.DataFrame:
        """One row per verified design: ``design`` ("settle": the fastest at the requested
        torque limit, "tau_max": the smallest torque limit for the requested settling time,
        "curve": a trade-off point, "hold": the spec a stuck band meets), ``passes_rest``,
        the verified ``settle`` [s], ``max_torque`` [N m] and ``final_error`` [rad]
        (NaN where not measured), ``tau_limit`` [N m] (curve points), and the gains."""
        rows = []
        for name, p in (("settle", self.settle), ("tau_max", self.tau_max)):
            if p is not None:
                m = p.measured()
                if p.value is not None:
                    m["settle" if name == "settle" else "max_torque"] = float(p.value)
                rows.append({"design": name, "passes_rest": p.passes_rest, **m, **(p.gains or {})})
        if self.curve is not None:
            for r in self.curve.to_dict(orient="records"):
                rows.append({"design": "curve", "passes_rest": bool(np.isfinite(r["settle"])),
                             "tau_limit": r.pop("tau_max"), **r})
        if self.hold is not None:
            h = self.hold
            rows.append({"design": "hold", "passes_rest": True, "settle": h["settle_in_band"],
                         "final_error": h["final_error"], "in_position": h["in_position"], **h["final_error_gains"]})
        cols = ["design", "passes_rest", "settle", "max_torque", "final_error", "tau_limit"]
        df = pd.DataFrame(rows)
        return df.reindex(columns=cols + [c for c in df.columns if c not in cols])

    def plot(self, path=None):
        """The verified designs on the settling time / torque plane: the trade-off curve
        (verified worst settling time against the torque limit), the fastest design at the
        requested limit and the smallest limit for the requested time, each where the
        exact verification measured it. Saved to ``path`` when given; returns the figure."""
        from ...plotting import finish, subplots

        fig, ax = subplots(figsize=(6.0, 3.6), path=path, constrained_layout=True)
        t = self.to_pandas()
        curve = t[t.design == "curve"]
        if len(curve):
            ax.plot(curve.tau_limit, curve.settle, "o-", label="trade-off (verified)")
        for name, marker, label in (("settle", "s", "fastest at the torque limit"),
                                    ("tau_max", "^", "smallest limit for the settling time")):
            row = t[(t.design == name) & t.passes_rest]
            if len(row):
                ax.plot(row.max_torque, row.settle, marker, ms=8, label=label)
        ax.set_xlabel("torque [N m] (limit, or the largest |tau| measured)")
        ax.set_ylabel("worst settling time [s]")
        if self.hold is not None:
            ax.set_title(f"in-position window that holds: {self.hold['in_position']:.3g} rad", fontsize=9)
        if ax.lines:
            ax.legend(fontsize=8)
        return finish(fig, path)

    def __repr__(self) -> str:
        parts = []
        if self.settle is not None:
            s = self.settle
            parts.append(f"settle {s.value:.3g} s" if s.passes_rest else "settle: none found")
        if self.tau_max is not None:
            t = self.tau_max
            parts.append(f"tau_max {t.value:.3g} N m" if t.passes_rest else "tau_max: none found")
        if self.curve is not None:
            parts.append(f"curve of {len(self.curve)} points")
        if self.hold is not None:
            h = self.hold
            parts.append(f"holds a {h['in_position']:.3g} rad window, settle {h['settle_in_band']:.3g} s")
        return f"Frontier({', '.join(parts) or 'empty'})"

    def __str__(self) -> str:
        return self.report()

    def report(self) -> str:
        """Every verified frontier design and the trade-off curve as text (the words for a
        request: :meth:`message`)."""
        lines = ["frontier: what the exact verification measured"]
        if self.hold is not None:
            h = self.hold
            what = "hunting amplitude on the given axis" if h.get("variant") else "final error"
            chatter = "" if h.get("chatter") is None else f", chatter at most {h['chatter']:.3g} reversals/s"
            lines.append(f"  spec that holds: an in-position window of {h['in_position']:.3g} rad (the largest {what} "
                         f"{h['final_error']:.3g} rad, move {h['move']:.3g} rad), every move inside in "
                         f"{h['settle_in_band']:.3g} s{chatter}")
        for what, p, unit in (("fastest settling at the requested torque limit", self.settle, "s"),
                              ("smallest torque limit for the requested settling time", self.tau_max, "N m")):
            if p is None:
                continue
            if not p.passes_rest:
                lines.append(f"  {what}: no design meeting the rest of the spec")
                continue
            g = ", ".join(f"{k}={v:.5g}" for k, v in p.gains.items())
            lines.append(f"  {what}: {p.value:.4g} {unit} ({g}; {len(p.rounds)} round(s), {p.seconds:.3g} s)")
        if self.curve is not None:
            with pd.option_context("display.width", 160, "display.float_format", "{:.4g}".format):
                lines.append("  trade-off curve (settle: verified worst settling time [s] at the torque limit "
                             "tau_max [N m]):\n" + self.curve.to_string(index=False))
        return "\n".join(lines)

    def message(self, problem, request: str) -> str:
        """The answer in words: what is not reachable, and what is (with the rerun)."""
        pr = problem
        if self.hold is not None:
            h = self.hold
            chatter = "" if h.get("chatter") is None else f" --chatter {h['chatter']:.3g}"
            what = ("the verified design hunts on the given axis within" if h.get("variant") else
                    "the verified design stops up to")
            within = "" if h.get("chatter") is None else f", the torque reversing at most {h['chatter']:.3g} times a second"
            moves = "" if not h.get("moves") else " --moves " + ",".join(f"{m:.6g}" for m in h["moves"])
            every = "every move" if not h.get("moves") else (
                f"every move of {min(h['moves']):.3g} rad or more (a smaller one lies inside the hunting)")
            return (f"{request} does not hold with {pr.scheme.capitalize()}'s scheme: {what} "
                    f"{h['final_error']:.3g} rad from the target (move {h['move']:.3g} rad); these gains put "
                    f"{every} inside an in-position window of {h['in_position']:.3g} rad within "
                    f"{h['settle_in_band']:.3g} s{within} (rerun with --in-position {h['in_position']:.3g} --settle "
                    f"{_ceil(1.02 * max(h['settle_in_band'], 1e-3)):.3g}{chatter}{moves})")
        parts = [f"{request} is not reachable with {pr.scheme.capitalize()}'s scheme"]
        s, t = self.settle, self.tau_max
        if s is not None and s.passes_rest:
            g = ", ".join(f"{k} = {x:.4g}" for k, x in s.gains.items())
            m = s.slowest_move()
            slow = "" if m is None or len(pr.moves) < 2 else f", slowest on the {m:.3g} rad move"
            settle = _ceil(1.02 * s.value)
            longer = "" if settle < 0.9 * pr.horizon else f" --horizon {_ceil(settle / 0.85, 2):.3g}"
            parts.append(f"the best verified design settles in {s.value:.3g} s{slow} ({g}; rerun with --settle "
                         f"{settle:.3g}{longer})")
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
    lost = False
    for k in range(rounds + 1):
        vers = tuner.verify(sol.gains, sol, label=f"{objective} frontier design")
        bad = [v for v in vers if not v.table.passed.all()]
        rnd = tuner.act(bad, k + 1, ignore=ignore) if bad and not lost else None
        if rnd is None or k == rounds:
            break
        sol = tuner.resolve_after(rnd, sol.gains)
        log.append(rnd)
        # a re-solve that meets the band neither from the current gains nor from the linear
        # design leaves the rounds no design to act on: they end with its verification (a
        # hopeless request spent 2 more rounds of about 2 min each there; docs/performance.md)
        lost = not (sol.success or sol.met_band)
        if lost:
            tuner.say(f"frontier: the re-solve of round {rnd.index} meets the band from no start: the rounds end")
    # the spec items other than the frontier's own quantity must hold
    rest_ok = all(_rest_passes(v, tuner, ignore) for v in vers)
    return FrontierPoint(value=None, gains=dict(sol.gains), verification=vers, solution=sol, rounds=log,
                         passes_rest=rest_ok, seconds=time.perf_counter() - t0)


def _rest_passes(v: Verification, tuner: Tuner, ignore: tuple) -> bool:
    """Whether every row meets the spec but the frontier's own quantity (``ignore``: the
    settling time, which must still be finite, or the torque limit): the verification's own
    criteria (:meth:`~frictune.tune.TuneProblem.criteria`: windows, hunting, final error,
    Ms, overshoot, chatter) with that bound left out, and the axis variant's run too."""
    crit = tuner.problem.criteria(sampled=v.sampling is not None)
    if "settle" in ignore:
        crit = replace(crit, max_settling_time=None)  # "not_settled" stays: it must settle
    if "torque" in ignore:
        crit = replace(crit, max_torque=None)
    t = v.table
    ok = ~crit.failed(t.assign(band=t.window))
    if "variant_passed" in t:  # the variant's verdict holds its settling time: left out the same way
        ok &= (t.variant_passed | (("settle" in ignore) & t.variant_settling.notna())).to_numpy(bool)
    return bool(ok.all())


def settle_frontier(tuner: Tuner, rounds: int = 3, start: dict | None = None,
                    candidates: list | None = None) -> FrontierPoint:
    """The smallest verified worst-case settling time at the tuner's torque limit.

    ``candidates``: designs verified already, ``(gains, verifications, solution)`` (the
    tuned design the frontier starts from, the reference design): each is a frontier
    point too, so a frontier solve that ends worse than a design at hand (an NLP that
    fails where the request was only a little too fast) still answers with the fastest
    verified one.
    """
    tuner.say("frontier: the smallest settling time at this torque limit")
    ignore = ("settle", "never_settles", "gap")
    p = _refined(tuner, "settle", ignore, rounds, start)
    p.value = _worst_settle(p.verification)
    p.passes_rest = p.passes_rest and p.value is not None
    for gains, verified, solution in candidates or []:
        own = _worst_settle(verified) if verified else None
        if own is not None and all(_rest_passes(v, tuner, ignore) for v in verified) and \
                (not p.passes_rest or own < p.value):
            tuner.say(f"frontier: a design verified already is faster ({own:.3g} s)")
            p = FrontierPoint(value=own, gains=dict(gains), verification=list(verified),
                              solution=solution or p.solution, rounds=[], passes_rest=True, seconds=p.seconds)
    return p


def _worst_settle(vers: list) -> float | None:
    st = pd.concat([v.table.settling_time for v in vers])
    return float(st.max()) if st.notna().all() else None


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
                  hessian=tuner.hessian, progress=tuner.progress, dense=tuner.dense, search=False,
                  method=tuner.method)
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


#: the part of the horizon whose largest error is a hunting's amplitude (the spec that holds on a variant)
HUNT_TAIL = 0.25


def variant_spec_that_holds(problem, gains: dict, samplings: list) -> dict | None:
    """The in-position window, and with a chatter spec the chatter, that a design meets on
    the axis the rigid model leaves out (``problem.presliding``, ``problem.resonance``), for
    a design that passes on the rigid axis and hunts on the variant (Mallon's switching
    compensation on LuGre bristles).

    Measured on the variant check's own runs (:func:`~frictune.tune.verify.variant_runs`,
    every verified move, each loop of ``samplings``: None for the continuous loop): the
    window is the larger of the largest error and the cycle's peak-to-peak over the last
    :data:`HUNT_TAIL` of the horizon (a cycle whose swing exceeds the window is what the
    metrics call hunting) with 5 % and a rounding on top; the moves of less than twice the
    window are left out (they lie inside the hunting); the chatter is the largest torque
    reversal rate once in that window. Both are then checked by the variant's verdict
    (:func:`~frictune.tune.verify.variant_verdict`) with them as the spec: every kept move
    in its window for good, within the chatter. None when some run is not finite, no move
    is kept, or the check fails.
    """
    from ..verify import variant_runs, variant_verdict, verification_grid

    pr = problem
    scheme = pr.make_scheme(gains)
    table = verification_grid(pr, dense=True)
    runs = [(s, variant_runs(pr, scheme, table, s)) for s in samplings]
    amp, pp, move = 0.0, 0.0, None
    for _, loop in runs:
        for rows, res, _ in loop:
            e = (res.q - rows.qr.to_numpy(float)[:, None])[:, res.t >= res.t[-1] - HUNT_TAIL * (res.t[-1] - res.t[0])]
            a, span = np.abs(e).max(axis=1), e.max(axis=1) - e.min(axis=1)
            if not (np.all(np.isfinite(a)) and np.all(np.isfinite(span))):
                return None
            i = int(np.argmax(a))
            if a[i] > amp:
                amp, move = float(a[i]), float(rows.move.iloc[i])
            pp = max(pp, float(span.max()))
    # a cycle is hunting when its peak-to-peak exceeds the window (metrics.limit_cycle): the
    # window holds both the largest error and the cycle's swing
    floor = max(float(pr.window_floor), _ceil(1.05 * max(amp, pp)))
    kept = [float(m) for m in pr.moves if floor < 0.5 * m]  # a window of half a move or more positions nothing
    if not kept:
        return None
    wide = replace(pr, moves=kept, spec=replace(pr.spec, in_position=floor))

    def kept_rows(rows):  # the rows of the kept moves, in the runs' own order
        return (rows.move.abs() >= min(kept) * (1 - 1e-12)).to_numpy()

    runs = [(s, [(rows[kept_rows(rows)], res.select(kept_rows(rows)), dt) for rows, res, dt in loop
                 if kept_rows(rows).any()]) for s, loop in runs]
    table = table[kept_rows(table)]
    windows = table.assign(window=wide.window(table.move.to_numpy(float)))
    chatter = None
    if pr.spec.chatter is not None:  # the sampled loop's reversals in the wider windows
        free = replace(wide, spec=replace(wide.spec, chatter=None))
        seen = [variant_verdict(free, loop, windows, s).chatter for s, loop in runs if s is not None]
        worst = max((float(c.max()) for c in seen if c.notna().any()), default=0.0)
        chatter = max(float(pr.spec.chatter), _ceil(1.05 * worst))
    held = replace(wide, spec=replace(wide.spec, chatter=chatter))
    settle = 0.0
    for s, loop in runs:
        v = variant_verdict(held, loop, windows, s)
        if (v.reason != "").any() or v.settling_time.isna().any():
            return None
        settle = max(settle, float(v.settling_time.max()))
    out = {"in_position": floor, "final_error": amp, "move": move, "settle_in_band": settle,
           "final_error_gains": dict(gains), "chatter": chatter, "variant": True}
    if len(kept) < len(pr.moves):  # the smaller moves are inside the hunting: the moves that hold
        out["moves"] = kept
    return out


def overshoot_that_holds(vers: list[Verification]) -> str | None:
    """The answer to a design that fails by its overshoot alone (the NLP has no overshoot
    term, so no round acts on it): the verified worst overshoot and the rerun that holds,
    the spec rounded up from 1.05 x it (None when something else fails too)."""
    bad = [r for v in vers for r in v.table.reason[~v.table.passed]]
    if not bad or not all(all(part.startswith("overshoot ") for part in r.split("; ")) for r in bad):
        return None
    worst = max(float(v.table.overshoot.max()) for v in vers)
    return (f"every other item of the spec holds: the verified design overshoots by up to {worst:.3g} % (the NLP "
            f"does not model the overshoot, so no round acts on it; rerun with --overshoot {_ceil(1.05 * worst):.3g})")


def spec_that_holds(problem, gains: dict, vers: list[Verification]) -> dict | None:
    """The in-position window a design meets, measured (for a stuck band no gains remove,
    e.g. Mallon's compensation with a standstill band, or under a friction spread): the
    smallest window floor [rad] that holds every verified final error, the move that
    needed it and the worst settling time into the windows it gives.

    None when some scenario diverges or cycles, or when the window would reach half the
    smallest move (a move "in position" halfway to its target is no positioning spec).
    """
    pr = problem
    rows = pd.concat([v.table for v in vers], ignore_index=True)
    if rows.diverged.any() or rows.limit_cycle.any() or rows.final_error.isna().any():
        return None
    err = rows.final_error.abs()
    worst = int(np.argmax(err.to_numpy()))  # the move whose error sets the window
    floor = max(float(pr.window_floor), _ceil(1.05 * float(err.max())))
    if floor >= 0.5 * float(rows.move.abs().min()):
        return None
    settle = 0.0
    for v in vers:
        for r, res in zip(v.table.itertuples(), v.results):
            if res is None:
                return None
            w = max(float(pr.spec.band) * abs(float(r.move)), floor)
            st = res.metrics(band=w, stuck_tol=w).settling_time
            if st is None:
                return None
            settle = max(settle, st)
    return {"in_position": floor, "final_error": float(err.max()), "move": float(rows.move.iloc[worst]),
            "settle_in_band": settle, "final_error_gains": dict(gains)}
