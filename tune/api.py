"""``frictune.tune.tune``: tune, re-verify, compare, report."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import pandas as pd

from ..friction import load_friction
from ..sampling import POLE_LIMIT, Sampling, linear_poles
from ..schemes import Scheme
from .nlp import NLPSolution, RobustNLP
from .problem import Spec, TuneProblem, parse_scale_set
from .verify import Verification, side_by_side, verify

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
    reference: Verification
    label: str

    @property
    def improvement(self) -> float:
        """Reference worst cost / tuned worst cost (> 1: the tuned gains are better)."""
        return float(self.table.worst_cost.iloc[1] / self.table.worst_cost.iloc[0])

    def to_dict(self) -> dict:
        return {"reference": self.label, "table": self.table.to_dict(orient="records"),
                "improvement": self.improvement, "reference_failures": self.reference.failures}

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
        The task as validated.
    scheme : Scheme
        The scheme with the tuned gains and the nominal controller model.
    gains : dict
        Tuned gains.
    nlp : NLPSolution
        The NLP's solution and prediction.
    verification : Verification
        Exact re-verification of the tuned gains in continuous time.
    comparison : Comparison or None
        Tuned vs seed / hand gains (on the sampled loop when the problem has one).
    passed : bool
        The NLP converged and every verified scenario meets the spec (in the continuous
        and, with a sampled implementation, the sampled loop).
    reason : str
        Why it did not pass ("" when it did).
    seconds : dict
        Wall times: ``tune`` (NLP), ``verify``, ``verify_sampled``, ``compare``.
    sampled : Verification or None
        Re-verification in the drive's sampled, quantised loop (``problem.sampling``).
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

    @property
    def final(self) -> Verification:
        """The verification that decides for the drive: sampled when there is one."""
        return self.sampled if self.sampled is not None else self.verification

    def side_by_side(self) -> pd.DataFrame | None:
        """Continuous and sampled verification per scenario (None without sampling)."""
        return None if self.sampled is None else side_by_side(self.verification, self.sampled)

    def to_dict(self) -> dict:
        """The GAINS.json document (readable by :func:`frictune.schemes.load_gains`)."""
        d = self.scheme.to_dict()
        d["passed"] = self.passed
        d["reason"] = self.reason
        d["verification"] = self.final.to_dict()
        if self.sampled is not None:
            d["continuous_verification"] = self.verification.to_dict()
        d["task"] = self.problem.to_dict()
        d["friction"] = self.problem.friction.to_dict()
        d["nlp"] = self.nlp.to_dict()
        if self.comparison is not None:
            d["comparison"] = self.comparison.to_dict()
        d["seconds"] = self.seconds
        return d

    def plot(self, path=None):
        """Exact responses (error) and torques of every verified scenario; the NLP's
        prediction dashed on the tuning scenarios. Saved to ``path`` when given."""
        from ..plotting import finish, stacked

        fig, ax = stacked(2, path)
        ver, pr = self.final, self.problem
        Js = ver.table.J.to_numpy()
        lo, hi = np.log(Js.min()), np.log(Js.max())
        import matplotlib

        cmap = matplotlib.colormaps["viridis"]
        for r, res in zip(ver.table.itertuples(), ver.results):
            if res is None:
                continue
            col = cmap(0.5 if hi == lo else (np.log(r.J) - lo) / (hi - lo))
            lw = 1.2 if r.grid == "tuning" else 0.6
            ax[0].plot(res.t, (res.q - res.qr) / pr.step, color=col, lw=lw)
            ax[1].plot(res.t, res.tau, color=col, lw=lw)
        for i in range(self.nlp.q.shape[0]):
            qr = ver.table.qr.iloc[i]
            ax[0].plot(self.nlp.t, (self.nlp.q[i] - qr) / pr.step, "k--", lw=0.7)
            ax[1].plot(self.nlp.t, self.nlp.tau[i], "k--", lw=0.7)
        b = pr.spec.band
        for a in (b, -b):
            ax[0].axhline(a, color="r", lw=0.6, ls=":")
        ax[0].axvline(pr.spec.settle, color="r", lw=0.6, ls=":")
        ax[1].axhline(pr.tau_max, color="r", lw=0.6, ls=":")
        ax[1].axhline(-pr.tau_max, color="r", lw=0.6, ls=":")
        ax[0].set_ylabel("(q - q_r)/|step|")
        ax[0].set_ylim(-1.05, 1.05)
        ax[1].set_ylabel("tau [N m]")
        ax[1].set_xlabel("t [s]  (colour: J, light = large; dashed: NLP prediction)")
        fig.suptitle(f"{self.scheme}: {'PASSED' if self.passed else 'FAILED'} on {len(ver.table)} scenarios, "
                     f"{ver.loop} loop" + ("" if ver.sampling is None else f" ({ver.sampling.describe()})"), fontsize=9)
        return finish(fig, path)

    def __str__(self) -> str:
        pr = self.problem
        lines = [
            f"robust tuning of the {pr.scheme} scheme over J in [{pr.inertias[0]:.4g}, {pr.inertias[-1]:.4g}] "
            f"({pr.inertias.size} inertias x {pr.friction_scales.size} friction levels x {len(pr.directions)} "
            f"directions), Jhat={pr.Jhat:.4g}, step {pr.step:g} rad, tau_max {pr.tau_max:g} N m",
            f"objective: {pr.objective} {pr.cost.upper()} + {pr.effort:g} effort over {pr.horizon:g} s; "
            f"spec: settle <= {pr.spec.settle:g} s (band {100 * pr.spec.band:g} %), |final error| <= "
            f"{pr.spec.final_error:g} rad after {pr.verify_horizon:g} s, no limit cycle, |tau| <= tau_max",
            "gain bounds: " + ", ".join(f"{k} in [{lo:.3g}, {hi:.3g}]" for k, (lo, hi) in pr.bounds.items())
            + f" (drive {pr.drive_rate:g} Hz)",
        ]
        if pr.scheme == "mallon" and pr.r == 1.0:
            lines.append(f"observer rule: L >= {pr.rule_margin:g} x {pr.observer_rule():.4g} 1/s = "
                         f"{pr.rule_margin * pr.observer_rule():.4g} 1/s (Jhat L + bhat > max|g'|)")
        n = self.nlp
        lines.append(f"NLP: {n.status} after {n.iterations} iterations, {n.seconds:.2f} s "
                     f"(eps {' -> '.join(format(s['eps'], 'g') for s in n.stages if s.get('backoff', 1.0) == 1.0)}); "
                     "start " + ", ".join(f"{k}={v:.4g}" for k, v in n.start_gains.items()))
        backoffs = [s["backoff"] for s in n.stages if s.get("backoff", 1.0) != 1.0]
        if backoffs:
            lines.append(f"torque limit in the NLP backed off to {backoffs[-1]:.4g} x tau_max = "
                         f"{backoffs[-1] * pr.tau_max:.4g} N m after verification found |tau| peaks above tau_max "
                         f"({len(set(backoffs))} re-solve{'s' if len(set(backoffs)) > 1 else ''})")
        lines.append("tuned gains: " + ", ".join(f"{k}={v:.5g}" for k, v in self.gains.items()))
        tun = self.verification.table[self.verification.table.grid == "tuning"]
        if tun.cost_gap.notna().any():
            lines.append(f"NLP prediction vs exact simulation (tuning scenarios, eps={pr.eps[-1]:g}): "
                         f"max cost gap {100 * tun.cost_gap.max():.2f} % (tolerance {100 * pr.spec.gap_tol:g} %), "
                         f"max |q_nlp - q_sim| {tun.q_gap.max():.2e} rad")
        if pr.sampling is not None:
            R = pr.pole_radius
            worst = max(np.abs(linear_poles(self.scheme, pr.plant(J))).max() for J in pr.inertias)
            lines.append(f"sampled implementation: {pr.sampling.describe()}; NLP kept every linear pole within "
                         f"|s| <= {POLE_LIMIT} / Ts = {R:.4g} 1/s (fastest tuned pole {worst:.4g} 1/s)")
        lines.append(str(self.verification))
        if self.sampled is not None:
            lines.append(str(self.sampled))
            with pd.option_context("display.width", 200, "display.max_rows", 200, "display.float_format", "{:.4g}".format):
                lines.append("continuous vs sampled, per scenario:\n" + self.side_by_side().to_string(index=False))
        if self.comparison is not None:
            lines.append(str(self.comparison))
        lines.append(f"VERDICT: {'PASSED' if self.passed else 'FAILED: ' + self.reason}")
        return "\n".join(lines)


#: Largest verified torque excess (|tau| / tau_max) answered by backing off the NLP's limit:
#: beyond it the peaks are not the NLP's node spacing or the hold but, e.g., quantisation
#: chatter of a differenced coarse encoder, which a lower limit only trades for slowness.
MAX_EXCESS = 1.15


def _torque_excess(pr: TuneProblem, *vers: Verification | None) -> float | None:
    """``max |tau| / tau_max`` when every failing row fails by torque alone, else None."""
    rows = pd.concat([v.table for v in vers if v is not None], ignore_index=True)
    bad = rows[~rows.passed]
    if bad.empty or not bad.reason.str.match(r"^\|tau\| reaches [^;]*$").all():
        return None
    return float(bad.max_torque.max()) / float(pr.tau_max)


def _explain_nlp_failure(pr: TuneProblem, status: str) -> str:
    if "Infeasible" in status or "Restoration" in status:
        return (f"the NLP found no gains within the bounds that meet the constraints on every scenario "
                f"(IPOPT: {status}): settling within {pr.spec.settle:g} s with |tau| <= {pr.tau_max:g} N m over "
                f"J in [{pr.inertias[0]:.4g}, {pr.inertias[-1]:.4g}] looks impossible; relax --settle, raise "
                f"--tau-max, narrow --inertia or widen --bounds")
    return f"the NLP did not converge (IPOPT: {status}); try more --intervals, another --eps homotopy or --start gains"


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
    max_backoffs: int = 2,
    **options: Any,
) -> TuneResult:
    """Tune the gains of ``scheme`` over an inertia set and re-verify them exactly.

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
        E.g. ``"10%"``: the plant's Fs and Fc also take 0.9 and 1.1 of the nominal values.
    start : dict, optional
        Starting gains (default: the linear design of :meth:`TuneProblem.linear_design`).
    compare : bool
        Also verify the seed's / hand gains on the same grid.
    dense : bool
        Verify on the dense grid (>= 4x the inertias) besides the tuning scenarios.
    hessian : {"exact", "limited-memory"}
        IPOPT Hessian.
    workers : int, optional
        Processes for the verification simulations.
    progress : callable, optional
        Receives one-line progress messages.
    sampling : Sampling, optional
        The drive's implementation (sample time, encoder, delay): the NLP bounds every
        pole to ``POLE_LIMIT / Ts`` and the gains are also verified in the sampled loop.
    max_backoffs : int
        When the only failures are torque peaks above ``tau_max`` (the NLP imposes the
        limit on its nodes, in continuous time), re-solve up to this many times with the
        NLP's limit lowered by the measured excess.
    **options
        Any other :class:`TuneProblem` field (``Jhat``, ``tau_max``, ``step``, ``horizon``,
        ``cost``, ``objective``, ``effort``, ``bounds``, ``intervals``, ``eps``, ...).

    Returns
    -------
    TuneResult
        ``.passed`` tells whether the tuned gains survive verification.

    Raises
    ------
    InputError
        Invalid or infeasible input, before any solve.

    Examples
    --------
    >>> res = tune("indri", "table1", "0.013:0.052:3", settle=0.5)  # doctest: +SKIP
    >>> res.passed, res.gains  # doctest: +SKIP
    """
    say = progress or (lambda msg: None)
    sp = spec or Spec()
    changes = {k: v for k, v in (("settle", settle), ("final_error", final_error)) if v is not None}
    if changes:
        sp = Spec(**{**{k: getattr(sp, k) for k in ("settle", "final_error", "band", "overshoot", "tau_tol", "gap_tol")},
                     **changes})
    pr = TuneProblem(scheme, load_friction(friction), inertia, spec=sp,
                     friction_scales=parse_scale_set(friction_uncertainty), sampling=sampling, **options)
    pr.check_reachable()
    say(f"{len(pr.scenarios())} tuning scenarios; building the NLP ({pr.intervals} intervals each)")
    t0 = time.perf_counter()
    if start is None and pr.friction_scales.size > 1:
        # homotopy in the uncertainty set: the nominal-friction optimum starts the full problem
        # (from the linear design IPOPT can start far infeasible and wander in restoration for
        # minutes: docs/performance.md, session 2)
        say("solving the nominal-friction problem first, for a starting point")
        start = RobustNLP(pr.with_(friction_scales=np.array([1.0])), hessian=hessian).solve(progress=say).gains
    nlp = RobustNLP(pr, hessian=hessian)
    sol = nlp.solve(start=start, progress=say)
    t_tune = time.perf_counter() - t0
    t_ver = t_sv = 0.0
    for attempt in range(max_backoffs + 1):
        say(f"verifying the tuned gains by exact simulation ({pr.verify_horizon:g} s horizon)")
        t1 = time.perf_counter()
        ver = verify(pr, sol.gains, sol, dense=dense, workers=workers, label="tuned gains")
        t_ver += time.perf_counter() - t1
        sv = None
        if sampling is not None:
            say(f"verifying the tuned gains in the sampled loop ({sampling.describe()})")
            t1 = time.perf_counter()
            sv = verify(pr, sol.gains, sol, dense=dense, workers=workers, label="tuned gains", check_gap=False,
                        sampling=sampling)
            t_sv += time.perf_counter() - t1
        excess = _torque_excess(pr, ver, sv)
        if excess is None or attempt == max_backoffs or not sol.success:
            break
        if excess > MAX_EXCESS:
            say(f"verified |tau| peaks at {excess:.4g} tau_max: more than a back-off of the NLP's limit should absorb "
                f"(> {MAX_EXCESS:g}); not re-solving")
            break
        # the only failures are torque peaks the NLP did not see (between its nodes, or made
        # by the sampled controller): back the NLP's limit off by the measured excess
        backoff = sol.stages[-1].get("backoff", 1.0) / excess * 0.995
        say(f"verified |tau| peaks at {excess:.4g} tau_max: re-solving with the NLP's limit at {backoff:.4g} tau_max")
        t0 = time.perf_counter()
        sol = nlp.tighten(backoff, progress=say)
        t_tune += time.perf_counter() - t0
    final = sv if sv is not None else ver
    loops = [v for v in (ver, sv) if v is not None]
    comp = None
    t_cmp = 0.0
    if compare:
        ref, label = pr.reference_gains()
        say(f"verifying the {label} on the same grid ({final.loop} loop)")
        t2 = time.perf_counter()
        rv = verify(pr, ref, None, dense=dense, workers=workers, label=label, sampling=sampling)
        t_cmp = time.perf_counter() - t2
        table = pd.DataFrame([_design_row("tuned", sol.gains, final), _design_row(label.split(" (")[0], ref, rv)])
        comp = Comparison(table, rv, label)
    reasons = []
    if not sol.success:
        reasons.append(_explain_nlp_failure(pr, sol.status))
    for v in loops:
        if not v.passed:
            reasons.append(f"{len(v.failures)} of {len(v.table)} scenarios fail the spec in the {v.loop} loop "
                           f"(first: {v.failures[0]})"
                           + (f"; {v.realisability[0]}" if v.realisability else ""))
    if pr.scheme == "mallon" and any(((v.table.scale != 1.0) & ~v.table.passed).any() for v in loops):
        reasons.append("Mallon's compensation uses the nominal friction model, so a plant with less friction is "
                       "over-compensated (hunting) and one with more under-compensated (a stuck band); narrow "
                       "--friction-uncertainty or relax --final-error")
    return TuneResult(
        problem=pr, scheme=pr.make_scheme(sol.gains), gains=sol.gains, nlp=sol, verification=ver,
        comparison=comp, passed=not reasons, reason="; ".join(reasons),
        seconds={"tune": t_tune, "verify": t_ver, "verify_sampled": t_sv, "compare": t_cmp}, sampled=sv,
    )
