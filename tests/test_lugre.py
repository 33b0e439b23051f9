"""LuGre presliding: its steady state is the Stribeck curve, its presliding stiffness is
sigma0, the batch simulator's LuGre runs agree with a stiff (Radau) integration of the same
equations, and the set-valued law is its limit."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from frictune.cli import main
from frictune.errors import InputError
from frictune.model.friction import Friction, stribeck_curve
from frictune.model.lugre import Presliding
from frictune.model.sampling import Sampling
from frictune.model.schemes import Indri, Plant
from frictune.simulation.batch import simulate_batch
from frictune.tune import Spec, TuneProblem, verify
from frictune.tune.verify import variant_step

TABLE1 = Friction.preset("table1")
COUNT = 2 * math.pi / 65536


@pytest.mark.parametrize("v", [1e-3, 0.01, 0.1, 1.0, 10.0, -1e-3, -0.1, -10.0])
def test_the_steady_state_friction_is_the_stribeck_curve(v):
    pre = Presliding(10 * COUNT)
    side = TABLE1.positive if v > 0 else TABLE1.negative
    s0 = pre.sigma0(TABLE1)
    z = pre.bristle_step(0.0, v, float(side.curve(abs(v))), s0, 1e3)  # long enough to settle at this speed
    assert s0 * z + side.B * v == pytest.approx(float(TABLE1.sliding(v)), rel=1e-12)


def test_the_presliding_stiffness_is_sigma0_for_a_small_reversal():
    """Out and back by a thousandth of the presliding displacement: F = sigma0 x on the way
    (to 0.2 %) and the bristles return (the reversal is elastic)."""
    pre = Presliding(10 * COUNT)
    s0 = pre.sigma0(TABLE1)
    x, n, T = 1e-3 * pre.displacement, 1000, 1.0
    z, dt = 0.0, T / n
    for k in range(2 * n):
        v = x / T if k < n else -x / T
        side = TABLE1.positive if v > 0 else TABLE1.negative
        z = pre.bristle_step(z, v, float(side.curve(abs(v))), s0, dt)
        if k == n - 1:
            assert s0 * z / x == pytest.approx(s0, rel=2e-3)
    assert abs(z) < 2e-3 * x
    assert s0 == pytest.approx(max(TABLE1.positive.Fs, TABLE1.negative.Fs) / (10 * COUNT))


def _radau(sch, pre, J, qr, t):
    """The closed loop with LuGre friction, Radau at 1e-9 (the bristles are stiff at speed)."""
    s0, s1, f = pre.sigma0(TABLE1), float(pre.sigma1(TABLE1, J)), TABLE1

    def rhs(_, x):
        q, v, z, c = x[0], x[1], x[2], tuple(x[3:])
        side = f.positive if v >= 0 else f.negative
        g = float(stribeck_curve(abs(v), side.Fs, side.Fc, side.vs, side.beta))
        zd = v - s0 * abs(v) * z / g
        tau = float(sch.torque(q, v, c, qr))
        F = s0 * z + s1 * zd + side.B * v
        return np.r_[v, (tau - F - f.offset) / J, zd, [float(d) for d in sch.controller_rhs(q, v, c, qr, excess=0.0)]]

    x0 = np.r_[0.0, 0.0, 0.0, [float(c) for c in sch.initial_state(0.0, 0.0, qr)]]
    sol = solve_ivp(rhs, (0, t[-1]), x0, method="Radau", rtol=1e-9, atol=1e-13, t_eval=t)
    assert sol.status == 0
    return sol.y


def test_batch_lugre_runs_agree_with_a_stiff_integration():
    """Stick (presliding before breakaway), slip and reversals (an underdamped design's
    overshoot): the batch simulator converges to Radau's solution at first order."""
    J, pre = 0.026, Presliding(10 * COUNT)
    sch = Indri(4900.0, 30.0, 70.0, Jhat=0.026).for_plant(Plant(J, TABLE1))
    t = np.linspace(0.0, 1.0, 1001)
    for qr, reversals in ((0.01, 2), (-0.001, 0)):
        ref = _radau(sch, pre, J, qr, t)
        moving = np.sign(ref[1][np.abs(ref[1]) > 1e-9])
        assert int(np.sum(np.diff(moving) != 0)) == reversals
        err = {}
        for dt in (1e-4, 5e-5):
            q = simulate_batch(sch, Plant(J, TABLE1), qr=qr, horizon=1.0, dt=dt, presliding=pre, dt_out=1e-3).q[0]
            err[dt] = np.max(np.abs(q - ref[0])) / abs(qr)
        assert err[1e-4] < 5e-3 and 1.6 < err[1e-4] / err[5e-5] < 2.4, err


def test_the_set_valued_law_is_the_limit():
    """Presliding of a hundredth of a count: the moves of the set-valued law (settling time
    and final error within a count)."""
    sch = Indri(900.0, 60.0, 50.0, Jhat=0.026, tau_max=2.869)
    plant, qr = Plant(0.026, TABLE1), np.array([1.0, -0.01])
    pre = Presliding(0.01 * COUNT)
    dt = variant_step(None, None, pre, plant)
    lugre = simulate_batch(sch, plant, qr=qr, horizon=1.0, dt=dt, presliding=pre, dt_out=1e-3).metrics()
    law = simulate_batch(sch, plant, qr=qr, horizon=1.0, dt=dt, dt_out=1e-3).metrics()
    assert np.allclose(lugre.settling_time, law.settling_time, rtol=0.02)
    assert np.all(np.abs(lugre.final_error - law.final_error) < COUNT)


