"""How a dynamic fit is driven to its answer: the start, the homotopy, the exact check.

:func:`fit_dynamic` builds the problem (:mod:`.problem`), its multiple-shooting
NLP once (:mod:`.nlp`), and solves it over a homotopy in the smoothing width:

* ``law="exact"`` (default): widths ``s = torque_std x (1e-1, 1e-2, 1e-3, 1e-4)`` [force]
  of the set-valued law's time-stepping (:mod:`.model`), from ``1e-2`` in closed
  loop (the PD loop holds the simulated axis on the reference, so the widest smoothing
  is not needed to converge: the same optimum from the data-driven and from 10x-off
  starts, docs/performance.md); each stage starts from the previous stage's solution;
  the homotopy stops when the parameters stop moving (largest change of a scaled
  parameter below ``HOMOTOPY_TOL``) or at the last width. The last stage is the exact law
  to within a creep of ``~ s^2``.
* ``law="smooth"``: one stage at ``eps`` (``sgn -> tanh(v/eps)``, RK4), the model of the
  earlier fits and of the tuning NLP.

The start is data-driven (inverse-model least squares, :func:`.initial_guess`) unless
``init``/``J0`` are given; the node states always start on the measurements. The
homotopy is preceded by a **prediction-error stage** (``prediction_start``, nlgreyfast's
"prediction error, then simulation error"): the same NLP with every node held at its
measured state and no continuity constraints, so each shooting interval predicts its
samples from the measurement. That short-horizon fit is nearly linear in the
parameters; from its answer the simulation-error stages converge from starts 10x off
where the homotopy alone did not, and from the inverse-model start on the stick-slip
records in fewer iterations (the sweeps: docs/performance.md, "dynamic identification:
time, far starts").
A stage that starts from an estimate (the inverse-model or prediction-error fit, or the
previous stage's solution) starts IPOPT warm (:data:`~.nlp.WARM`); a user's start
without the prediction-error stage starts cold (IPOPT's defaults).

Then the **exact check** (:mod:`.protocol`): the estimate is simulated with the exact
event-driven simulator from the measured torque (open loop) and the fitted initial
state, and that position error is reported beside the fit's own. If the two trajectories
differ by more than ``EXACT_TOL`` of the fit's RMS residual, the report says so.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Sequence

import numpy as np

from frictune.errors import InputError, VerificationError
from frictune.model.friction import Friction, load_friction
from frictune.parameters import Parameter, Parameters
from frictune.shooting.homotopy import Stage, homotopy
from frictune.shooting.method import FitMethod
from frictune.stats import half_width
from frictune.validate import real

from ..models import DYNAMIC_DEFAULT, LAWS, ModelSpec
from ..readers.timeseries import TimeSeries, check_record
from .model import relative_error, smooth_substeps, split
from .nlp import Transcription, trajectories
from .problem import DynamicProblem, initial_guess, velocity_scale
from .result import DynamicFit

__all__ = ["fit_dynamic", "HOMOTOPY", "HOMOTOPY_CLOSED_LOOP", "HOMOTOPY_TOL", "EXACT_TOL"]

#: Smoothing widths of the exact law's homotopy, relative to the torque's standard deviation.
HOMOTOPY = (1e-1, 1e-2, 1e-3, 1e-4)
#: The closed-loop fit's homotopy: without the widest stage (module docstring).
HOMOTOPY_CLOSED_LOOP = HOMOTOPY[1:]
#: The homotopy stops when no scaled parameter moves by more than this between stages.
HOMOTOPY_TOL = 1e-4
#: The exact simulation may differ from the fitted model's by this fraction of the fit's
#: RMS position residual before the report flags it.
EXACT_TOL = 0.2

#: IPOPT statuses accepted besides success when the continuity gaps are closed: a
#: zero-residual (noise-free) problem ends with a search direction below machine precision.
_CONVERGED_ENOUGH = ("Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small")


def _as_records(data) -> list[TimeSeries]:
    if isinstance(data, TimeSeries):
        return [data]
    recs = list(data)
    if not recs or not all(isinstance(r, TimeSeries) for r in recs):
        raise InputError("fit_dynamic needs a TimeSeries or a list of them")
    return recs


def default_model() -> ModelSpec:
    """The default friction model of a dynamic fit (:data:`~frictune.identify.models.DYNAMIC_DEFAULT`)."""
    return DYNAMIC_DEFAULT


def check_fixed(model: ModelSpec, fixed: dict[str, float] | None) -> dict[str, float]:
    """``--fix`` values: known parameter names of ``model`` and values inside their physical
    range (an inertia > 0, friction magnitudes >= 0, ...); returns them as a dict."""
    fixed = dict(fixed or {})
    names = ["J"] + model.names()
    unknown = [k for k in fixed if k not in names]
    if unknown:
        raise InputError(f"cannot fix unknown parameter(s) {', '.join(unknown)}: the model has {', '.join(names)}")
    lo = dict(zip(names, np.r_[0.0, model.lower_bounds()]))
    hi = dict(zip(names, np.r_[np.inf, model.upper_bounds()]))
    for k, v in fixed.items():
        if k == "J" and not v > 0:
            raise InputError(f"--fix J={v:g}: an inertia must be > 0 (kg m^2, or kg for a linear axis)")
        if not lo[k] <= v <= hi[k]:
            raise InputError(f"--fix {k}={v:g}: outside the parameter's range [{lo[k]:g}, {hi[k]:g}]")
    return fixed


def fit_dynamic(
    data: TimeSeries | Sequence[TimeSeries],
    model: ModelSpec | None = None,
    *,
    J0: float | None = None,
    init: Friction | str | dict | None = None,
    fixed: dict[str, float] | None = None,
    segment: tuple[float | None, float | None] | None = None,
    decimate: int = 1,
    interval: int | None = 50,
    law: str = "exact",
    widths: Sequence[float] | None = None,
    eps: float | None = None,
    eps_rel: float = 0.01,
    substeps: int | None = None,
    hessian: str = "auto",
    max_iter: int = 200,
    tol: float = 1e-8,
    window: int = 21,
    threads: int = 1,
    jit: bool = False,
    closed_loop: bool = False,
    start: str = "measured",
    exact_check: bool = True,
    prediction_start: bool = True,
) -> DynamicFit:
    """Identify inertia and friction from one or more time series by multiple shooting.

    Parameters
    ----------
    data : TimeSeries or list of TimeSeries
        The experiments (see :func:`~frictune.identify.readers.timeseries.read_timeseries`);
        several are fitted together with shared parameters.
    model : ModelSpec, optional
        Friction model; default :func:`default_model`. Asymmetric models cannot have an
        offset (it trades exactly against the two Coulomb levels, in slip and in stick).
    J0 : float, optional
        Initial inertia; default from the data (inverse-model least squares).
    init : Friction, JSON path, preset or dict, optional
        Initial friction (e.g. a static fit's JSON); default from the data. A ``J`` in
        its ``meta`` is used as ``J0`` when ``J0`` is not given.
    fixed : dict, optional
        Parameters held fixed, by name: ``J`` or a model name such as ``symmetric.Fc``,
        ``positive.B``, ``offset`` (see ``ModelSpec.names()``).
    segment : (start, stop), optional
        Time window [s] of each record to use.
    decimate : int
        Keep every ``decimate``-th sample (torque averaged over each block).
    interval : int or None
        Samples per shooting interval; ``None`` is single shooting (one interval per
        record). The optimum does not depend on it; speed and robustness do.
    law : {"exact", "smooth"}
        Friction law of the fitted model (:mod:`.model`): the set-valued law
        reached by a homotopy (default), or one ``tanh`` smoothing ``eps``.
    widths : sequence of float, optional
        The exact law's homotopy widths [force], largest first; default
        ``HOMOTOPY`` (closed loop ``HOMOTOPY_CLOSED_LOOP``) x the torque's standard
        deviation.
    eps, eps_rel : float
        ``law="smooth"``: smoothing width of ``sgn(v)``; default ``eps_rel`` times the
        95th percentile of the measured speed.
    substeps : int, optional
        Steps per sample; default 1 for the exact law, from the stiffness for the smooth
        law.
    hessian : {"auto", "exact", "gauss-newton"}
        Hessian of the Lagrangian given to IPOPT. ``auto`` is ``exact``: an open-loop
        output-error fit of an integrating plant is a *large*-residual problem where
        Gauss-Newton needs hundreds of iterations, and in closed loop the exact Hessian
        converges in half of Gauss-Newton's iterations, faster overall
        (docs/performance.md). ``gauss-newton``: ``J_r^T J_r``.
    max_iter, tol : int, float
        IPOPT iteration limit (per homotopy stage) and tolerance.
    window : int
        Savitzky-Golay window [samples] (velocity initialisation, noise levels).
    threads : int
        Threads for the mapped interval evaluations.
    jit : bool
        Compile the per-interval functions with the system C compiler (falls back to
        CasADi's virtual machine without one): faster evaluations that do not repay the
        compilation on EMPS, so off by default (docs/performance.md, "dynamic
        identification: time, far starts").
    closed_loop : bool
        Fit in the records' known PD loops (EMPS): simulate from the reference and fit
        the force, the input-error criterion of Gautier et al. (2013). Needs records with
        a :class:`~frictune.identify.readers.timeseries.PDLoop` (the EMPS files have one).
    start : {"measured", "free"}
        Open loop: start each record from its measured position and the forward-
        difference velocity of its first two samples (as its simulation does, so the
        fitted criterion is the simulation error a user gets), or estimate the start.
    exact_check : bool
        Simulate the estimate with the exact event-driven simulator (module docstring).
    prediction_start : bool
        Start the homotopy from a prediction-error fit (module docstring).

    Returns
    -------
    DynamicFit

    Raises
    ------
    InputError
        Bad records or options (see :func:`~frictune.identify.readers.timeseries.check_record`).
    VerificationError
        IPOPT did not converge, or the parameters are not identifiable from the data.
    """
    if law not in LAWS:
        raise InputError(f"--law must be one of {', '.join(LAWS)}, got '{law}'")
    model = model or default_model()
    if model.offset and not model.symmetric:
        raise InputError(
            "an asymmetric friction model with an offset is not identifiable (the offset trades against the "
            "Coulomb levels of both directions); drop the offset or use the symmetric model"
        )
    fixed = check_fixed(model, fixed)
    names = ["J"] + model.names()
    n_free = len(names) - len(fixed)
    if n_free == 0:
        raise InputError("all parameters are fixed: nothing to identify")
    recs = []
    for r in _as_records(data):
        if segment is not None:
            r = r.segment(*segment)
        r = r.decimate(decimate)
        recs.append(check_record(r, n_free))
    longest = max(len(r.t) for r in recs)
    if interval is not None and interval > longest - 1:  # it would silently be single shooting
        raise InputError(f"--interval {interval} samples is longer than the record ({longest} samples"
                         f"{' after --segment/--decimate' if segment is not None or decimate != 1 else ''}); give at "
                         f"most {longest - 1}, or 'single' for single shooting")
    window = max(5, int(window) | 1)
    user_start = init is not None or J0 is not None
    J_data, fr_data = initial_guess(recs, model, window)
    J0_from = "--jhat"
    if init is not None:
        fr0 = load_friction(init)
        if J0 is None and fr0.meta.get("J") is not None:
            J0, J0_from = fr0.meta["J"], f"--init {init}: J"
        fr0 = Friction(fr0.positive, fr0.negative, fr0.offset)
        if model.kind == "coulomb-viscous":  # a Stribeck guess projects onto Fc, B
            fr0 = Friction(*(replace(s, Fs=s.Fc) for s in (fr0.positive, fr0.negative)), fr0.offset)
    else:
        fr0 = fr_data
    J0 = real(J0, J0_from, positive=True, unit="kg m^2") if J0 is not None else J_data
    if not J0 > 0:
        raise InputError(f"the initial inertia {J0:g} estimated from the data is not > 0; give --jhat or --init")
    if closed_loop and any(r.loop is None for r in recs):
        raise InputError("--closed-loop needs records with a known PD loop (reference and gains: the EMPS .mat files)")
    dt = max(r.dt for r in recs)
    if law == "exact":
        if widths is None:
            rel = HOMOTOPY_CLOSED_LOOP if closed_loop else HOMOTOPY
            widths = float(np.std(np.concatenate([r.tau for r in recs]))) * np.asarray(rel)
        widths = tuple(float(w) for w in widths)
        if not widths or not all(w > 0 for w in widths):
            raise InputError(f"homotopy widths must be positive forces, got {widths}")
    else:
        eps = eps if eps is not None else eps_rel * velocity_scale(recs, window)
        if not eps > 0:
            raise InputError(f"--eps must be > 0, got {eps}")
        widths = (float(eps),)
    method = FitMethod(interval, widths, int(substeps) if substeps else 1)
    if start not in ("measured", "free"):
        raise InputError(f"--initial-state must be 'measured' or 'free', got '{start}'")
    prob = DynamicProblem(recs, model, J0, fr0, fixed, law, window, bool(closed_loop), start)
    if law == "smooth" and not substeps:
        method = replace(method, substeps=smooth_substeps(model, prob.P0, eps, dt))
    if hessian == "auto":
        hessian = "exact"
    pe = bool(prediction_start)
    fit = _solve(prob, method, hessian, max_iter, tol, threads, jit, pe, not user_start)
    if law == "smooth" and not substeps:
        need = smooth_substeps(model, fit.values, eps, dt)
        if need > method.substeps:  # the estimate is stiffer than the guess: refit, warm-started
            J1, fr1 = split(model, fit.values)
            prob2 = replace(prob, J0=float(J1), init=Friction(fr1.positive, fr1.negative, fr1.offset))
            fit = _solve(prob2, replace(method, substeps=need), hessian, max_iter, tol, threads, jit, pe, True)
    if exact_check:
        fit.check_exact(EXACT_TOL)
    return fit


def _converged(st: dict, gap: float, prob: DynamicProblem) -> bool:
    span = max(1.0, float(np.ptp(np.concatenate([r.q for r in prob.records]))))
    return bool(st["success"] or (st["return_status"] in _CONVERGED_ENOUGH and gap < 1e-8 * span))


def _prediction_start(tr: Transcription, solver, w: np.ndarray, lbw: np.ndarray, ubw: np.ndarray, s: float):
    """The parameters by prediction error: the same NLP with every node held at its measured
    state and the continuity constraints dropped, so each interval predicts its samples
    from the measurement (a short-horizon, nearly linear fit). Returns the start for the
    simulation-error stages (these parameters, the measured nodes) and the stage's record;
    the given start when it does not converge."""
    lb, ub = lbw.copy(), ubw.copy()
    lb[tr.nz:] = ub[tr.nz:] = w[tr.nz:]
    t0 = time.perf_counter()
    sol = solver(x0=w, lbx=lb, ubx=ub, lbg=-np.inf, ubg=np.inf, p=s)
    st = solver.stats()
    ok = bool(st["success"])
    out = w.copy()
    if ok:
        out[: tr.nz] = np.array(sol["x"]).ravel()[: tr.nz]
    return out, {"iterations": int(st["iter_count"]), "status": st["return_status"], "converged": ok,
                 "seconds": time.perf_counter() - t0, "cost": float(sol["f"]), "width": s}


def _solve(prob: DynamicProblem, method: FitMethod, hessian, max_iter, tol, threads, jit, prediction_start: bool,
           estimate: bool) -> DynamicFit:
    """Solve the problem; ``estimate``: its start is an estimate (the first stage starts warm)."""
    t_setup = time.perf_counter()
    tr = Transcription(prob, method, hessian, threads, jit)
    cold = tr.solver(max_iter, tol)
    warm = tr.solver(max_iter, tol, warm=True)
    t_setup = time.perf_counter() - t_setup
    lbw, ubw = tr.bounds()
    w = np.clip(tr.w0, lbw, ubw)
    elapsed, iters = 0.0, 0
    pe = None
    if prediction_start and any(part.m > 1 for part in tr.records):  # one interval: it would be the same fit
        t0 = time.perf_counter()
        w, pe = _prediction_start(tr, cold, w, lbw, ubw, method.widths[0])
        elapsed += time.perf_counter() - t0
        iters += pe["iterations"]
    at = {"w": w, "best": None}  # the last converged stage's point and width

    def stage(s: float, i: int) -> dict:
        nonlocal elapsed, iters
        # warm from an estimate: the previous stage's, the prediction-error or the inverse-model fit
        solver = warm if at["best"] is not None or estimate or (pe is not None and pe["converged"]) else cold
        t0 = time.perf_counter()
        sol = solver(x0=at["w"], lbx=lbw, ubx=ubw, lbg=0, ubg=0, p=s)
        sec = time.perf_counter() - t0
        st = solver.stats()
        elapsed += sec
        iters += int(st["iter_count"])
        gap = float(np.max(np.abs(np.array(sol["g"])))) if tr.g.numel() else 0.0
        ok = _converged(st, gap, prob)
        w_new = np.array(sol["x"]).ravel()
        move = float(np.max(np.abs(w_new[: tr.nz] - at["w"][: tr.nz]))) if at["best"] is not None else float("nan")
        if not ok and at["best"] is None:
            raise VerificationError(
                f"dynamic fit did not converge ({st['return_status']} after {st['iter_count']} iterations); "
                "try a better initial guess (--init), a smaller --interval, more --max-iter or fix parameters")
        if ok:
            at.update(w=w_new, best=s)
        return {"width": s, "iterations": int(st["iter_count"]), "status": st["return_status"], "seconds": sec,
                "cost": float(sol["f"]), "move": move, "converged": ok}

    def stop(now: Stage) -> str | None:
        if not now.result["converged"]:
            return "a stage did not converge"  # the last converged stage is kept; the report names this one
        if np.isfinite(now.result["move"]) and now.result["move"] < HOMOTOPY_TOL:
            return "the optimum stopped moving"
        return None

    stages, _ = homotopy(method.widths, stage, stop)
    w, best = at["w"], at["best"]
    z = w[: tr.nz]
    free = prob.free
    P = prob.P0.copy()
    P[free] = z * tr.scale[free]
    P = np.clip(P, *prob.bounds())  # IPOPT may sit a hair outside a bound (bound_relax_factor)
    near = 1e-7 * np.maximum(np.abs(z), 1.0)
    at_bound = np.zeros(len(w), bool)
    at_bound[: tr.nz] = (np.abs(z - lbw[: tr.nz]) < near) | (np.abs(z - ubw[: tr.nz]) < near)
    at_bound[list(tr.start)] = True  # a measured start is not estimated
    cov_z, ssr, s2, dof = tr.covariance(w, at_bound, best)
    S = np.diag(tr.scale[free])
    cov = S @ cov_z @ S
    se = np.full(len(P), np.nan)
    se_free = np.sqrt(np.clip(np.diag(cov), 0, None))
    se_free[at_bound[: tr.nz]] = np.nan
    se[free] = se_free
    names = prob.names
    trajs, rq, rv = trajectories(prob, P, w, tr, best)
    cat = lambda key: np.concatenate([t[key] for t in trajs])  # noqa: E731
    stats = {
        "cost": 0.5 * ssr,
        "sigma2": s2,
        "dof": int(dof),
        "iterations": iters,
        "status": stages[-1]["status"],
        "solve_time": elapsed,
        "setup_time": t_setup,
        "rms_position": rq,
        "rms_velocity": rv,
        "relerr_position": relative_error(cat("q"), cat("q_sim")),
        "relerr_velocity": relative_error(cat("v_ref"), cat("v_sim")),
        "relerr_force": relative_error(cat("tau"), cat("tau_sim")) if prob.closed_loop else None,
        "closed_loop": prob.closed_loop,
        "law": prob.law,
        "width": best,
        "homotopy": stages,
        "prediction_start": pe,
        "substeps": method.substeps,
        "interval": tr.layout[0]["k"] if len(tr.layout) == 1 else [lay["k"] for lay in tr.layout],
        "samples": int(sum(lay["used"] for lay in tr.layout)),
        "records": [r.name for r in prob.records],
    }
    J, fr = split(prob.model, P)
    fr = Friction(fr.positive, fr.negative, float(fr.offset))
    lb, ub = prob.bounds()
    hw = half_width(se, stats["dof"])
    params = Parameters(Parameter(n, float(v), float(lo), float(hi), vary=bool(f), stderr=None if not f else float(e),
                                  ci95=(float(v - h), float(v + h)) if f and np.isfinite(e) else None)
                        for n, v, lo, hi, f, e, h in zip(names, P, lb, ub, free, se, hw))
    return DynamicFit(prob, float(J), fr, params, cov, stats, trajs)
