"""The tuning NLP's own machinery: block-assembled derivatives against CasADi's AD, and
the eps homotopy's warm starts.

The block derivatives (:mod:`frictune.tune.transcription.derivatives`) replace CasADi's MX derivatives in
IPOPT; here both are evaluated at the same perturbed point with random multipliers, so a
wrong index or a missed term shows up as a mismatch.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from frictune.model.friction import TABLE1_J, Friction
from frictune.model.sampling import Sampling
from frictune.tune import TuneProblem
from frictune.shooting.method import TuneMethod
from frictune.tune.transcription.nlp import RobustNLP
from frictune.tune.problem import Spec

TABLE1 = Friction.preset("table1")
J_SET = f"{0.5 * TABLE1_J}:{2 * TABLE1_J}:2"
# the frontier problems as they were built: one 1 rad move kept below the torque limit
# (the subject is what a frontier is, which the move set does not change; it only slows the NLP)
AVOID = {"moves": [1.0], "saturation": "avoid"}


#: the tests' NLP: 20 shooting intervals
METHOD = TuneMethod(intervals=20)


def _problem(scheme, **kw):
    # two move sizes: the move is a scenario dimension like any other (the default four only
    # repeat the same blocks, at 4x the cost: 117 s for the corners case)
    return TuneProblem(scheme, TABLE1, J_SET, Jhat=TABLE1_J, moves=[0.01, 1.0],
                       spec=Spec(settle=0.5 if scheme == "indri" else 1.0), **kw)


def _point(nlp: RobustNLP, rng) -> np.ndarray:
    """A trajectory-consistent point, then perturbed (so no term is zero by accident); the
    design variables T and lambda perturbed too (they are free in the frontier problems)."""
    g = nlp.problem.linear_design()
    tg = nlp.default_targets()
    w = np.zeros(nlp.nw)
    w[: nlp.lay.nth] = nlp._theta(g, tg)
    w, _ = nlp._simulated_point(w, 0.02, tg)
    keep = np.arange(w.size) >= len(nlp.names)
    return w + 0.01 * rng.standard_normal(w.size) * np.maximum(np.abs(w), 1.0) * keep


@pytest.mark.parametrize("scheme, kw", [
    ("indri", {}),
    ("mallon", {}),
    pytest.param("indri", {"cost": "itae", "objective": "mean", "friction_scales": (0.9, 1.1),
                           "friction_corners": True}, marks=pytest.mark.slow),  # 22 s: 26 scenarios
    ("mallon", {"cost": "itae", "effort": 0.1}),
    ("indri", {"sampling": Sampling(Ts=1e-3, counts=65536)}),
])
def test_block_derivatives_equal_casadi_ad(scheme, kw):
    pr = _problem(scheme, **kw)
    blocks, ad = RobustNLP(pr, METHOD, derivatives="blocks"), RobustNLP(pr, METHOD, derivatives="casadi")
    rng = np.random.default_rng(1)
    w = _point(ad, rng)
    p = [0.02, 0.3, 0.7, 0.2, 0.3, 55.0, 1.96]  # eps, cost scale, weights of cost, T, lambda, band slack, Ms bound
    lam_g = rng.standard_normal(len(ad._lbg))
    for name, args in (("nlp_jac_g", (w, p)), ("nlp_hess_l", (w, p, 0.7, lam_g))):
        got = blocks.solver.get_function(name)(*args)
        ref = ad.solver.get_function(name)(*args)
        got, ref = (np.asarray(ca.densify(a[-1] if isinstance(a, (list, tuple)) else a)) for a in (got, ref))
        assert got.shape == ref.shape
        assert np.max(np.abs(got - ref)) <= 1e-10 * max(1.0, np.max(np.abs(ref))), name
        assert np.count_nonzero(ref) > 0


def test_both_derivative_paths_reach_the_same_optimum():
    pr = _problem("mallon")
    a = RobustNLP(pr, METHOD, derivatives="blocks").solve()
    b = RobustNLP(pr, METHOD, derivatives="casadi").solve()
    assert a.success and b.success
    for k in a.gains:
        assert a.gains[k] == pytest.approx(b.gains[k], rel=1e-4)
    assert a.worst_cost == pytest.approx(b.worst_cost, rel=1e-6)


def test_every_stage_starts_on_its_own_collocation_equations():
    """The warm start of a later eps stage is a forward simulation at the previous gains:
    at the default 60 intervals the Radau residuals hold there to the rootfinder's
    tolerance, unlike on the previous stage's trajectory (Newton does not converge on
    every stick transition of much longer intervals; the NLP then starts off there)."""
    pr = _problem("indri")
    nlp = RobustNLP(pr, TuneMethod(intervals=60, widths=(0.05,)))
    nlp.solve()
    st = nlp._state
    G = nlp.solver.get_function("nlp_g")
    n_res = 6 * nlp.S * nlp.N
    p = [0.01, st["cref"], 1.0, 0.0, 0.0, 1.0, nlp.sensitivity_bound(st["targets"])]  # ..., the Ms bound
    old = np.asarray(G(st["w"], p)).ravel()[:n_res]
    new = np.asarray(G(nlp._resimulate(st["w"], 0.01, st["targets"]), p)).ravel()[:n_res]
    assert np.max(np.abs(new)) < 1e-8
    assert np.max(np.abs(old)) > 1e3 * np.max(np.abs(new))


def test_another_start_reaches_the_same_optimum():
    """Table 1, 5 inertias: from the linear design and from a start with a 3x faster
    observer (where an aggressive barrier decrease once lost the final stage) the homotopy
    converges to the same gains."""
    pr = TuneProblem("indri", TABLE1, f"{0.5 * TABLE1_J}:{2 * TABLE1_J}:5", Jhat=TABLE1_J, spec=Spec(settle=0.5),
                     **AVOID)
    g0 = pr.linear_design()
    a = RobustNLP(pr, METHOD).solve()
    b = RobustNLP(pr, METHOD).solve(start=dict(g0, mu=3 * g0["mu"]))
    assert a.success and b.success
    for k in a.gains:
        assert b.gains[k] == pytest.approx(a.gains[k], rel=1e-3)


# ---------------------------------------------------------------- the frontier problems
def test_settle_frontier_is_where_fixed_settling_times_stop_being_feasible():
    """Mallon, tau_max = 2 N m over [0.5, 2] x 0.026: the NLP with its settling time free
    finds T*; checked by the ordinary problem at fixed T (elastic band): 5 % above T* it
    meets every band, 5 % below it cannot (a second method: bisection's two sides)."""
    pr = TuneProblem("mallon", TABLE1, J_SET, Jhat=TABLE1_J, tau_max=2.0, spec=Spec(settle=1.0), **AVOID)
    nlp = RobustNLP(pr, METHOD)
    base = nlp.solve()
    assert base.success and not base.met_band  # 1 s is out of reach at 2 N m
    tg = nlp.default_targets()
    star = nlp.resolve(dataclasses.replace(tg, objective="settle"))
    assert star.success and star.met_band and star.settle > 1.0
    above = RobustNLP(pr, METHOD).solve(start=star.gains, targets=dataclasses.replace(tg, settle=1.05 * star.settle))
    below = RobustNLP(pr, METHOD).solve(start=star.gains, targets=dataclasses.replace(tg, settle=0.95 * star.settle))
    assert above.success and above.met_band
    assert not below.met_band


def test_torque_frontier_is_where_fixed_limits_stop_being_feasible():
    pr = TuneProblem("mallon", TABLE1, J_SET, Jhat=TABLE1_J, tau_max=2.0, spec=Spec(settle=1.0), **AVOID)
    nlp = RobustNLP(pr, METHOD)
    nlp.solve()
    tg = nlp.default_targets()
    star = nlp.resolve(dataclasses.replace(tg, objective="torque"))
    assert star.success and star.met_band and star.torque > 1.0
    above = RobustNLP(pr, METHOD).solve(start=star.gains, targets=dataclasses.replace(tg, torque=1.05 * star.torque))
    below = RobustNLP(pr, METHOD).solve(start=star.gains, targets=dataclasses.replace(tg, torque=0.95 * star.torque))
    assert above.met_band and not below.met_band
