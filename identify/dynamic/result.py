"""The result of a dynamic fit: parameter table, report, exact check, validation, plot."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from frictune.model.friction import Friction
from frictune.parameters import Parameters

from ..models import DYNAMIC_DEFAULT
from ..readers.timeseries import TimeSeries, check_record
from .model import relative_error, savgol, simulate
from .problem import DynamicProblem
from .protocol import SimulationScore, check_validation_record, simulate_record, simulation_score

__all__ = ["DynamicFit", "POORLY_DETERMINED"]

#: A parameter whose 95 % half-width exceeds this fraction of its value is reported as not
#: determined by the record (its excitation does not pin it down).
POORLY_DETERMINED = 0.5


@dataclass
class DynamicFit:
    """Result of :func:`~frictune.identify.fit_dynamic`.

    Attributes
    ----------
    J : float
        Identified inertia (or mass).
    friction : Friction
        Identified friction; ``meta`` holds ``J``, ``stderr``, the fit statistics and the
        exact check, so ``friction.to_json()`` is the contract's JSON.
    params : Parameters
        ``J`` and the model's parameters (:class:`~frictune.parameters.Parameters`): value,
        bounds, whether free, standard error (NaN on a bound) and 95 % interval (Student t
        with the fit's residual degrees of freedom). ``names``, ``values`` and ``stderr``
        are its columns as arrays.
    covariance : ndarray
        Covariance of the free parameters (physical units), in ``free_names`` order.
    stats : dict
        ``cost`` (0.5 sum of squared standardised residuals), ``sigma2``, ``dof``,
        ``iterations`` (all stages), ``status``, ``solve_time`` [s] (IPOPT),
        ``setup_time`` [s] (transcription, derivatives, JIT), ``rms_position`` and
        ``rms_velocity`` (physical units), ``relerr_*`` [%] per eq. (11) of the EMPS
        description, ``law``, ``width`` (final smoothing width), ``prediction_start``
        (the prediction-error stage: width, iterations, status, seconds, cost, converged;
        None without one), ``homotopy`` (one dict per stage: width, iterations, status,
        seconds, cost, move), ``substeps``, ``interval``.
    trajectories : list of dict
        Per record: ``t``, measured ``q``, the fitted model's ``q_sim``, ``v_sim``,
        velocity reference ``v_ref`` (measured or filtered derivative).
    exact : list of dict
        The exact check per record (:meth:`check_exact`): ``rms_exact``, ``rms_fit``,
        ``difference`` (RMS of exact minus fitted model), ``agrees``; empty until run.
    """

    problem: DynamicProblem
    J: float
    friction: Friction
    params: Parameters
    covariance: np.ndarray
    stats: dict
    trajectories: list[dict]
    exact: list[dict] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._attach_meta()

    @property
    def names(self) -> list[str]:
        return self.params.names

    @property
    def values(self) -> np.ndarray:
        return self.params.values

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors, NaN for held parameters and parameters on a bound."""
        return self.params.stderr

    @property
    def free_names(self) -> list[str]:
        return [p.name for p in self.params if p.vary]

    def _attach_meta(self) -> None:
        s = self.stats
        keys = ("cost", "sigma2", "dof", "iterations", "relerr_position", "relerr_velocity", "relerr_force",
                "closed_loop", "law", "width", "substeps", "samples", "records")
        meta = {
            "J": float(self.J),
            "stderr": {n: (float(v) if np.isfinite(v) else None) for n, v in zip(self.names, self.stderr)},
            "fit": {k: s[k] for k in keys},
            "model": {"kind": self.problem.model.kind, "symmetric": self.problem.model.symmetric,
                      "offset": self.problem.model.offset, "beta": self.problem.model.beta},
            "source": "frictune identify dynamic (multiple shooting)",
        }
        if self.exact:
            meta["exact_check"] = [{k: v for k, v in e.items() if k != "q_exact"} for e in self.exact]
        f = self.friction
        self.friction = Friction(f.positive, f.negative, float(f.offset), meta)

    # ------------------------------------------------------------------ table
    def interval95(self) -> np.ndarray:
        """95 % confidence intervals ``(lo, hi)`` per parameter, one row each (NaN where
        there is none: held, or on a bound)."""
        return np.array([p.ci95 if p.ci95 is not None else (np.nan, np.nan) for p in self.params], float)

    def to_pandas(self):
        """The parameter table (:meth:`Parameters.to_pandas`) indexed by name."""
        return self.params.to_pandas()

    def not_excited(self) -> dict[str, str]:
        """Parameters the record does not determine: on a bound, or a 95 % half-width above
        ``POORLY_DETERMINED`` of the value. Name -> reason."""
        out = {}
        for p in self.params:
            if not p.vary:
                continue
            if p.ci95 is None:
                out[p.name] = "on a bound"
            elif p.ci95[1] - p.value > POORLY_DETERMINED * abs(p.value):
                out[p.name] = f"95 % interval +-{p.ci95[1] - p.value:.3g} on {p.value:.3g}"
        return out

    # ------------------------------------------------------------------ exact check
    def check_exact(self, tol: float) -> list[dict]:
        """Simulate the estimate with the exact event-driven simulator (open loop, the
        measured torque, the fitted initial state) and compare with the fitted model.

        The fit *agrees* with the exact law when the RMS difference between the exact
        simulation and the fitted model's trajectory is at most ``tol`` times the fit's
        own RMS position residual.
        """
        out = []
        if self.problem.closed_loop:  # the fitted model ran in the PD loop: score the open-loop prediction
            for rec in self.problem.records:
                sc = simulation_score(self.J, self.friction, rec)
                out.append({"record": rec.name, "rms_fit": None, "rms_exact": sc.rmse, "difference": None,
                            "tolerance": tol, "agrees": None, "q_exact": sc.q_sim, "score": sc.summary()})
            self.exact = out
            self._attach_meta()
            return out
        for rec, tr in zip(self.problem.records, self.trajectories):
            n = len(tr["t"])
            x0 = (tr["q_sim"][0], tr["v_sim"][0])
            q_ex = simulate_record(self.J, self.friction, rec.take(np.arange(n)), x0=x0)["q"]
            rms_fit = float(np.sqrt(np.mean((tr["q_sim"] - tr["q"]) ** 2)))
            rms_ex = float(np.sqrt(np.mean((q_ex - tr["q"]) ** 2)))
            diff = float(np.sqrt(np.mean((q_ex - tr["q_sim"]) ** 2)))
            out.append({"record": rec.name, "rms_fit": rms_fit, "rms_exact": rms_ex, "difference": diff,
                        "tolerance": tol, "agrees": bool(diff <= tol * rms_fit), "q_exact": q_ex})
        self.exact = out
        self._attach_meta()
        return out

    # ------------------------------------------------------------------ report
    def fit_report(self) -> str:
        """The parameter table, fit statistics, homotopy and exact check as text."""
        lines = [self.params.report()]
        s = self.stats
        lines.append(
            f"cost {s['cost']:.6g}, sigma^2 {s['sigma2']:.4g}, dof {s['dof']}, {s['iterations']} iterations, "
            f"{s['solve_time']:.2f} s ({s['status']})"
        )
        law = (f"exact friction law (set-valued stick, Moreau-Jean steps), homotopy to width {s['width']:.3g}"
               if s["law"] == "exact" else f"smoothed friction law (tanh, eps {s['width']:.3g}, RK4)")
        stages = ", ".join(f"{h['width']:.2g}: {h['iterations']} it" + ("" if h["converged"] else " FAILED")
                           for h in s["homotopy"])
        pe = s.get("prediction_start")
        if pe is not None:
            stages = (f"prediction error {pe['iterations']} it" + ("" if pe["converged"] else " (not converged: "
                      "started from the initial guess)") + ", " + stages)
        lines.append(f"{law}; {s['substeps']} step(s)/sample, interval {s['interval']} sample(s); stages {stages}")
        force = f", force {s['relerr_force']:.4g} %" if s["closed_loop"] else ""
        lines.append(
            f"{'closed-loop (force fitted)' if s['closed_loop'] else 'open-loop (position fitted)'}; relative error "
            f"(EMPS eq. 11): position {s['relerr_position']:.4g} %, velocity {s['relerr_velocity']:.4g} %{force}"
        )
        if self.problem.model == DYNAMIC_DEFAULT:
            f = self.friction
            lines.append(f"model: the default, Coulomb + viscous + offset (Coulomb {f.positive.Fc + f.offset:.4g} "
                         f"forwards, {f.negative.Fc - f.offset:.4g} backwards; per-direction viscous coefficients, "
                         "--asymmetric, predicted the EMPS validation record worse: docs/design.md)")
        poor = self.not_excited()
        if poor:
            lines.append("not determined by this record: " + "; ".join(f"{k} ({v})" for k, v in poor.items()))
        for e in self.exact:
            if e["agrees"] is None:
                lines.append(f"exact check on {e['record']}: open-loop simulation from the measured torque with the "
                             f"exact event-driven simulator (the fit ran in the record's PD loop): position RMSE "
                             f"{e['rms_exact']:.4g} ({1000 * e['rms_exact']:.4g} x 1e-3) after {e['score']['skip']} "
                             "samples")
                continue
            verdict = ("agrees" if e["agrees"] else
                       f"DIFFERS by more than {e['tolerance']:.0%} of the fit's residual: the fitted model is not the "
                       "exact law here (more --substeps, or the smoothing did not reach the exact law)")
            lines.append(
                f"exact check on {e['record']}: RMS position error {e['rms_exact']:.4g} with the exact event-driven "
                f"simulator, {e['rms_fit']:.4g} with the fitted model (difference {e['difference']:.3g}): {verdict}")
        return "\n".join(lines)

    def report(self) -> str:
        """The parameter table, fit statistics, homotopy and exact check as text (:meth:`fit_report`)."""
        return self.fit_report()

    def __str__(self) -> str:
        return self.fit_report()

    def __repr__(self) -> str:
        s, f, m = self.stats, self.friction, self.problem.model

        def side(d):
            return f"Fc={d.Fc:.4g} B={d.B:.3g}"

        sides = side(f.positive) if m.symmetric else f"q'>0 {side(f.positive)}, q'<0 {side(f.negative)}"
        offset = f", offset={float(f.offset):.3g}" if m.offset else ""
        return (f"DynamicFit({m.kind}, {s['law']} law, {len(s['records'])} record(s), {s['samples']} samples, "
                f"J={self.J:.4g}, {sides}{offset}, RMS position {s['rms_position']:.2g}, {s['status']})")

    def to_dict(self) -> dict:
        """The friction JSON of the contract plus ``J``, ``stderr``, ``fit`` and ``exact_check``."""
        return self.friction.to_dict()

    # ------------------------------------------------------------------ validation
    def score(self, record: TimeSeries) -> SimulationScore:
        """The open-loop exact-simulation score on a record (the EMPS protocol, :mod:`.protocol`)."""
        check_validation_record(self.problem.records[0], record)
        return simulation_score(self.J, self.friction, record)

    def validate(self, record: TimeSeries, closed_loop: bool | None = None) -> dict:
        """What the model predicts on another record.

        Parameters
        ----------
        record : TimeSeries
            The validation record (same units and sampling as the estimation record).
        closed_loop : bool or None
            Also simulate the fitted model in the record's PD loop (as the EMPS authors
            do: reference in, force, position, velocity out); ``None``: when it has one.

        Returns
        -------
        dict
            ``protocol``: the :class:`~.protocol.SimulationScore` (exact simulator, open
            loop from the measured torque); ``position``, ``velocity``, ``force``
            relative errors [%] of the fitted model's simulation (closed loop when the
            record has a loop, else open loop), ``closed_loop``, ``inverse_force`` (the
            force of ``J a + F_f(v) + offset`` on the filtered measurement, the EMPS
            cross-test validation) and the ``trajectory``.
        """
        check_record(record)
        score = self.score(record)
        cl = record.loop is not None if closed_loop is None else closed_loop
        p = self.problem
        sim = simulate(self.J, self.friction, record, p.law, self.stats["width"], self.stats["substeps"], closed_loop=cl)
        v_ref = record.v if record.v is not None else savgol(record.q, record.dt, p.window, 1)
        a_ref = savgol(record.q, record.dt, p.window, 2)
        inv = self.J * a_ref + self.friction.sliding(v_ref) + self.friction.offset
        return {
            "record": record.name,
            "protocol": score,
            "closed_loop": cl,
            "position": relative_error(record.q, sim["q"]),
            "velocity": relative_error(v_ref, sim["v"]),
            "force": relative_error(record.tau, sim["tau"]) if cl else float("nan"),
            "inverse_force": relative_error(record.tau, inv),
            "trajectory": sim,
        }

    # ------------------------------------------------------------------ plot
    def plot(self, path=None, validation: dict | None = None):
        """Measured vs simulated position and its error over time, and the friction curve.

        The simulated positions are the exact event-driven simulation from the measured
        torque (the exact check, and the validation record's protocol score when given).

        Parameters
        ----------
        path : str or Path or None
            Save the figure there (format from the suffix); otherwise return it.
        validation : dict or None
            A :meth:`validate` result to draw as well.
        """
        from frictune.plotting import finish, subplots

        fig, ax = subplots(3, 1, path=path, figsize=(9, 9), constrained_layout=True)
        for tr, ex in zip(self.trajectories, self.exact or [None] * len(self.trajectories)):
            ax[0].plot(tr["t"], tr["q"], "k-", lw=1.2, label=f"measured ({tr['name']})")
            # the exact simulation runs over the whole record, the fit over its whole intervals
            q_sim = ex["q_exact"][: len(tr["t"])] if ex is not None else tr["q_sim"]
            what = "exact simulation" if ex is not None else "fitted model"
            ax[0].plot(tr["t"], q_sim, "r--", lw=1, label=f"{what} (estimation)")
            ax[1].plot(tr["t"], q_sim - tr["q"], "r-", lw=0.8, label=f"{what} - measured ({tr['name']})")
        if validation is not None:
            sc = validation["protocol"]
            ax[0].plot(sc.t, sc.q, "0.4", lw=1.2, label=f"measured ({sc.record})")
            ax[0].plot(sc.t, sc.q_sim, "b:", lw=1, label=f"exact simulation ({sc.record})")
            ax[1].plot(sc.t, sc.q_sim - sc.q, "b-", lw=0.8,
                       label=f"exact simulation - measured ({sc.record}), RMSE x1000 = {sc.score:.3g}")
        ax[0].set_ylabel("position")
        ax[1].set_ylabel("position error")
        ax[1].set_xlabel("time [s]")
        vmax = max(float(np.max(np.abs(tr["v_ref"]))) for tr in self.trajectories)
        v = np.linspace(-1.1 * vmax, 1.1 * vmax, 801)
        v = v[v != 0]
        ax[2].plot(v, self.friction.sliding(v) + self.friction.offset, "r-", label="identified F_f(v) + offset")
        ax[2].set_xlabel("velocity")
        ax[2].set_ylabel("friction")
        for a in ax:
            a.grid(True, alpha=0.3)
            a.legend(loc="best", fontsize=8)
        ax[0].set_title(f"J = {self.J:.5g}")
        finish(fig, path, dpi=None)
        return None if path is not None else fig
