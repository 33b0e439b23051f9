"""``frictune.tune.tune``: tune, re-verify, refine, and answer with the frontier when a
request cannot be met."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np
import pandas as pd

from ..model.friction import load_friction
from ..model.sampling import Sampling, angle_text, linear_poles
from ..model.schemes import Scheme
from ..parameters import Parameters
from ..shooting.method import TuneMethod
from ..verification.robustness import robustness_card
from .problem import Spec, TuneProblem, moves_text, parse_scale_set
from .strategies.frontier import (Frontier, overshoot_that_holds, settle_frontier, spec_that_holds, torque_frontier,
                                  tradeoff, variant_spec_that_holds)
from .strategies.refine import Round, Tuner, channels
from .transcription.nlp import _HOPELESS, NLPSolution, RobustNLP
from .verify import Verification, presliding_verdicts, side_by_side, verify

__all__ = ["tune", "TuneResult", "Comparison"]


@dataclass
class Comparison:
    """Tuned gains against the seed's / hand-tuned gains on the same verification grid.

    Attributes
    ----------
    table : DataFrame
        One row per design: gains, ``worst_cost`` (exact, verified), ``mean_cost``,
        ``failed`` scenarios, longest settling time, largest |tau|, ``passed``.
    reference : Verification
        Verification of the reference gains.
    label : str
        What the reference is.
    """

    table: pd.DataFrame
    reference: Verification = field(repr=False)
    label: str = ""

    @property
    def improvement(self) -> float:
        """Reference worst cost / tuned worst cost (> 1: the tuned gains are better)."""
        return float(self.table.worst_cost.iloc[1] / self.table.worst_cost.iloc[0])

    def to_dict(self) -> dict:
        return {"reference": self.label, "table": self.table.to_dict(orient="records"),
                "improvement": self.improvement, "reference_failures": self.reference.failures}

    def __repr__(self) -> str:
        ref = self.table.iloc[1]
        return (f"Comparison({self.label.split(' (')[0]}: worst cost reference/tuned {self.improvement:.3g}, "
                f"reference fails {int(ref.failed)} of {int(ref['of'])})")

    def summary(self) -> str:
        ref = self.table.iloc[1]
        return (f"comparison with the {self.label}: reference worst cost / tuned = {self.improvement:.3g}; the "
                f"reference fails {int(ref.failed)} of {int(ref['of'])} scenarios")

    def __str__(self) -> str:
        with pd.option_context("display.width", 160, "display.float_format", "{:.4g}".format):
            body = self.table.to_string(index=False)
        return (f"comparison with the {self.label} on the same grid "
                f"(reference worst cost / tuned = {self.improvement:.3g}):\n{body}")


def _design_row(name: str, gains: dict, ver: Verification) -> dict:
    t = ver.table
    return {"design": name, **{k: float(v) for k, v in gains.items()}, "worst_cost": ver.worst_cost,
            "mean_cost": float(t.cost.mean()), "failed": int((~t.passed).sum()), "of": len(t),
            "max_settling": float(t.settling_time.max()) if t.settling_time.notna().all() else np.inf,
            "max_abs_final_error": float(t.final_error.abs().max()), "max_torque": float(t.max_torque.max()),
            "passed": ver.passed}


@dataclass
class TuneResult:
    """Outcome of :func:`tune`.

    Attributes
    ----------
    problem : TuneProblem
        The task as validated (resolved).
    scheme : Scheme
        The scheme with the tuned gains and the nominal controller model.
    gains : dict
        Tuned gains.
    nlp : NLPSolution
        The last NLP solution of the design.
    verification : Verification
        Exact re-verification of the tuned gains in continuous time.
    comparison : Comparison or None
        Tuned vs seed / hand gains (on the sampled loop when the problem has one).
    passed : bool
        Every verified scenario (grid and interval search) meets the spec, in the
        continuous and, with a sampled implementation, the sampled loop.
    reason : str
        Why it did not pass ("" when it did).
    seconds : dict
        Wall times: ``tune`` (NLP solves), ``verify``, ``verify_sampled``, ``search``,
        ``frontier``, ``compare``, ``total``.
    sampled : Verification or None
        Re-verification in the drive's sampled, quantised loop.
    rounds : list of Round
        Verification-in-the-loop rounds (empty when the first solve verified).
    search : list of Verification
        The interval search's simulations between the grid points (per loop).
    certificates : list
        Linear-loop stability certificates over the inertia interval (per loop).
    frontier : Frontier or None
        What is achievable, when the request is not.
    note : str
        How the design was reached when it is not the requested problem's own optimum
        (e.g. the frontier design, which meets the request).
    card : RobustnessCard or None
        What the design tolerates that the rigid model leaves out (a first resonance, more
        delay), per inertia of the interval (:mod:`frictune.verification.robustness`).
    method : TuneMethod or None
        How the NLP was transcribed, as the rounds left it (shooting intervals, eps homotopy).
    """

    problem: TuneProblem
    scheme: Scheme
    gains: dict
    nlp: NLPSolution
    verification: Verification
    comparison: Comparison | None
    passed: bool
    reason: str
    seconds: dict = field(default_factory=dict)
    sampled: Verification | None = None
    rounds: list = field(default_factory=list)
    search: list = field(default_factory=list)
    certificates: list = field(default_factory=list)
    frontier: Frontier | None = None
    note: str = ""
    card: Any = None
    method: TuneMethod | None = None

    @property
    def final(self) -> Verification:
        """The verification that decides for the drive: sampled when there is one."""
        return self.sampled if self.sampled is not None else self.verification

    @property
    def loops(self) -> list[Verification]:
        return [v for v in (self.verification, self.sampled) if v is not None]

    @property
    def params(self) -> Parameters:
        """The tuned gains as :class:`~frictune.parameters.Parameters`, with the bounds the
        design searched within (a gain on a bound: the drive's rate or ``--bounds`` limits it)."""
        return Parameters.from_values(self.gains, bounds=self.problem.bounds)

    def side_by_side(self) -> pd.DataFrame | None:
        """Continuous and sampled verification per scenario (None without sampling)."""
        return None if self.sampled is None else side_by_side(self.verification, self.sampled)

    def to_pandas(self) -> pd.DataFrame:
        """Every verified scenario of every loop (grid and interval search), one row each."""
        parts = [v.table.assign(loop=v.loop) for v in self.loops + list(self.search)]
        return pd.concat(parts, ignore_index=True)

    def to_dict(self) -> dict:
        """The GAINS.json document (readable by :func:`frictune.model.schemes.load_gains`)."""
        d = self.scheme.to_dict()
        d["passed"] = self.passed
        d["reason"] = self.reason
        if self.note:
            d["note"] = self.note
        d["verification"] = self.final.to_dict()
        if self.sampled is not None:
            d["continuous_verification"] = self.verification.to_dict()
        d["search"] = [{"loop": s.loop, "passed": s.passed, "failures": s.failures,
                        "worst_margin": float(s.table.margin.min()),
                        "worst_at": float(s.table.J.iloc[int(s.table.margin.to_numpy().argmin())]),
                        "points": len(s.table)} for s in self.search]
        d["refinement"] = [r.to_dict() for r in self.rounds]
        d["certificate"] = [c.to_dict() for c in self.certificates]
        if self.card is not None:
            d["robustness"] = self.card.to_dict()
        if self.frontier is not None:
            d["frontier"] = self.frontier.to_dict()
        d["task"] = self.problem.to_dict()
        if self.method is not None:
            d["method"] = self.method.to_dict()
        d["friction"] = self.problem.friction.to_dict()
        d["nlp"] = self.nlp.to_dict()
        if self.comparison is not None:
            d["comparison"] = self.comparison.to_dict()
        d["seconds"] = self.seconds
        return d

    def plot(self, path=None):
        """Exact responses and torques of every verified scenario of the deciding loop, one
        column per move size (largest first): the error in its in-position windows (a
        fraction of the move, the window dotted red), the torque (the limit dotted red),
        coloured by J (light = large), failed scenarios red; the NLP's prediction dashed on
        the tuning scenarios. The time axis covers the motion (every scenario at rest
        after it). Saved to ``path`` when given."""
        import matplotlib

        from ..plotting import finish, subplots

        ver, pr = self.final, self.problem
        t = ver.table
        moves = sorted(t.move.unique(), reverse=True)
        fig, ax = subplots(2, len(moves), path=path, sharex=True, squeeze=False, constrained_layout=True,
                           figsize=(3.2 * len(moves) + 1.5, 5.4))
        cmap = matplotlib.colormaps["viridis"]
        lo, hi = np.log(t.J.min()), np.log(t.J.max())
        end = ver.motion_end()
        for r, res in zip(t.itertuples(), ver.results):
            if res is None:
                continue
            j = moves.index(r.move)
            col = "C3" if not r.passed else cmap(0.5 if hi == lo else (np.log(r.J) - lo) / (hi - lo))
            lw = 1.2 if r.grid == "tuning" else 0.6
            ax[0, j].plot(res.t, (res.q - res.qr) / r.window, color=col, lw=lw)
            ax[1, j].plot(res.t, res.tau, color=col, lw=lw)
        tun = t[t.grid == "tuning"].reset_index(drop=True)
        for i in range(min(self.nlp.q.shape[0], len(tun))):
            j = moves.index(tun.move[i])
            ax[0, j].plot(self.nlp.t, (self.nlp.q[i] - tun.qr[i]) / tun.window[i], "k--", lw=0.7)
            ax[1, j].plot(self.nlp.t, self.nlp.tau[i], "k--", lw=0.7)
        for j, m in enumerate(moves):
            w = float(pr.window(m))
            a, b = ax[0, j], ax[1, j]
            for y in (1.0, -1.0):
                a.axhline(y, color="r", lw=0.6, ls=":")
            a.axvline(pr.spec.settle, color="r", lw=0.6, ls=":")
            a.set_ylim(-min(2.5 * m / w, 50.0), min(2.5 * m / w, 50.0))
            a.set_title(f"move {m:.3g} rad (window {w:.2g} rad)", fontsize=8)
            for y in (pr.tau_max, -pr.tau_max):
                b.axhline(y, color="r", lw=0.6, ls=":")
            b.set_xlim(0.0, end)
            b.set_xlabel("t [s]")
        ax[0, 0].set_ylabel("(q - q_r) / window")
        ax[1, 0].set_ylabel("tau [N m]")
        limit = "clipped at" if pr.saturation == "clip" else "kept below"
        gains = ", ".join(f"{k}={v:.4g}" for k, v in self.gains.items())
        fig.suptitle(f"{pr.scheme} ({gains}): {'PASSED' if self.passed else 'FAILED'} on {len(t)} scenarios, "
                     f"{ver.loop} loop" + ("" if ver.sampling is None else f" ({ver.sampling.describe()})")
                     + f"\ntorque {limit} {pr.tau_max:g} N m; colour: J, light = large; red: failed; dashed: NLP",
                     fontsize=8)
        return finish(fig, path)

    def plot_frontier(self, path=None):
        """The trade-off curve: verified worst settling time against the torque limit."""
        from ..plotting import finish, stacked

        if self.frontier is None or self.frontier.curve is None:
            raise ValueError("no trade-off curve: tune with frontier=True (--frontier settle:tau_max)")
        fig, ax = stacked(1, path)
        ax = np.atleast_1d(ax)[0]
        c = self.frontier.curve
        ax.plot(c.tau_max, c.settle, "o-", label="verified (exact simulation)")
        ax.plot(c.tau_max, c.nlp_settle, "x--", lw=0.8, label="NLP (smoothed model)")
        pr = self.problem
        ax.plot([pr.tau_max], [pr.spec.settle], "r*", ms=10, label="request")
        bound = [pr.settle_bound(t) for t in c.tau_max]
        ax.plot(c.tau_max, bound, ":", color="grey", label="physical bound (full torque, no gains)")
        ax.set_xlabel("tau_max [N m]")
        ax.set_ylabel("worst settling time [s]")
        ax.legend(fontsize=8)
        ax.set_title(f"{pr.scheme}: settling time vs torque limit over J in [{pr.inertias[0]:.4g}, "
                     f"{pr.inertias[-1]:.4g}]", fontsize=9)
        return finish(fig, path)

    def plot_margins(self, path=None):
        """Bode magnitude of the sensitivity ``|S|`` [dB] of the deciding loop (sampled for a
        drive) per inertia, rigid (solid) and with the problem's resonance when it has one
        (dashed), against the Ms spec (dotted red), from a decade below the lowest crossover
        to the Nyquist frequency (sampled) or ten times the resonance. Saved to ``path``
        when given."""
        import matplotlib

        from ..model.frequency import frequency_grid, sensitivity
        from ..plotting import finish, subplots

        pr, sampling = self.problem, self.final.sampling
        fig, ax = subplots(1, 1, path=path, figsize=(7, 4), constrained_layout=True)
        cmap = matplotlib.colormaps["viridis"]
        Js = pr.inertias
        w = frequency_grid(sampling, 3000, None if pr.resonance is None else 10 * pr.resonance.frequency)
        card = self.card  # its rigid margins give the crossovers [rad/s]
        crossings = [c.rigid.get("crossover") for c in card.inertias] if card is not None else []
        crossings = [c for c in crossings if c is not None and np.isfinite(c) and c > 0]
        if crossings:
            w = w[w >= 0.1 * min(crossings)]
        for i, J in enumerate(Js):
            col = cmap(0.5 if Js.size == 1 else i / (Js.size - 1))
            plant = pr.plant(float(J))
            db = 20 * np.log10(np.abs(sensitivity(self.scheme, plant, w, sampling)))
            ax.semilogx(w / (2 * np.pi), db, color=col, lw=1.0, label=f"J={J:.4g}")
            if pr.resonance is not None:
                db = 20 * np.log10(np.abs(sensitivity(self.scheme, plant, w, sampling, pr.resonance)))
                ax.semilogx(w / (2 * np.pi), db, color=col, lw=0.8, ls="--")
        spec = pr.spec.max_sensitivity
        if spec is not None and np.isfinite(spec):
            ax.axhline(20 * np.log10(spec), color="r", lw=0.8, ls=":",
                       label=f"Ms spec {spec:g} ({20 * np.log10(spec):.3g} dB)")
        if sampling is not None:
            ax.axvline(0.5 / sampling.Ts, color="0.5", lw=0.8, ls="-.", label="Nyquist")
        ax.set_xlabel("f [Hz]")
        ax.set_ylabel("|S| [dB]")
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
        ax.legend(fontsize=7)
        axis = "rigid" if pr.resonance is None else f"rigid (solid) and {pr.resonance.describe()} (dashed)"
        ax.set_title(f"{pr.scheme}: sensitivity of the {'sampled' if sampling else 'continuous'} linear loop\n"
                     f"{axis}", fontsize=8)
        return finish(fig, path)

    def slowest_move(self) -> tuple[float, float | None]:
        """``(move [rad], worst settling time [s] or None)``: the move size that settles last
        in the deciding loop (sampled for a drive); None when some scenario never settles."""
        per = self.final.slowest()  # per move: None when some scenario never settles
        move = max(per, key=lambda m: np.inf if per[m]["settle"] is None else per[m]["settle"])
        return float(move), per[move]["settle"]

    def summary_lines(self) -> list[str]:
        pr = self.problem
        sp = pr.spec
        limit = (f"the drive clips the torque at tau_max {pr.tau_max:g} N m (the observer fed the clipped torque)"
                 if pr.saturation == "clip" else f"|tau| <= tau_max {pr.tau_max:g} N m (the design never reaches it)")
        lines = [
            f"robust tuning of the {pr.scheme} scheme over J in [{pr.inertias[0]:.4g}, {pr.inertias[-1]:.4g}] "
            f"({pr.inertias.size} inertias x {len(pr.friction_levels())} friction level(s) x {len(pr.moves)} move(s) "
            f"x {len(pr.directions)} direction(s)), Jhat={pr.Jhat:.4g}, moves {moves_text(pr.moves)}; {limit}",
            f"spec: every move in its in-position window max({100 * sp.band:g} % of the move, "
            f"{angle_text(pr.window_floor, 0.0 if pr.sampling is None else pr.sampling.step)}) within {sp.settle:g} s and for good (verified over {pr.verify_horizon:g} "
            f"s), no hunting" + ("" if sp.max_sensitivity is None else f", Ms <= {sp.max_sensitivity:g}")
            + ("" if sp.final_error is None else f", |final error| <= {sp.final_error:g} rad")
            + ("" if pr.sampling is None else f"; drive: {pr.sampling.describe()}"),
        ]
        n = self.nlp
        lines.append(f"NLP: {n.status}, {n.iterations} iterations, {n.seconds:.2f} s; tuned gains "
                     + ", ".join(f"{k}={v:.5g}" for k, v in self.gains.items()))
        if self.rounds:
            lines.append(f"verification in the loop: {len(self.rounds)} round(s)")
            lines += [f"  {r}" for r in self.rounds]
        for v in self.loops:
            lines.append(f"verification, {v.loop} loop: {v.summary()}")
        for s in self.search:
            t = s.table
            i = int(t.margin.to_numpy().argmin())
            lines.append(f"interval search ({s.loop}): {len(t)} points between the grid points, worst margin "
                         f"{t.margin.iloc[i]:+.3g} at J={t.J.iloc[i]:.4g} move {t.qr.iloc[i]:+g}"
                         + ("" if s.passed else f"; {len(s.failures)} violation(s)"))
        lines += [str(c) for c in self.certificates]
        if self.card is not None:
            lines.append(self.card.summary())
        if self.comparison is not None:
            lines.append(self.comparison.summary())
        if self.frontier is not None and self.frontier.curve is not None:
            c = self.frontier.curve
            lines.append("trade-off (tau_max [N m] -> verified worst settling [s]): "
                         + ", ".join(f"{a:.3g} -> {b:.3g}" for a, b in zip(c.tau_max, c.settle)))
        if self.note:
            lines.append(f"note: {self.note}")
        lines.append(f"VERDICT: {'PASSED' if self.passed else 'FAILED: ' + self.reason}")
        return lines

    def __str__(self) -> str:
        return "\n".join(self.summary_lines())

    def __repr__(self) -> str:
        g = ", ".join(f"{k}={v:.4g}" for k, v in self.gains.items())
        return (f"TuneResult({self.problem.scheme}, {'PASSED' if self.passed else 'FAILED'}, {g}, "
                f"{len(self.rounds)} round(s), worst verified cost {self.final.worst_cost:.4g})")

    def report(self) -> str:
        """The summary and every table (each verification, the side-by-side, the comparison)."""
        lines = self.summary_lines()[:-1]
        lines.append(self.params.report("Gains"))
        for v in self.loops + list(self.search):
            lines.append(str(v))
        if self.card is not None:
            lines.append(str(self.card))
        if self.sampled is not None:
            with pd.option_context("display.width", 200, "display.max_rows", 200, "display.float_format", "{:.4g}".format):
                lines.append("continuous vs sampled, per scenario:\n" + self.side_by_side().to_string(index=False))
        if self.comparison is not None:
            lines.append(str(self.comparison))
        lines.append(self.summary_lines()[-1])
        return "\n".join(lines)


def _certificates(pr: TuneProblem, scheme: Scheme, sampling: Sampling | None) -> list:
    try:
        from ..verification.certificate import certify
    except ImportError:  # pragma: no cover - the module lands separately
        return []
    ival = (float(pr.inertias[0]), float(pr.inertias[-1]))
    out = [certify(scheme, pr.friction, ival)]
    if sampling is not None:
        out.append(certify(scheme, pr.friction, ival, sampling=sampling))
    return out


#: the round records of the quantities that are NLP targets (the rest change the problem)
_TARGET_KEYS = ("torque limit [tau_max]", "settling time in the NLP [s]", "final-error band in the NLP [window]",
                "sensitivity bound in the NLP")


def _halfway(a, b):
    """Targets half-way (geometrically) from the feasible ``a`` to the asked ``b``."""
    out = b
    for k in ("settle", "torque", "final_error", "sensitivity"):
        x, y = getattr(a, k), getattr(b, k)
        if x is None or y is None:
            x = x if x is not None else (a.band if k == "final_error" else None)
        if x is not None and y is not None and x != y:
            out = replace(out, **{k: float(np.sqrt(x * y))})
    return out


def _halved(v: dict):
    return float(np.sqrt(v["from"] * v["to"])) if isinstance(v.get("from"), (int, float)) and v["from"] > 0 else v["to"]


def _stuck_band(vers: list[Verification]) -> bool:
    """Whether some scenario ends stuck outside its in-position window (no settling time helps)."""
    return any((v.table.stuck & (v.table.final_error.abs() > v.table.window)).any() for v in vers)


def _final_error_kind(vers: list[Verification]) -> bool:
    """Whether every failing row fails by its final error alone (a stuck band)."""
    bad = pd.concat([v.table[~v.table.passed] for v in vers], ignore_index=True)
    return bool(len(bad)) and bool((bad.final_error.abs() > bad.window).all()) and not (
        bad.diverged.any() or bad.limit_cycle.any())


def _variant_only(vers: list[Verification]) -> bool:
    """Whether some row fails and every failing row passes on the rigid axis (it fails only
    on the axis variant: a resonance or presliding the rigid model leaves out)."""
    bad = [v.table[~v.table.passed] for v in vers]
    return any(len(b) for b in bad) and all("variant_only" in b and b.variant_only.all() for b in bad if len(b))


def _settle_kind(vers: list[Verification], spec: Spec) -> bool:
    """Whether some failing row fails by settling (late or never)."""
    for v in vers:
        t = v.table[~v.table.passed]
        hunting = t.limit_cycle | (t.entry_time <= spec.settle)  # stick-slip, not a slow approach
        if (((t.settling_time > spec.settle) | (t.settling_time.isna() & ~t.stuck)) & ~hunting).any():
            return True
    return False


@dataclass
class _Loop:
    """What the refinement loop ends with (:func:`_refinement_loop`)."""

    sol: Any
    rounds: list
    vers: list
    found: list
    passed: bool
    first_infeasible: bool
    feasible_targets: Any
    last: Any  # the last verified design: (solution, verifications, search), or None


def _refinement_loop(tuner: "Tuner", sol, max_rounds: int, say) -> _Loop:
    """Verify the design, search between the grid points, and act on every failure for up
    to ``max_rounds`` rounds (a round whose tightening the NLP cannot meet is halved once)."""
    rounds: list[Round] = []
    vers: list[Verification] = []
    found: list[Verification] = []
    passed = False
    first_infeasible = not sol.met_band
    feasible_targets = None  # the targets of the last solve that met every band
    last = None  # the last verified design: (solution, verifications, search)
    for k in range(max_rounds + 1):
        if not sol.met_band and k > 0 and feasible_targets is not None:
            # the round's tightening asked more than the NLP's model can give: try half of it
            # (geometric mean of the last feasible and the asked value) before giving up
            half = _halfway(feasible_targets, tuner.targets)
            if half != tuner.targets:
                say(f"the NLP cannot meet the band after round {k} (slack {sol.slack:.3g} windows): halving its tightening")
                t0 = time.perf_counter()
                sol = tuner.solve(targets=half)
                rounds[-1].tightened = {q: dict(v, to=_halved(v) if q in _TARGET_KEYS else v["to"])
                                        for q, v in rounds[-1].tightened.items()}
                rounds[-1].gains = dict(sol.gains)
                rounds[-1].seconds += time.perf_counter() - t0
        if not sol.met_band:
            say(f"the NLP cannot meet the settling band (slack {sol.slack:.3g} windows)"
                + (": the request looks impossible" if k == 0 else ": the last round asked too much"))
            break
        feasible_targets = tuner.targets
        t0 = time.perf_counter()
        vers = tuner.verify(sol.gains, sol)
        failing = [v for v in vers if not v.passed]
        found = []
        if not failing:
            found = tuner.search(sol.gains, vers)
            failing = [v for v in found if not v.passed]
        if rounds:
            rounds[-1].seconds += time.perf_counter() - t0
        last = (sol, vers, found)
        if not failing:
            passed = True
            break
        if tuner.problem.presliding is not None and _variant_only(failing):
            say("every failure is on the LuGre presliding, which the NLP does not model: no round acts on it")
            break
        if k == max_rounds:
            break
        rnd = tuner.act(failing, k + 1)
        if rnd is None:
            break
        say(str(rnd).split(" -> ")[0])
        sol = tuner.resolve_after(rnd, sol.gains)
        rounds.append(rnd)
        say(f"round {rnd.index}: gains " + ", ".join(f"{a}={b:.4g}" for a, b in sol.gains.items()))
    return _Loop(sol, rounds, vers, found, passed, first_infeasible, feasible_targets, last)


def _reference_fallback(tuner: "Tuner", ref: dict, label: str, say):
    """``(verifications, seconds, answer)``: the reference design verified in every loop and,
    when it passes, between the grid points; ``answer`` is ``(gains, verifications, search,
    note)`` when it passes both (a request the tuner's design misses but a known design meets
    is no frontier), else None. The verifications serve the comparison either way."""
    # the reference design is verified anyway; verified first, it can be the answer
    say(f"the tuned design fails its verification: verifying the {label} as the fallback")
    t0 = time.perf_counter()
    answer = None
    ref_vers = tuner.verify(ref, None, label=label)
    if all(v.passed for v in ref_vers):
        ref_found = tuner.search(ref, ref_vers)
        if all(v.passed for v in ref_found):
            answer = (dict(ref), ref_vers, ref_found,
                      f"the NLP's design fails its exact verification; the {label} passes it in every loop and "
                      "between the grid points, and is the answer (the NLP record is of the failed design)")
    return ref_vers, time.perf_counter() - t0, answer


def tune(
    scheme: str,
    friction: Any,
    inertia: Any,
    *,
    spec: Spec | None = None,
    settle: float | None = None,
    final_error: float | None = None,
    friction_uncertainty: Any = None,
    start: dict | None = None,
    compare: bool = True,
    dense: bool = True,
    hessian: str = "exact",
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
    sampling: Sampling | None = None,
    max_rounds: int = 4,
    search: bool = True,
    frontier: bool = False,
    method: TuneMethod | None = None,
    **options: Any,
) -> TuneResult:
    """Tune the gains of ``scheme`` over an inertia set; verify them exactly and act on it.

    The NLP's design is verified by exact simulation on a dense grid (continuous and, with
    ``sampling``, the drive's sampled loop) and between the grid points (an interval
    search); every failure changes the next solve by the measured excess
    (:mod:`frictune.tune.strategies.refine`), for up to ``max_rounds`` rounds. When the request cannot
    be met, the result holds the verified frontier (:mod:`frictune.tune.strategies.frontier`): the
    smallest settling time reachable with ``tau_max`` and the smallest ``tau_max`` that
    meets the settling time, each with its gains.

    Parameters
    ----------
    scheme : {"indri", "mallon"}
        Control scheme.
    friction : Friction, str, dict
        Identified friction (a model, a JSON file, a preset name such as ``"table1"``).
    inertia : str or sequence
        The inertia set (see :func:`frictune.tune.parse_inertia_set`).
    spec : Spec, optional
        Verification requirements; ``settle`` / ``final_error`` override its fields.
    friction_uncertainty : str or float, optional
        E.g. ``"10%"``: the plant's Fs and Fc also take 0.9 and 1.1 of the nominal values
        (and, with more than one level, the corners where they move apart).
    start : dict, optional
        Starting gains (default: the linear design of :meth:`TuneProblem.linear_design`).
    compare : bool
        Also verify the seed's / hand gains on the same grid.
    dense : bool
        Verify on the dense grid (>= 4x the inertias) besides the tuning scenarios.
    hessian : {"exact", "limited-memory"}
        IPOPT Hessian.
    workers : int, optional
        Workers of the verification simulations.
    progress : callable or object, optional
        Receives one-line progress messages; an object with ``step`` and ``detail`` methods
        gets the main steps and the NLP's stages apart.
    sampling : Sampling, optional
        The drive's implementation (sample time, encoder, delay): the NLP bounds every
        pole to ``pole_limit / Ts`` and the gains are also verified in the sampled loop.
    max_rounds : int
        Verification-in-the-loop rounds after the first solve (>= 1).
    search : bool
        Search the inertia interval between the grid points once the grid passes.
    frontier : bool
        Also compute the trade-off curve (verified worst settling time against tau_max);
        only for a request that cannot be met.
    method : TuneMethod, optional
        How the NLP is transcribed (:class:`frictune.shooting.method.TuneMethod`: shooting
        intervals, the eps homotopy); default 80 intervals, eps 0.05, 0.02, 0.01 rad/s.
    **options
        Any other :class:`TuneProblem` field (``Jhat``, ``tau_max``, ``step``, ``horizon``,
        ``cost``, ``objective``, ``effort``, ``bounds``, ...).

    Returns
    -------
    TuneResult
        ``.passed`` tells whether the tuned gains survive verification.

    Raises
    ------
    InputError
        Invalid input, before any solve; ``frontier=True`` on a request that turns out
        feasible.
    VerificationError
        A settling spec that no gains can meet by a physical bound (before any solve).

    Examples
    --------
    >>> res = tune("indri", "table1", "0.013:0.052:3", settle=0.5)  # doctest: +SKIP
    >>> res.passed, res.gains  # doctest: +SKIP
    """
    t_all = time.perf_counter()
    say, detail = channels(progress)
    pr = _resolve(scheme, friction, inertia, spec, settle, final_error, friction_uncertainty, sampling, max_rounds,
                  options)
    tuner = Tuner(pr, sampling=sampling, workers=workers, hessian=hessian, progress=progress, dense=dense, search=search,
                  method=method)
    say(f"{len(pr.scenarios())} tuning scenarios; building the NLP ({tuner.method.intervals} intervals each)")
    sol = tuner.solve(start=_start(tuner, start, detail))
    loop = _refinement_loop(tuner, sol, max_rounds, say)
    d = _design(tuner, loop, say)
    ref, label = pr.reference_gains() if compare else (None, "")
    ref_vers, t_cmp = None, 0.0
    if not d.passed and compare:
        ref_vers, t_cmp, answer = _reference_fallback(tuner, ref, label, say)
        if answer is not None:
            (d.gains, d.vers, d.found, d.note), d.passed, d.hopeless = answer, True, False
    t_front = time.perf_counter()
    _frontier(tuner, d, loop, ref, ref_vers, frontier, say)
    t_front = time.perf_counter() - t_front
    if not d.vers:  # an infeasible first solve: verify its design all the same (it is what the file holds)
        d.vers = tuner.verify(d.gains, d.sol)
    comp = None
    if compare:
        comp, t_cmp = _compare(tuner, d, ref, label, ref_vers, t_cmp, say)
    # the problem as the rounds left it: a round may have changed the design itself (Mallon's
    # standstill band, 'auto' after chatter), which the file and the card must carry
    pr = tuner.problem
    design = pr.make_scheme(d.gains)
    certs = _certificates(pr, design, sampling)
    card = _card(pr, design, d.gains, sampling, say)
    reasons = _reasons(pr, d, loop, design, certs, max_rounds)
    seconds = dict(tuner.seconds, frontier=t_front, compare=t_cmp, total=time.perf_counter() - t_all)
    return TuneResult(
        problem=pr, scheme=design, gains=d.gains, nlp=d.sol, verification=d.vers[0], comparison=comp,
        passed=d.passed and not any(not c.linear_stable for c in certs), reason="; ".join(reasons), seconds=seconds,
        sampled=d.vers[1] if len(d.vers) > 1 else None, rounds=loop.rounds, search=d.found, certificates=certs,
        frontier=d.front, note=d.note, card=card, method=tuner.method,
    )


# ---------------------------------------------------------------------------- tune()'s steps
@dataclass
class _Design:
    """The design :func:`tune` settles on, as its steps change it: the gains and the NLP
    solution that made them, their verifications (every loop) and interval search, whether
    they pass, how the answer was reached (``note``), whether the failure is a stuck band
    no settling time fixes (``hopeless``) and the frontier."""

    sol: Any
    gains: dict
    vers: list
    found: list
    passed: bool
    note: str = ""
    hopeless: bool = False
    front: Frontier | None = None


def _resolve(scheme, friction, inertia, spec, settle, final_error, friction_uncertainty, sampling, max_rounds,
             options) -> TuneProblem:
    """The validated problem (every input checked before any solve)."""
    from ..errors import InputError

    if isinstance(max_rounds, bool) or not isinstance(max_rounds, (int, np.integer)) or max_rounds < 1:
        raise InputError(f"--max-rounds {max_rounds!r} must be an integer >= 1 (rounds of verification in the loop)")
    sp = spec or Spec()
    changes = {k: v for k, v in (("settle", settle), ("final_error", final_error)) if v is not None}
    if changes:
        sp = replace(sp, **changes)
    levels = parse_scale_set(friction_uncertainty)
    pr = TuneProblem(scheme, load_friction(friction), inertia, spec=sp, friction_scales=levels,
                     friction_corners=levels.size > 1, sampling=sampling, **options).resolve()
    pr.check_reachable()
    return pr


def _start(tuner: Tuner, start: dict | None, detail) -> dict | None:
    """The first solve's start: the given gains, or with a friction spread the nominal
    friction's optimum (a homotopy in the uncertainty set), else the linear design (None)."""
    pr = tuner.problem
    if start is not None or len(pr.friction_levels()) == 1:
        return start
    tuner.say("solving the nominal-friction problem first, for a starting point")
    t0 = time.perf_counter()
    start = RobustNLP(pr.with_(friction_scales=np.array([1.0]), friction_corners=False), tuner.method,
                      hessian=tuner.hessian).solve(progress=detail).gains
    tuner.seconds["tune"] += time.perf_counter() - t0
    return start


def _design(tuner: Tuner, loop: _Loop, say) -> _Design:
    """The design the refinement loop ends with. An infeasible last round keeps the last one
    verified; an infeasible first solve is verified all the same, and what its verification
    says decides which frontier: settling too late (a settling time or torque limit trades
    for it) or stuck short of the target (a stuck band, e.g. a friction spread under
    model-based compensation, that no settling time fixes and on which the frontier NLPs
    only wander)."""
    d = _Design(loop.sol, loop.sol.gains, loop.vers, loop.found, loop.passed)
    if loop.last is not None:
        d.sol, d.vers, d.found = loop.last
        d.gains = d.sol.gains
    elif loop.first_infeasible:
        d.vers = tuner.verify(d.gains, d.sol)
        d.found = tuner.search(d.gains, d.vers) if all(v.passed for v in d.vers) else []
        d.hopeless = _final_error_kind(d.vers + d.found) or _stuck_band(d.vers + d.found)
        if d.vers and all(v.passed for v in d.vers) and d.found and all(v.passed for v in d.found):
            d.passed = True  # the NLP's smoothed model missed its band, the exact loop meets the spec
            d.note = "the NLP missed its settling band in its smoothed model, but the exact verification passes"
        elif d.hopeless:
            say("verification of the NLP's best effort: a stuck band, not a late settling; measuring the spec that holds")
    return d


def _frontier(tuner: Tuner, d: _Design, loop: _Loop, ref, ref_vers, curve: bool, say) -> None:
    """What is reachable when the request is not (``d.front``): the spec that holds for a
    stuck band, or on presliding for a design that fails there only, else the settling-time
    frontier (which is the answer when it meets the request) and the torque frontier, and
    with ``curve`` the trade-off between them."""
    from ..errors import InputError

    pr = tuner.problem
    if d.hopeless and loop.last is None:
        hold = spec_that_holds(pr, d.gains, d.vers + d.found)
        d.front = Frontier(hold=hold) if hold is not None else None
    elif not d.passed and pr.presliding is not None and _variant_only(d.vers + d.found):
        say("the design passes on the rigid axis and fails with presliding: measuring the spec that holds there")
        hold = variant_spec_that_holds(pr, d.gains, [tuner.sampling])  # the deciding loop, as verified
        d.front = Frontier(hold=hold) if hold is not None else None
    elif not d.passed and (loop.first_infeasible or curve or _settle_kind(d.vers + d.found, pr.spec)):
        _settle_and_torque_frontiers(tuner, d, loop, ref, ref_vers, curve, say)
    elif not d.passed and _final_error_kind(d.vers + d.found):
        hold = spec_that_holds(pr, d.gains, d.vers + d.found)
        if hold is not None:
            d.front = Frontier(hold=hold)
    if curve and d.passed:
        raise InputError("--frontier: the request is met (verified), so there is no frontier to trace; drop "
                         "--frontier, or ask for a tighter --settle / lower --tau-max")
    if curve and (d.front is None or d.front.curve is None):
        raise InputError("--frontier settle:tau_max: this request fails by its final error (a stuck band), which no "
                         "torque limit changes, so there is no settling-time trade-off; rerun without --frontier for "
                         "the spec that holds")


def _settle_and_torque_frontiers(tuner: Tuner, d: _Design, loop: _Loop, ref, ref_vers, curve: bool, say) -> None:
    pr = tuner.problem
    if loop.feasible_targets is not None:
        tuner.targets = loop.feasible_targets  # not the tightening that asked too much
    d.front = Frontier()
    known = [(d.gains, d.vers + d.found, d.sol)]
    if ref_vers is not None:
        known.append((ref, ref_vers, None))
    s = d.front.settle = settle_frontier(tuner, start=d.gains, candidates=known)
    if not s.solution.met_band and _stuck_band(s.verification):
        # no settling time meets the band and the design stops outside a window: a stuck
        # band no gains remove (e.g. a friction spread under model-based compensation,
        # or Mallon's standstill band); the answer is the window that holds
        say("no settling time meets the band: measuring the spec that holds")
        hold = spec_that_holds(pr, s.gains, s.verification)
        d.front = Frontier(hold=hold) if hold is not None else None
        if d.front is not None:
            d.gains, d.sol, d.vers = s.gains, s.solution, s.verification
    else:
        if s.passes_rest and s.value <= pr.spec.settle:
            # the fastest design meets the request: it is the answer (e.g. a rerun with the
            # settling time the frontier printed), and the torque frontier is not needed
            sv = tuner.search(s.gains, s.verification)
            if all(v.passed for v in sv):
                d.gains, d.sol, d.vers, d.found = s.gains, s.solution, s.verification, sv
                d.passed, d.front = True, None
                d.note = "the design is the settling-time frontier's (the fastest verified design), which meets the request"
        if d.front is not None:
            d.front.tau_max = torque_frontier(tuner, start=d.gains)
    if d.front is not None and curve and d.front.tau_max is not None:
        lo = max(1.1 * pr.static_friction * float(pr.friction_scales.max()), 0.5 * pr.tau_max)
        hi = max(2.0 * pr.tau_max, 1.2 * (d.front.tau_max.value or pr.tau_max))
        d.front.curve = tradeoff(tuner, np.geomspace(lo, hi, 6), start=d.gains)


def _compare(tuner: Tuner, d: _Design, ref, label, ref_vers, t_cmp, say) -> tuple[Comparison, float]:
    """The design against the reference (the seed's or hand gains) on the same grid, in the
    deciding loop (the reference verified once: as the fallback, or here)."""
    final = d.vers[-1]
    if ref_vers is not None:
        rv = ref_vers[-1]
    else:
        say(f"verifying the {label} on the same grid ({final.loop} loop)")
        t0 = time.perf_counter()
        rv = verify(tuner.problem, ref, None, dense=tuner.dense, workers=tuner.workers, label=label,
                    sampling=tuner.sampling)
        t_cmp = time.perf_counter() - t0
    table = pd.DataFrame([_design_row("tuned", d.gains, final), _design_row(label.split(" (")[0], ref, rv)])
    return Comparison(table, rv, label), t_cmp


def _card(pr: TuneProblem, design: Scheme, gains: dict, sampling: Sampling | None, say):
    say("robustness card (first resonance, extra delay, presliding)")
    card = robustness_card(design, [pr.plant(J) for J in pr.inertias], sampling, spec=pr.spec.max_sensitivity or 2.0)
    return replace(card, presliding=presliding_verdicts(pr, gains, sampling))


def _reasons(pr: TuneProblem, d: _Design, loop: _Loop, design: Scheme, certs: list, max_rounds: int) -> list[str]:
    """Why the design does not pass, in words: the frontier's answer, else the failures of
    each loop; and every loop the linear certificate does not cover."""
    reasons = []
    if d.front is not None:
        if d.front.hold is not None:
            spread = "" if len(pr.friction_levels()) == 1 else (
                f" at friction x{pr.friction_scales.min():g}-{pr.friction_scales.max():g}")
            request = (f"every move inside its in-position window (max({100 * pr.spec.band:g} % of the move, "
                       f"{pr.window_floor:.3g} rad)) over J in [{pr.inertias[0]:.4g}, {pr.inertias[-1]:.4g}]{spread}")
        else:
            request = (f"settling <= {pr.spec.settle:g} s over J in [{pr.inertias[0]:.4g}, {pr.inertias[-1]:.4g}] with "
                       f"|tau| <= {pr.tau_max:g} N m")
        reasons.append(d.front.message(pr, request))
    elif not d.passed:
        for v in d.vers + d.found:
            if not v.passed:
                reasons.append(f"{len(v.failures)} of {len(v.table)} {'searched points' if v in d.found else 'scenarios'} "
                               f"fail the spec in the {v.loop} loop (first: {v.failures[0]})"
                               + (f"; {v.realisability[0]}" if v.realisability else ""))
        overshoot = overshoot_that_holds(d.vers + d.found)
        if overshoot is not None:
            reasons.append(overshoot)
        if loop.rounds:
            reasons.append(f"after {len(loop.rounds)} round(s) of verification in the loop (limit {max_rounds})")
        if design.compensation() is not None and any(((v.table.scale != 1.0) & ~v.table.passed).any() for v in d.vers):
            reasons.append(f"{pr.scheme.capitalize()}'s compensation uses the nominal friction model, so a plant with "
                           "less friction is over-compensated (hunting) and one with more under-compensated (a stuck "
                           "band); narrow --friction-uncertainty or relax --final-error")
    reasons += [str(c) for c in certs if not c.linear_stable]
    return reasons
