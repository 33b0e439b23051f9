"""Behaviours of ``frictune tune`` / ``simulate`` that had no test that fails when they break.

Each test checks the behaviour against something computed independently of the code under
test: a closed-form steady state or settling time, a hand evaluation of a documented formula,
an integral or a count taken with numpy on a trajectory simulated here, or a second solve
whose optimum must be ordered against the first. The problems are small (two inertias, one
move, 20 shooting intervals, a short verification horizon, no dense grid or comparison
unless the behaviour is about them), as in tests/test_tune.py and tests/test_tune_nlp.py.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import brentq

from frictune.cli import main
from frictune.model.friction import Friction
from frictune.model.sampling import Sampling
from frictune.model.schemes import Indri, Mallon, Plant
from frictune.simulation.simulate import simulate
from frictune.tune import Spec, TuneProblem, default_bounds, tune, verify
from frictune.shooting.method import TuneMethod
from frictune.tune.transcription.nlp import RobustNLP
from frictune.tune.verify import OUTPUT_STEPS

TABLE1 = Friction.preset("table1")
J_SET = "0.013:0.052:2"  # Jhat = sqrt(0.013 * 0.052) = 0.026
#: a plant with no Coulomb or Stribeck friction (a linear loop: closed forms hold exactly)
VISCOUS = Friction.symmetric(0.0, 0.0, 1.0, 1.0, 0.05)
#: the small, fast tuning task of the existing tests (one 1 rad move kept below the limit)
SMALL = dict(moves=[1.0], saturation="avoid")
#: its NLP: 20 shooting intervals
METHOD = TuneMethod(intervals=20)
#: tune() without the slow extras (no comparison, no dense grid, no search, one round)
QUICK = dict(compare=False, dense=False, search=False, max_rounds=1)
#: the CLI's equivalent of QUICK (the dense grid stays: the CLI has no option for it)
CLI_BASE = ["tune", "--scheme", "indri", "--inertia", J_SET, "--moves", "1", "--intervals", "20",
            "--verify-horizon", "3", "--no-compare", "--max-rounds", "1", "--saturation", "avoid", "-q", "--force"]


def _cli(tmp_path, capsys, *extra):
    """Run ``frictune tune`` with the small task; its exit code, GAINS.json, table and stderr."""
    out, table = tmp_path / "g.json", tmp_path / "t.csv"
    rc = main([*CLI_BASE, *extra, "--out", str(out), "--table", str(table)])
    err = capsys.readouterr().err
    doc = json.loads(out.read_text()) if out.exists() else None
    tab = pd.read_csv(table) if table.exists() else None
    return rc, doc, tab, err


def _trapz(y, t):
    y, t = np.asarray(y, float), np.asarray(t, float)
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


# ------------------------------------------------------------------ 1. the plant offset
def test_offset_is_removed_by_indris_observer_and_kept_by_a_pd_in_simulation():
    """A constant load torque on a plant with viscous friction only (a linear loop).

    Indri (PD + disturbance observer, integral action): at rest ``q'' = 0``, ``dhat' = 0``
    gives ``dhat = -u`` and ``u = -Kp e - dhat``, so ``e = 0``; the torque balances the
    load, ``tau = offset``, and the observer's estimate is ``dhat = -offset / J`` (J = Jhat).
    Mallon with r = 0 (PD on an observer velocity, no integral action): at rest the
    observer settles at ``vhat (bhat + Jhat L) = uc`` and ``uc = offset``, so the error is
    ``qr - q = offset (bhat + n2 + Jhat L) / (n1 (bhat + Jhat L))``, by hand."""
    off, J = 0.5, 0.026
    plant = Plant(J, Friction.symmetric(0.0, 0.0, 1.0, 1.0, 0.05, offset=off))
    ind = Indri(900.0, 60.0, 50.0, Jhat=J)
    r = simulate(ind, plant, qr=1.0, horizon=5.0)
    assert r.v[-1] == pytest.approx(0.0, abs=1e-9)
    assert r.q[-1] - 1.0 == pytest.approx(0.0, abs=1e-9)  # no steady error
    assert r.tau[-1] == pytest.approx(off, rel=1e-9)  # the torque carries the load
    dhat = r.ctrl[-1, 0] + ind.mu * r.v[-1]  # xi = dhat - mu v
    assert dhat == pytest.approx(-off / J, rel=1e-9)

    n1, n2, L, bhat = 0.026 * 400.0, 2 * 20.0 * 0.026, 150.0, 0.0
    pd_ = Mallon(n1, n2, L, r=0.0, Jhat=J, bhat=bhat)
    r2 = simulate(pd_, plant, qr=1.0, horizon=10.0)
    e_hand = off * (bhat + n2 + J * L) / (n1 * (bhat + J * L))  # = 0.0609 rad
    assert 1.0 - r2.q[-1] == pytest.approx(e_hand, rel=1e-6)  # short of the target, by the offset's pull
    assert r2.tau[-1] == pytest.approx(off, rel=1e-6)

    # with Table 1's set-valued friction the axis rests where the load is inside the friction
    # band: tau - offset in [-Fs-, +Fs+]; with offset > 2 Fs that excludes every torque a plant
    # without the offset could rest with ([-Fs-, +Fs+] itself)
    big = 1.5
    fo = Friction(TABLE1.positive, TABLE1.negative, offset=big)
    r3 = simulate(ind, Plant(J, fo), qr=1.0, horizon=10.0)
    assert r3.v[-1] == 0.0 and abs(r3.q[-1] - 1.0) < 1e-6
    assert big - TABLE1.negative.Fs - 1e-9 <= r3.tau[-1] <= big + TABLE1.positive.Fs + 1e-9


def test_a_tuning_problem_with_an_offset_settles_and_its_verification_carries_the_offset():
    """Tuned for Table 1 plus a 1.5 N m load (more than twice Fs): the verified design
    settles in every scenario, and every verified run ends at rest with a torque that only a
    plant carrying the offset can rest with, ``tau - offset`` inside ``[-Fs-, +Fs+]``
    (without the offset it would have to be inside ``[-Fs-, +Fs+]``: disjoint)."""
    off = 1.5
    fo = Friction(TABLE1.positive, TABLE1.negative, offset=off)
    res = tune("indri", fo, J_SET, settle=0.5, verify_horizon=5.0, **SMALL, method=METHOD, **QUICK)
    assert res.passed, res.reason
    t = res.verification.table
    assert set(np.sign(t.qr)) == {1.0, -1.0} and len(t) == 4
    assert (t.settling_time <= 0.5).all() and (t.final_error.abs() <= t.window).all()
    lo, hi = off - float(TABLE1.negative.Fs), off + float(TABLE1.positive.Fs)
    for row, run in zip(t.itertuples(), res.verification.results):
        assert run.v[-1] == 0.0, row
        assert lo - 1e-9 <= run.tau[-1] <= hi + 1e-9, (row.J, row.qr, run.tau[-1])
        assert not abs(run.tau[-1]) <= max(TABLE1.positive.Fs, TABLE1.negative.Fs)
    # the default limit follows the breakaway load with the offset: 5 (Fs+ + offset)
    assert res.problem.tau_max == pytest.approx(round(5 * (float(TABLE1.positive.Fs) + off), 3))


# ------------------------------------------------------------------ 2. --direction
@pytest.mark.parametrize("dirs", [(1.0,), (-1.0,), (1.0, -1.0)])
def test_direction_decides_which_moves_are_tuned_and_verified(dirs):
    res = tune("indri", TABLE1, J_SET, settle=0.5, directions=dirs, verify_horizon=3.0, **SMALL, method=METHOD,
               **dict(QUICK, dense=True))
    t = res.verification.table
    assert set(np.sign(res.nlp.scenarios.qr)) == set(dirs)  # the NLP's scenarios
    assert set(np.sign(t.qr)) == set(dirs)  # the verification's, dense grid included
    assert (t.grid == "dense").any()
    # every verified inertia has each asked direction exactly once (one move size)
    per = t.groupby("J").qr.apply(lambda q: sorted(np.sign(q)))
    assert all(p == sorted(dirs) for p in per), per


def test_cli_direction_minus_verifies_only_negative_moves(tmp_path, capsys):
    rc, doc, tab, err = _cli(tmp_path, capsys, "--direction", "-", "--no-search")
    assert rc == 0, err
    assert doc["task"]["directions"] == [-1.0]
    assert len(tab) == 8 and (tab.qr == -1.0).all()  # 8 dense inertias, the one move, backwards
    rows = doc["verification"]["scenarios"]
    assert {r["qr"] for r in rows} == {-1.0}


# ------------------------------------------------------------------ 3. --objective mean
def test_objective_mean_minimises_the_mean_of_the_scenario_costs():
    """Two NLPs of one task (ITAE over J in [0.013, 0.104] and both directions, where the worst and
    the mean scenario differ), one per objective. (a) The reported objective of the mean
    NLP, times its cost scale, is the numpy mean of its scenario costs (and not their
    maximum); that of the worst-case NLP is their maximum. (b) Each optimum beats the other
    on its own measure: the mean design's mean cost is below the worst design's, the worst
    design's worst cost below the mean design's, and the two designs differ."""
    sols = {}
    for obj in ("worst", "mean"):
        nlp = RobustNLP(TuneProblem("indri", TABLE1, "0.013:0.104:2", cost="itae", objective=obj,
                                    spec=Spec(settle=0.7), **SMALL), METHOD)
        s = nlp.solve()
        assert s.success and s.met_band, s.status
        value = s.stages[-1]["value"] * nlp._state["cref"]
        sols[obj] = (s, value)
    (w, w_val), (m, m_val) = sols["worst"], sols["mean"]
    assert m_val == pytest.approx(float(np.mean(m.cost)), rel=1e-5)  # IPOPT tolerance and the ~0 band slack
    assert not m_val == pytest.approx(float(np.max(m.cost)), rel=1e-3)
    assert w_val == pytest.approx(float(np.max(w.cost)), rel=1e-5)
    assert np.mean(m.cost) < np.mean(w.cost) * (1 - 1e-2)
    assert np.max(w.cost) < np.max(m.cost) * (1 - 1e-2)
    assert any(abs(m.gains[k] / w.gains[k] - 1) > 1e-2 for k in m.gains)


# ------------------------------------------------------------------ 4. --cost itae
def test_itae_is_solved_and_the_verified_cost_is_the_itae_of_the_trajectory():
    """Tuned with ``cost="itae"``: the design passes and the NLP's cost matches the exact
    one; each verified row's cost is, recomputed here from a fresh exact simulation by the
    trapezoid rule over the tuning horizon, ``int t |e| dt / |move| + effort int
    (tau / tau_max)^2 dt``, which the ISE does not give."""
    res = tune("indri", TABLE1, J_SET, settle=0.5, cost="itae", verify_horizon=3.0, **SMALL, method=METHOD, **QUICK)
    pr = res.problem
    t = res.verification.table
    dt = min(1e-3, pr.horizon / OUTPUT_STEPS)  # the output step verification reads its cost on
    for row in t.itertuples():
        run = simulate(res.scheme, pr.plant(row.J), qr=row.qr, horizon=pr.verify_horizon, dt_out=dt)
        keep = run.t <= pr.horizon + 1e-12
        tt, e, tau = run.t[keep], run.q[keep] - row.qr, run.tau[keep]
        effort = pr.effort * _trapz((tau / pr.tau_max) ** 2, tt)
        itae = _trapz(tt * np.abs(e), tt) / abs(row.qr) + effort
        ise = _trapz(e**2, tt) / row.qr**2 + effort
        assert row.cost == pytest.approx(itae, rel=1e-9)
        assert not row.cost == pytest.approx(ise, rel=0.1)
    assert pr.cost == "itae" and res.passed, res.reason
    assert (t.cost_gap.dropna() <= pr.spec.gap_tol).all()  # the NLP's (smoothed) ITAE against the exact one


# ------------------------------------------------------------------ 5. --r
def _stuck_edge(sch: Mallon, side) -> float:
    """The largest measured error at which Mallon's axis stays at rest with its observer
    settled (hand derivation): ``vhat = n1 e / (bhat + n2 + Jhat L)`` and the torque
    ``(bhat + Jhat L) vhat + r g(vhat)`` must stay below ``Fs``."""
    g = lambda v: side.Fc + (side.Fs - side.Fc) * math.exp(-((v / side.vs) ** side.beta))  # noqa: E731
    a = sch.bhat + sch.Jhat * sch.L
    vb = brentq(lambda v: a * v + sch.r * g(v) - side.Fs, 0.0, side.Fs / a)
    return vb * (sch.bhat + sch.n2 + sch.Jhat * sch.L) / sch.n1


@pytest.mark.parametrize("r", [0.7, 1.3])
def test_r_is_tuned_for_and_over_or_under_compensation_shows_in_verification(r):
    """Mallon tuned with compensation scale ``r``: the design carries it (scheme, GAINS.json),
    and its verification differs from the same gains at r = 1 (which come to rest on the
    target, to 1e-9 rad) in the direction the statics say. Under-compensated (r < 1), every
    move ends at rest short of the target, inside the stuck band computed by hand; over-
    compensated (r > 1), the torque at rest next to the target exceeds Fs (``r Fs``), so
    the axis hunts: its velocity still reverses in the last seconds, by a count taken here."""
    # over-compensated, the hunting's period is about 4 to 5 s: 20 s show several cycles
    pr = TuneProblem("mallon", TABLE1, J_SET, r=r, directions=(1.0,), spec=Spec(settle=1.0),
                     verify_horizon=10.0 if r < 1 else 20.0, **SMALL).resolve()
    sol = RobustNLP(pr, METHOD).solve()
    design = pr.make_scheme(sol.gains)
    assert design.r == r and design.to_dict()["r"] == r and pr.to_dict()["r"] == r
    ver = verify(pr, sol.gains, dense=False)
    exact = verify(pr.with_(r=1.0), sol.gains, dense=False)
    assert (exact.table.final_error.abs() < 1e-9).all() and exact.table.at_rest.all()
    for row, run in zip(ver.table.itertuples(), ver.results):
        if r < 1:
            edge = _stuck_edge(design, TABLE1.positive)
            assert run.v[-1] == 0.0 and row.at_rest
            assert 1e-3 < -row.final_error <= edge * (1 + 1e-6), (row.final_error, edge)
        else:
            # the hunting's period, from the reversal times after the settling spec: a cycle
            # reverses twice; a window longer than one period holds at least two reversals
            # whatever its phase (a window of exactly one period, the earlier 4 s, could hold
            # one or two by the last digits of the gains)
            moving = (run.t >= 1.0) & (run.v != 0)
            t_m, s_m = run.t[moving], np.sign(run.v[moving])
            rev = t_m[1:][s_m[1:] != s_m[:-1]]
            period = float(np.median(rev[2:] - rev[:-2]))
            half = 0.5 * pr.verify_horizon  # the last half of the run
            assert len(rev) >= 3 and period < half, (rev, period)
            late = run.t >= run.t[-1] - half
            s = np.sign(run.v[late])
            s = s[s != 0]
            reversals = int(np.sum(s[1:] != s[:-1]))
            assert reversals >= 2 and np.ptp(run.q[late]) > row.window, (reversals, np.ptp(run.q[late]), period)
            assert row.limit_cycle and "hunting" in row.reason
    if r < 1:
        assert (ver.table.final_error.abs() > 1e6 * exact.table.final_error.abs()).all()


# ------------------------------------------------------------------ 6. --overshoot
def test_overshoot_spec_fails_the_rows_above_it_and_passes_the_rows_below(tmp_path, capsys):
    """``tune --overshoot 0.5``: the tuned design overshoots by about 1 % on the light
    inertias and less on the heavy ones. Every verified row whose overshoot, measured here
    from a fresh simulation, is above 0.5 % fails with the overshoot reason; the others pass;
    exit 3. With ``--overshoot 5`` (above all of them) the same task passes."""
    rc, doc, tab, err = _cli(tmp_path, capsys, "--overshoot", "0.5", "--direction", "+", "--no-search")
    assert rc == 3 and "overshoot" in err
    assert doc["task"]["spec"]["overshoot"] == 0.5
    sch = Indri(**doc["gains"], Jhat=doc["Jhat"])
    measured = []
    for row in tab.itertuples():
        run = simulate(sch, Plant(row.J, TABLE1), qr=row.qr, horizon=3.0, dt_out=1e-3)
        ov = max(float(np.max(np.sign(row.qr) * (run.q - row.qr))), 0.0) / abs(row.qr) * 100
        assert row.overshoot == pytest.approx(ov, rel=1e-6, abs=1e-9)
        assert row.passed == (ov <= 0.5), (row.J, ov, row.reason)
        if ov > 0.5:
            assert f"overshoot {ov:.3g} % > 0.5 %" in row.reason
        measured.append(ov)
    assert max(measured) > 0.5 > min(measured)  # both kinds of row are in the table
    # the answer names the overshoot that holds (above every measured one); given back, it passes
    advice = re.search(r"rerun with --overshoot ([0-9.e+-]+)\)", err)
    assert advice and max(measured) < float(advice.group(1)) <= 1.1 * max(measured), err
    rc, doc, tab, err = _cli(tmp_path, capsys, "--overshoot", advice.group(1), "--direction", "+", "--no-search")
    assert rc == 0 and doc["passed"] and tab.passed.all(), err


# ------------------------------------------------------------------ 7. --chatter
def _reversal_rate(run, window: float) -> float:
    """Torque sign reversals per second from the time the run is in its window for good
    (a count on the samples; a torque within 1e-6 of its peak has no sign)."""
    e = np.abs(run.q - run.qr)
    out = np.flatnonzero(e > window)
    k = 0 if out.size == 0 else out[-1] + 1
    tau = run.tau[k:]
    s = np.sign(tau[np.abs(tau) > 1e-6 * np.abs(run.tau).max()])
    return float(np.sum(s[1:] != s[:-1])) / (run.t[-1] - run.t[k])


def test_chatter_spec_fails_above_the_counted_chatter_and_passes_below_it(capsys):
    """Mallon's exact compensation on a 1 kHz, 16-bit drive creeps a count at a time at the
    target and its torque flips sign tens of times a second. The rate counted here from the
    sampled run decides: ``Spec.chatter`` at half of it fails with the chatter reason, at
    twice it passes; the continuous loop is not judged by it (the spec is the sampled
    loop's). The CLI refuses ``--chatter`` without a sample time."""
    drive = Sampling(1e-3, counts=65536)
    gains = dict(n1=2.3445, n2=0.30565, L=585.11)

    def check(limit):
        pr = TuneProblem("mallon", TABLE1, [0.026], Jhat=0.026, bhat=0.0809, moves=[1.0], directions=(1.0,),
                         spec=Spec(settle=1.0, chatter=limit), sampling=drive, verify_horizon=3.0)
        return verify(pr, gains, dense=False, sampling=drive), verify(pr, gains, dense=False)

    free, _ = check(None)
    row, run = free.table.iloc[0], free.results[0]
    rate = _reversal_rate(run, row.window)
    assert rate > 10 and row.chatter == pytest.approx(rate, rel=1e-9) and free.passed
    low, cont = check(rate / 2)
    assert not low.passed and "torque chatters after settling" in low.table.reason[0]
    assert f"> {rate / 2:g}" in low.table.reason[0]
    cont_rate = _reversal_rate(cont.results[0], cont.table.window[0])
    assert cont_rate > 0
    high, _ = check(2 * rate)
    assert high.passed, high.failures
    _, cont = check(0.5 * cont_rate)  # below the continuous loop's own count: not judged there
    assert cont.passed, cont.failures
    assert main([*CLI_BASE, "--chatter", "5"]) == 2
    assert "--chatter is checked in the sampled loop" in capsys.readouterr().err


# ------------------------------------------------------------------ 8. --no-search
def test_no_search_runs_no_search_and_the_search_points_lie_between_the_grid_inertias(tmp_path, capsys):
    res = tune("indri", TABLE1, J_SET, settle=0.5, verify_horizon=3.0, directions=(1.0,), **SMALL, method=METHOD,
               **dict(QUICK, dense=True, search=True))
    assert res.passed, res.reason
    grid = np.sort(res.verification.table.J.unique())
    assert grid.size == 8 and res.search and res.seconds["search"] > 0
    for s in res.search:
        assert (s.table.grid == "search").all() and len(s.table) > 0
        for J in s.table.J:
            assert grid[0] < J < grid[-1]
            assert np.min(np.abs(grid / J - 1)) > 1e-6  # strictly between two grid points
    off = tune("indri", TABLE1, J_SET, settle=0.5, verify_horizon=3.0, directions=(1.0,), **SMALL, method=METHOD,
               **dict(QUICK, dense=True, search=False))
    assert off.search == [] and off.seconds["search"] == 0.0 and off.to_dict()["search"] == []
    assert set(off.to_pandas().grid) == {"tuning", "dense"}
    rc, doc, _, err = _cli(tmp_path, capsys, "--no-search", "--direction", "+")
    assert rc == 0 and doc["search"] == [] and doc["seconds"]["search"] == 0.0, err
    rc, doc, _, err = _cli(tmp_path, capsys, "--direction", "+")
    assert rc == 0 and doc["search"] and doc["seconds"]["search"] > 0, err
    assert all(grid[0] < s["worst_at"] < grid[-1] and s["points"] > 0 for s in doc["search"])


# ------------------------------------------------------------------ 9. --drive-rate
def test_drive_rate_sets_the_default_bounds_by_the_documented_formula(tmp_path, capsys):
    """default_bounds' docstring: the observer pole below fs rad/s, ``sqrt(Kp) <= 0.2 fs``,
    ``Kv <= 0.4 fs`` (Indri), ``n1 <= Jhat (0.2 fs)^2``, ``n2 <= 0.4 fs Jhat`` (Mallon);
    lower bounds three decades lower (Kp, n1: six). Evaluated by hand at fs = 45 Hz (Indri:
    Kp <= 81, Kv <= 18, mu <= 45) and 2 kHz (Mallon, Jhat 0.026: n1 <= 0.026 x 400^2 =
    4160, n2 <= 20.8, L <= 2000); the NLP's box is that one, and a design tuned at 45 Hz
    through the CLI lies in it, with a gain on its hand bound."""
    pr = TuneProblem("indri", TABLE1, J_SET, drive_rate=45.0, **SMALL).resolve()
    hand = {"Kp": (81e-6, 81.0), "Kv": (18e-3, 18.0), "mu": (45e-3, 45.0)}
    for k, (lo, hi) in hand.items():
        assert pr.bounds[k] == pytest.approx((lo, hi), rel=1e-12), k
    nlp = RobustNLP(pr, METHOD)
    for i, k in enumerate(nlp.names):
        assert math.exp(nlp._ubw[i]) == pytest.approx(hand[k][1], rel=1e-12)
    m = default_bounds("mallon", 0.026, 2000.0)
    assert m["n1"] == pytest.approx((4160e-6, 4160.0)) and m["n2"] == pytest.approx((20.8e-3, 20.8))
    assert m["L"] == pytest.approx((2.0, 2000.0))
    # Mallon's observer rule needs L >= 1.2 x (max|g'| - bhat)/Jhat = 1.2 x (0.1819/0.0667 - 0.08065)/0.026
    # = 122.1 1/s, so a drive below 122 Hz cannot realise it
    need = 1.2 * ((0.5738 - 0.3919) / 0.0667 - 0.5 * (0.0820 + 0.0793)) / 0.026
    with pytest.raises(Exception, match="raise --drive-rate"):
        TuneProblem("mallon", TABLE1, J_SET, drive_rate=0.99 * need)
    TuneProblem("mallon", TABLE1, J_SET, drive_rate=1.01 * need)
    rc, doc, _, err = _cli(tmp_path, capsys, "--drive-rate", "45", "--settle", "1.2", "--direction", "+",
                           "--no-search")
    assert doc["task"]["drive_rate"] == 45.0, err
    assert set(doc["task"]["bounds"]) == set(hand)
    for k, v in doc["task"]["bounds"].items():
        assert tuple(v) == pytest.approx(hand[k], rel=1e-12), k
    g = doc["gains"]
    assert all(hand[k][0] * (1 - 1e-9) <= g[k] <= hand[k][1] * (1 + 1e-6) for k in g), g
    assert any(g[k] == pytest.approx(hand[k][1], rel=1e-5) for k in g), g  # the rate limits the design


# ------------------------------------------------------------------ 10. --verify-horizon
def test_verify_horizon_is_how_long_verification_simulates():
    """A creep: Indri's PD critically damped at w = 0.8 rad/s on a plant without friction
    (the observer sees no disturbance: ``e(t) = -(1 + w t) exp(-w t)``) enters its 2 %
    window for good at ``w t_s = 5.834``, ``(1 + x) exp(-x) = 0.02``: t_s = 7.29 s. Verified
    over 5 s it is not settled ("not in its window for good within 5 s"); over 15 s it
    settles at t_s (too late for the 4 s spec). Every verified run ends at the horizon, also
    one at rest before it (Table 1, kept only up to its rest and its last point)."""
    w = 0.8
    x = brentq(lambda x: (1 + x) * math.exp(-x) - 0.02, 1.0, 20.0)
    gains = {"Kp": w * w, "Kv": 2 * w, "mu": 20.0}
    plant = Friction.symmetric(0.0, 0.0, 1.0, 1.0, 0.0)
    judged = {}
    for vh in (5.0, 15.0):
        pr = TuneProblem("indri", plant, [0.026], Jhat=0.026, moves=[1.0], directions=(1.0,), tau_max=10.0,
                         horizon=5.0, spec=Spec(settle=4.0), verify_horizon=vh)
        assert pr.resolve().verify_horizon == vh
        v = verify(pr, gains, dense=False)
        assert v.results[0].t[-1] == pytest.approx(vh, abs=1e-12)
        judged[vh] = v.table.iloc[0]
    assert np.isnan(judged[5.0].settling_time) and "window for good within 5 s" in judged[5.0].reason
    assert judged[15.0].settling_time == pytest.approx(x / w, abs=2e-3) and 5.0 < judged[15.0].settling_time
    assert judged[15.0].reason.startswith("settles in 7.29 s > 4 s")
    pr = TuneProblem("indri", TABLE1, J_SET, verify_horizon=7.0, **SMALL)
    v = verify(pr, {"Kp": 900.0, "Kv": 60.0, "mu": 50.0}, dense=False)
    for row, run in zip(v.table.itertuples(), v.results):
        assert row.rest_from < 7.0 and run.t[-1] == pytest.approx(7.0, abs=1e-12)


# ------------------------------------------------------------------ 11. --effort
def test_a_larger_effort_weight_gives_a_softer_design():
    """On a plant without Coulomb friction (so the torque at rest is 0 and the effort is
    the motion's), the design tuned with effort weight 1 against 1e-3: smaller PD gains and,
    measured here on fresh exact simulations, a smaller ``int (tau/tau_max)^2 dt`` over the
    tuning horizon and a smaller peak torque in every scenario."""
    designs = {}
    for eff in (1e-3, 1.0):
        pr = TuneProblem("indri", VISCOUS, J_SET, effort=eff, tau_max=3.0, spec=Spec(settle=0.5), **SMALL).resolve()
        sol = RobustNLP(pr, METHOD).solve()
        assert sol.success and sol.met_band
        E, peak = [], []
        for J in pr.inertias:
            for qr in pr.directions:
                run = simulate(pr.make_scheme(sol.gains), pr.plant(J), qr=qr, horizon=pr.horizon, dt_out=1e-3)
                E.append(_trapz((run.tau / pr.tau_max) ** 2, run.t))
                peak.append(float(np.abs(run.tau).max()))
        designs[eff] = (sol.gains, np.array(E), np.array(peak))
    (g0, E0, p0), (g1, E1, p1) = designs[1e-3], designs[1.0]
    assert g1["Kp"] < 0.9 * g0["Kp"] and g1["Kv"] < g0["Kv"]
    assert np.all(E1 < 0.9 * E0), (E0, E1)
    assert np.all(p1 < p0), (p0, p1)