def test_bad_presliding_is_refused():
    for text, word in (("0counts", "--presliding"), ("-1e-4", "--presliding"), ("10parsecs", "--presliding")):
        with pytest.raises(InputError, match=word):
            Presliding.parse(text, COUNT)
    with pytest.raises(InputError, match="needs the encoder"):
        Presliding.parse("10counts", 0.0)


def test_verification_runs_every_move_with_presliding():
    drive = Sampling(Ts=1e-3, counts=65536)
    pr = TuneProblem("indri", TABLE1, [0.013, 0.052], Jhat=0.026, moves=[0.01, 1.0], sampling=drive,
                     presliding=Presliding(10 * COUNT), spec=Spec(settle=1.2))
    v = verify(pr, {"Kp": 4900.0, "Kv": 140.0, "mu": 70.0}, dense=False, sampling=drive)
    assert {"variant_settling", "variant_passed"} <= set(v.table)
    assert v.variant == "with LuGre presliding of 0.000959 rad (10 counts)"
    assert v.table.variant_settling.notna().all() and v.table.variant_settling.max() < 1.2
    assert "with LuGre presliding of 0.000959 rad (10 counts) (batch simulator): 0 failed" in v.summary()


def test_simulate_takes_presliding(capsys):
    assert main(["simulate", "--scheme", "indri", "--gains", "Kp=4900,Kv=140,mu=70", "--jhat", "0.026",
                 "--inertia", "0.013", "--step", "0.001", "--horizon", "1", "--sample-time", "0.001",
                 "--encoder-counts", "65536", "--presliding", "10counts"]) == 0
    out = capsys.readouterr().out
    # the bristles never let the motor stop exactly: in the window, still moving (no "at rest")
    assert "LuGre presliding 0.000959 rad (10 counts)" in out and "(exact;" in out
    assert "finding: in its 0.000192 rad (2 counts) window from" in out and "still moving" in out


def test_the_robustness_card_gives_the_moves_under_presliding_of_1_10_100_counts():
    """The card's levels: the fast design passes every level; the old demo design (its small
    moves stall on the rigid axis too) fails some."""
    from frictune.tune.verify import presliding_verdicts

    drive = Sampling(Ts=1e-3, counts=65536)
    pr = TuneProblem("indri", TABLE1, [0.013, 0.052], Jhat=0.026, moves=[0.001, 1.0], sampling=drive,
                     verify_horizon=5.0).resolve()
    fast = presliding_verdicts(pr, {"Kp": 4900.0, "Kv": 140.0, "mu": 70.0}, drive)
    slow = presliding_verdicts(pr, {"Kp": 74.5, "Kv": 14.3, "mu": 52.2}, drive, counts=(1, 100))
    assert [p["counts"] for p in fast] == [1, 10, 100]
    assert [p["displacement"] for p in fast] == pytest.approx([COUNT, 10 * COUNT, 100 * COUNT])
    assert all(p["failed"] == 0 and p["scenarios"] == 8 and p["slowest"] < 0.5 for p in fast)
    assert all(p["failed"] > 0 for p in slow)
    # the card names why they fail, counted by kind: the small moves stall on the integral ramp
    assert all(p["why"].startswith(f"{p['failed']} ") or ", " in p["why"] for p in slow)
    assert sum(int(part.split(" ")[0]) for part in slow[0]["why"].split(", ")) == slow[0]["failed"]
    assert presliding_verdicts(pr, {"Kp": 4900.0, "Kv": 140.0, "mu": 70.0}, None) == []  # no encoder: no counts


def test_the_spec_that_holds_on_presliding_contains_the_hunting_and_is_checked():
    """Mallon's switching compensation hunts on LuGre bristles (passing on the rigid axis):
    the frontier's window holds the cycle's swing measured in an independent run, the
    variant's verdict passes with that window and chatter and fails with half the window,
    and moves inside the hunting are left out."""
    from dataclasses import replace

    from frictune.tune.strategies.frontier import variant_spec_that_holds
    from frictune.tune.verify import variant_check, verification_grid

    drive = Sampling(Ts=1e-3, counts=65536)
    gains = {"n1": 219.8, "n2": 10.25, "L": 163.9}
    pr = TuneProblem("mallon", TABLE1, [0.013, 0.052], Jhat=0.026, moves=[0.001, 0.01, 1.0], sampling=drive,
                     presliding=Presliding(10 * COUNT), spec=Spec(settle=1.0, chatter=2.0), verify_horizon=5.0).resolve()
    h = variant_spec_that_holds(pr, gains, [None, drive])
    assert h is not None and h["variant"] and h["moves"] == [0.01, 1.0]  # 1 mrad lies inside the hunting
    sch = pr.make_scheme(gains)
    one = simulate_batch(sch, pr.plant(np.array([0.013])), qr=np.array([0.01]), horizon=5.0, dt=5e-4, sampling=drive,
                         presliding=pr.presliding, dt_out=1e-3)
    e = one.q[0, one.t >= 3.75] - 0.01
    assert e.max() - e.min() > 2 * COUNT  # it does hunt, by more than the default 2-count window
    assert h["in_position"] >= e.max() - e.min() and h["in_position"] >= np.abs(e).max()
    held = replace(pr, moves=h["moves"], spec=replace(pr.spec, in_position=h["in_position"], chatter=h["chatter"]))
    tight = replace(held, spec=replace(held.spec, in_position=0.5 * h["in_position"]))
    for s in (None, drive):
        assert (variant_check(held, sch, verification_grid(held), s).reason == "").all()
        assert (variant_check(tight, sch, verification_grid(tight), s).reason != "").any()
