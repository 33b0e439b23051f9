"""The shooting core both NLPs share (:mod:`frictune.shooting`): the homotopy driver and
each NLP's stopping rule, one interval's derivative blocks against finite differences,
and the method objects' checks."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from frictune.errors import InputError
from frictune.model.friction import TABLE1_J, Friction, StribeckSide
from frictune.shooting import FitMethod, TuneMethod, homotopy, interval_derivatives
from frictune.validate import MAX_INTERVALS, MIN_INTERVALS


# ---------------------------------------------------------------------------- the driver
def test_homotopy_runs_widest_first_and_stops_where_the_rule_says():
    seen = []

    def stage(w, i):
        seen.append((i, w))
        return 10 * w

    out, why = homotopy((0.5, 0.2, 0.1), stage)
    assert seen == [(0, 0.5), (1, 0.2), (2, 0.1)] and out == [5.0, 2.0, 1.0] and why is None
    seen.clear()
    out, why = homotopy((0.5, 0.2, 0.1), stage, lambda at: "enough" if at.result < 3 else None)
    assert seen == [(0, 0.5), (1, 0.2)] and out == [5.0, 2.0] and why == "enough"
    lasts = []
    homotopy((0.5, 0.2, 0.1), stage, lambda at: lasts.append(at.last))
    assert lasts == [False, False, True]


# ---------------------------------------------------------------------------- the blocks
def _f(v):
    rows = ca.vertcat(v[0] ** 2 * v[1] + ca.sin(v[2]), ca.exp(0.3 * v[0]) - v[1] * v[2])
    res = ca.vertcat(v[0] - 1.0, v[1] * v[2] ** 2, ca.cos(v[0] + v[1]))
    return rows, res


def test_interval_derivatives_agree_with_finite_differences():
    """Jacobian, the Lagrangian's Hessian triangle, Gauss-Newton and gradient of one
    interval's rows and residuals, against central differences of the plain functions."""
    v = ca.SX.sym("v", 3)
    rows, res = _f(v)
    d = interval_derivatives(v, rows, residuals=res)
    fn = ca.Function("d", [v, d["lam"], d["lam_f"]], [d["jac"], d["hess"], d["gn"], d["grad"]])
    vals = ca.Function("vals", [v], [rows, res])
    x = np.array([0.4, -0.7, 1.3])
    lam, lam_f = np.array([0.8, -1.9]), 0.6
    jac, hess, gn, grad = (np.array(a.full()) for a in fn(x, lam, lam_f))
    h = 1e-6

    def rr(y):
        a, b = vals(y)
        return np.array(a.full()).ravel(), np.array(b.full()).ravel()

    def lagrangian_grad(y):  # the Lagrangian's gradient by differences of the values
        g = np.zeros(3)
        for k in range(3):
            e = np.eye(3)[k] * h
            (ra, sa), (rb, sb) = rr(y + e), rr(y - e)
            g[k] = (lam @ (ra - rb) + lam_f * 0.5 * (sa @ sa - sb @ sb)) / (2 * h)
        return g

    J_fd = np.column_stack([(rr(x + np.eye(3)[k] * h)[0] - rr(x - np.eye(3)[k] * h)[0]) / (2 * h) for k in range(3)])
    Jr = np.column_stack([(rr(x + np.eye(3)[k] * h)[1] - rr(x - np.eye(3)[k] * h)[1]) / (2 * h) for k in range(3)])
    H_fd = np.column_stack([(lagrangian_grad(x + np.eye(3)[k] * 1e-4) - lagrangian_grad(x - np.eye(3)[k] * 1e-4))
                            / 2e-4 for k in range(3)])
    np.testing.assert_allclose(jac, J_fd, rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(hess, np.triu(H_fd), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(gn, np.triu(Jr.T @ Jr), rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(grad.ravel(), Jr.T @ rr(x)[1], rtol=1e-7, atol=1e-8)
    assert np.all(np.tril(hess, -1) == 0)  # the triangle IPOPT takes


def test_interval_derivatives_without_residuals_are_the_rows_only():
    v = ca.SX.sym("v", 3)
    rows, _ = _f(v)
    d = interval_derivatives(v, rows)
    assert "gn" not in d and "grad" not in d
    fn = ca.Function("h", [v, d["lam"]], [d["hess"]])
    x, lam = np.array([0.4, -0.7, 1.3]), np.array([0.8, -1.9])
    # d2/dv2 (lam . rows) by hand: rows0 = v0^2 v1 + sin v2, rows1 = exp(0.3 v0) - v1 v2
    H = np.array([[2 * x[1] * lam[0] + 0.09 * np.exp(0.3 * x[0]) * lam[1], 2 * x[0] * lam[0], 0.0],
                  [0.0, 0.0, -lam[1]],
                  [0.0, 0.0, -np.sin(x[2]) * lam[0]]])
    np.testing.assert_allclose(np.array(fn(x, lam).full()), H, rtol=1e-12, atol=1e-14)


# ---------------------------------------------------------------------------- the methods
@pytest.mark.parametrize("n,ok", [(MIN_INTERVALS - 1, False), (MIN_INTERVALS, True), (80.0, True),
                                  (MAX_INTERVALS, True), (MAX_INTERVALS + 1, False), (20.5, False), (True, False)])
def test_tune_method_intervals(n, ok):
    if ok:
        assert TuneMethod(intervals=n).intervals == int(n)
    else:
        with pytest.raises(InputError, match="--intervals"):
            TuneMethod(intervals=n)


@pytest.mark.parametrize("widths", [(), (0.0,), (-0.01,), (0.01, 0.02), (float("nan"),)])
def test_tune_method_widths_are_positive_and_narrow(widths):
    with pytest.raises(InputError, match="--eps"):
        TuneMethod(widths=widths)


@pytest.mark.parametrize("kw", [dict(substeps=0), dict(substeps=2.5), dict(interval=0), dict(interval=1.5),
                                dict(widths=(1e-3, 1e-2))])
def test_fit_method_refuses(kw):
    with pytest.raises(InputError):
        FitMethod(**kw)


def test_the_problem_no_longer_carries_the_method():
    from frictune.tune import TuneProblem

    names = {f.name for f in dataclasses.fields(TuneProblem)}
    assert not names & {"intervals", "eps"}
    from frictune.identify.dynamic.problem import DynamicProblem

    assert not {f.name for f in dataclasses.fields(DynamicProblem)} & {"widths", "substeps", "interval"}


# ---------------------------------------------------------------------------- each NLP's stopping rule
def test_tuning_homotopy_stops_at_the_first_width_on_a_hopeless_band():
    """A settling time no gains reach within the torque limit misses the band by far at the
    widest eps: the homotopy stops there and says so (one stage, not three)."""
    from frictune.tune import TuneProblem
    from frictune.tune.problem import Spec
    from frictune.tune.transcription.nlp import RobustNLP

    pr = TuneProblem("indri", Friction.preset("table1"), "0.013:0.052:2", Jhat=TABLE1_J, moves=[1.0],
                     directions=(1.0,), spec=Spec(settle=0.5))
    said = []
    nlp = RobustNLP(pr, TuneMethod(intervals=20))
    tg = dataclasses.replace(nlp.default_targets(), settle=0.03)
    sol = nlp.solve(targets=tg, progress=said.append)
    assert [s["eps"] for s in nlp._state["stages"]] == [0.05], nlp._state["stages"]
    assert sol.status.startswith("band not met at eps=0.05"), sol.status
    assert any("stopping the homotopy" in m for m in said)


def test_fit_homotopy_stops_when_the_parameters_stop_moving(monkeypatch):
    """The identification's rule: after a stage whose parameters moved less than
    HOMOTOPY_TOL the rest of the widths are not run; with the tolerance at 0 every width is."""
    from frictune.identify import fit_dynamic
    from frictune.identify.dynamic import solve
    from frictune.identify.models import ModelSpec
    from frictune.identify.readers.timeseries import TimeSeries
    from frictune.model.schemes import Plant
    from frictune.simulation.simulate import simulate_held

    side = StribeckSide(Fs=0.6, Fc=0.6, vs=1.0, beta=2.0, B=0.1)
    n, dt = 1201, 1e-3
    t = np.arange(n) * dt
    tau = 1.6 * np.sin(2 * np.pi * 1.0 * t)
    tau[:30] = 0.3
    res = simulate_held(Plant(0.01, Friction(side, side)), tau, dt, 0.0, 0.0, per=1)
    rec = TimeSeries(t, res.q[:n], tau, None, "stick-slip")
    spec = ModelSpec(kind="coulomb-viscous", offset=False, symmetric=True)
    kw = dict(interval=20, substeps=2, exact_check=False, prediction_start=False)
    monkeypatch.setattr(solve, "HOMOTOPY_TOL", np.inf)
    short = fit_dynamic(rec, spec, **kw).stats["homotopy"]
    monkeypatch.setattr(solve, "HOMOTOPY_TOL", 0.0)
    fit = fit_dynamic(rec, spec, **kw)
    full = fit.stats["homotopy"]
    assert len(short) == 2 and all(s["converged"] for s in short)  # the first stage has no move to judge
    assert len(full) == len(solve.HOMOTOPY) and all(s["converged"] for s in full[:2])
    # the answer is the last stage that converged (here the narrowest one runs out of iterations)
    done = [s["width"] for s in full if s["converged"]]
    assert fit.stats["width"] == done[-1]


def _count_calls(nlp, fails=lambda key, i: False) -> list:
    """Wrap each of ``nlp``'s stage solvers to record ``(key, index)`` per call; a call that
    ``fails(key, index)`` reports no success (as if it ran out of iterations). The list of
    calls is returned and fills as the NLP solves."""
    calls = []

    class Counted:
        def __init__(self, key, i, solver):
            self.key, self.i, self.solver = key, i, solver

        def __call__(self, **kw):
            calls.append((self.key, self.i))
            return self.solver(**kw)

        def stats(self):
            st = dict(self.solver.stats())
            if fails(self.key, self.i):
                st.update(success=False, return_status="Maximum_Iterations_Exceeded")
            return st

    nlp._solvers = {k: [Counted(k, i, s) for i, s in enumerate(v)] for k, v in nlp._solvers.items()}
    return calls


def test_a_stage_that_runs_out_of_its_wall_time_gets_no_fallback_call():
    """The wall-time limit is the stage's: after an IPOPT call that reached it, the stage's
    fallback solvers are not called (each has its own limit, so a stage could run several
    times as long)."""
    from frictune.tune import TuneProblem
    from frictune.tune.transcription.nlp import RobustNLP

    pr = TuneProblem("indri", Friction.preset("table1"), "0.013:0.052:2", Jhat=TABLE1_J, moves=[1.0],
                     directions=(1.0,))
    nlp = RobustNLP(pr, TuneMethod(intervals=20), max_seconds=1e-3)
    calls = _count_calls(nlp)
    nlp.solve()
    stages = nlp._state["stages"]
    assert stages and all(s["status"] == "Maximum_WallTime_Exceeded" for s in stages), stages
    assert len(calls) == len(stages) and all(i == 0 for _, i in calls), calls


def test_the_final_stage_ends_with_a_cold_adaptive_call_when_both_warm_calls_fail():
    """The final eps stage calls the warm solver, its fallback and then the cold adaptive
    barrier from the same point: on Mallon's resonance re-solve both warm calls failed
    ("Restoration_Failed", then 80 iterations) and the cold one converged in 11. The warm
    calls are made to fail here (1 iteration each); the third call must run and decide."""
    from frictune.tune import TuneProblem
    from frictune.tune.transcription.nlp import RobustNLP

    pr = TuneProblem("indri", Friction.preset("table1"), "0.013:0.052:2", Jhat=TABLE1_J, moves=[1.0],
                     directions=(1.0,))
    nlp = RobustNLP(pr, TuneMethod(intervals=20, widths=(0.05, 0.02)))
    calls = _count_calls(nlp, fails=lambda key, i: key == ("warm", True) and i < 2)
    sol = nlp.solve()
    final = [c for c in calls if c[0] == ("warm", True)]
    assert final == [(("warm", True), 0), (("warm", True), 1), (("warm", True), 2)], calls
    assert sol.success and nlp._state["stages"][-1]["status"] != "Maximum_Iterations_Exceeded"
