"""Mallon's standstill band and the chatter figure (issue 17).

The band replaces ``sgn(vhat)`` by ``clip(vhat/w, -1, 1)`` in the compensation. Checked
here: the law itself (against the Stribeck sides written out in the test), its smooth and
symbolic forms, the derived stuck band against the exact simulator, the width rule
against the final-error spec, and the chatter metric's definition on signals whose count
is known. The demo's design with and without the band is in tests/test_demo.py.
"""

import math

import casadi as ca
import numpy as np
import pytest

from frictune.simulation.batch import simulate_batch
from frictune.errors import InputError
from frictune.simulation.metrics import step_metrics
from frictune.model.sampling import Sampling, linear_poles
from frictune.model.schemes import Indri, Mallon, load_gains, make_scheme, table1_plant
from frictune.simulation.simulate import simulate

PLANT = table1_plant()
F = PLANT.friction
#: the demo's tuned Mallon gains (1 kHz, 16-bit drive), rounded
GAINS = dict(n1=2.3445, n2=0.30565, L=585.11)
RES16 = 2 * math.pi / 65536


def _g(side, s):
    return side.Fc + (side.Fs - side.Fc) * np.exp(-((s / side.vs) ** side.beta))


def test_blend_is_r_g_clip():
    """torque = uc + r g_d(|vhat|) clip(vhat/w, -1, 1), the side by the sign of vhat; w = 0
    is the exact law (0 at vhat = 0); the blend is continuous through 0."""
    w = 0.05
    sch = Mallon(**GAINS, r=0.9, standstill=w).for_plant(PLANT)
    exact = Mallon(**GAINS, r=0.9).for_plant(PLANT)
    vh = np.concatenate([np.linspace(-0.3, 0.3, 601), [0.0, 1e-9, -1e-9]])
    q = np.full(vh.size, 0.2)
    c = (vh - sch.L * q,)
    uc = sch.n1 * (1.0 - q) - sch.n2 * vh
    g = np.where(vh > 0, _g(F.positive, np.abs(vh)), _g(F.negative, np.abs(vh)))
    np.testing.assert_allclose(sch.torque(q, 0.0, c, 1.0), uc + 0.9 * g * np.clip(vh / w, -1, 1), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(exact.torque(q, 0.0, c, 1.0), uc + 0.9 * g * np.sign(vh), rtol=1e-13, atol=1e-15)
    tiny = sch.torque(np.array([0.2, 0.2]), 0.0, (np.array([1e-12, -1e-12]) - sch.L * 0.2,), 1.0)
    assert np.ptp(tiny) < 1e-9  # no jump of 2 Fs at vhat = 0
    assert sch.switches is False and exact.switches is True
    # a batch may mix blended and exact scenarios
    mixed = Mallon(**GAINS, standstill=np.array([w, 0.0])).for_plant(PLANT)
    one = Mallon(**GAINS).for_plant(PLANT)
    c1 = 0.01 - sch.L * 0.2
    two = mixed.torque(np.array([0.2, 0.2]), 0.0, (np.array([c1, c1]),), 1.0)
    assert two[0] == float(one.with_standstill(w).torque(0.2, 0.0, (c1,), 1.0))
    assert two[1] == float(one.torque(0.2, 0.0, (c1,), 1.0))


def test_blend_on_symbols_and_smoothed():
    """Exact law on SX (the export's path) equals the numeric one; with eps the blend's ramp
    is tanh(|vhat|_eps / w): it tends to the exact blend's torque for |vhat| >> eps, w."""
    sch = Mallon(**GAINS, standstill=0.02).for_plant(PLANT)
    q, c = ca.SX.sym("q"), ca.SX.sym("c")
    f = ca.Function("t", [q, c], [sch.torque(q, 0.0, (c,), 1.0)])
    for vh in (-0.3, -0.01, 0.0, 0.005, 0.3):
        cc = vh - sch.L * 0.1
        assert float(f(0.1, cc)) == float(sch.torque(0.1, 0.0, (cc,), 1.0))
    smooth = sch.torque(np.array([0.1]), 0.0, (np.array([0.5 - sch.L * 0.1]),), 1.0, eps=1e-3)
    assert float(smooth[0]) == pytest.approx(float(sch.torque(0.1, 0.0, (0.5 - sch.L * 0.1,), 1.0)), rel=1e-9)
    e = ca.SX.sym("vh")
    assert ca.Function("s", [e], [sch.compensation_shape(e, 1e-3)])(0.0) == 0.0


def test_gains_file_and_cli_parameters_carry_the_band():
    sch = Mallon(**GAINS, standstill=1e-4).for_plant(PLANT)
    d = sch.to_dict()
    assert d["standstill"] == 1e-4 and load_gains(d)[0].standstill == 1e-4
    assert "standstill" not in Mallon(**GAINS).to_dict()  # 0 is the exact law, written as before
    assert make_scheme("mallon", GAINS, standstill=2e-4).standstill == 2e-4
    with pytest.raises(InputError, match="standstill"):
        Mallon(**GAINS, standstill=-1.0)
    with pytest.raises(InputError, match="no switching friction compensation"):
        Indri(76.0, 14.4, 52.0).with_standstill(1e-3)
    assert Indri(76.0, 14.4, 52.0).with_standstill("auto") == Indri(76.0, 14.4, 52.0)
    with pytest.raises(InputError, match="final-error"):
        sch.with_standstill("auto", final_error=1.5 * RES16, resolution=RES16)
    # the linear analysis (realisability, the NLP's pole bounds) ignores the blend
    assert np.allclose(np.sort_complex(linear_poles(sch, PLANT)), np.sort_complex(linear_poles(Mallon(**GAINS), PLANT)))


def test_width_rule_bounds_the_stuck_band():
    """The stuck band computed from the scheme's equations (settled observer, torque within
    the friction band) is the derived one: ``|e_m| < vhat_b (b + n2 + J L)/n1`` with
    ``(b + J L) vhat_b + r g(vhat_b) vhat_b / w = Fs`` per side, ``vhat_b < w``; so it is at
    most the half-width the rule was given. The auto width leaves one count of the
    final-error spec: band + resolution < spec."""
    from scipy.optimize import brentq

    base = Mallon(**GAINS).for_plant(PLANT)
    b, J, n1, n2, L = base.bhat, base.Jhat, base.n1, base.n2, base.L
    for half in (1e-4, 4.5e-4, 1e-2):
        sch = base.with_standstill(base.standstill_width(half))
        w = sch.standstill
        got = sch.stuck_band()
        for side, band in zip((F.negative, F.positive), got):
            vb = brentq(lambda x: (b + J * L) * x + _g(side, x) * x / w - side.Fs, 0.0, w, xtol=1e-300, rtol=1e-15)
            assert band == pytest.approx(vb * (b + n2 + J * L) / n1, rel=1e-9)
            assert band <= half
    auto = base.with_standstill("auto", final_error=1e-3, resolution=RES16)
    assert max(auto.stuck_band()) + RES16 < 1e-3
    # the exact law with the observer rule met: no stuck state off the target
    assert max(base.stuck_band()) < 1e-12


@pytest.mark.parametrize("inside", [True, False])
def test_stuck_band_against_the_exact_simulator(inside):
    """Started at rest with the error just inside the band the axis never moves (the
    continuous exact simulator holds v = 0); just outside it breaks away."""
    sch = Mallon(**GAINS).for_plant(PLANT).with_standstill(0.01)
    below, above = sch.stuck_band()
    for e in (above, -below):
        res = simulate(sch, PLANT, qr=e * (0.97 if inside else 1.03), horizon=0.3, dt_out=1e-3)
        assert np.all(res.v == 0.0) == inside, e


def test_blend_stops_the_standstill_chatter_of_the_sampled_loop():
    """The demo's gains on the 1 kHz, 16-bit drive: with the exact law the axis creeps a count
    at a time around a target between counts and the torque flips between about +-Fs
    (chatter tens per second); with the auto band it rests, the torque constant, inside
    the final-error spec. Both event-driven and batch simulators."""
    s = Sampling(1e-3, counts=65536)
    base = Mallon(**GAINS).for_plant(PLANT)
    auto = base.with_standstill("auto", final_error=1e-3, resolution=s.step)
    m0 = simulate(base, PLANT, qr=1.0, horizon=3.0, sampling=s).metrics(band=0.02)
    m1 = simulate(auto, PLANT, qr=1.0, horizon=3.0, sampling=s).metrics(band=0.02)
    assert m0.chatter > 10 and m0.torque_rms > 0.4 and not m0.at_rest
    assert m1.chatter == 0 and m1.at_rest and abs(m1.final_error) < 1e-3
    b = simulate_batch(Mallon(**GAINS, standstill=np.array([0.0, auto.standstill])), PLANT, qr=1.0, horizon=3.0,
                       dt=1e-4, sampling=s).metrics(band=0.02)
    assert b.chatter[0] > 10 and b.chatter[1] == 0 and abs(b.final_error[1]) < 1e-3


def test_chatter_metric_definition():
    """Sign reversals of the torque after settling, per second: from the time the axis is in
    position for good (|e| <= stuck_tol), else from the settling time; zeros (and values
    below 1e-6 max|tau|) carry the previous sign; NaN when the run never settles."""
    t = np.arange(0.0, 2.001, 0.01)
    # settles into the 2 % band at 0.45, still correcting (1 % off) until 0.8, in position after
    q = np.where(t < 0.45, t / 0.5, np.where(t < 0.8, 0.99, 1.0))
    tau = np.where(t < 0.8, 5.0 * np.cos(40 * t), 0.3)  # reversals before in position do not count
    after = t >= 1.0
    k = np.nonzero(after)[0]
    tau[k] = np.where((k // 10) % 2 == 0, 0.5, -0.5)  # a reversal every 0.1 s over [1, 2]
    tau[k[:-1:10] + 1] = 0.0  # exact zeros: no sign
    tau[k[:-1:10] + 2] = -1e-8 * np.sign(tau[k[:-1:10]])  # round-off around zero: no sign either
    m = step_metrics(t, q, np.zeros_like(t), tau, 1.0, 0.0, stuck_tol=1e-3)
    assert float(m["settling_time"][0]) == pytest.approx(0.45)
    assert m["chatter"][0] == pytest.approx(10 / (2.0 - 0.8))
    held = tau[(t >= 0.8 - 1e-12)][:-1]
    assert m["torque_rms"][0] == pytest.approx(np.sqrt(np.mean(held**2)), rel=1e-12)
    # a run that ends outside the in-position band: counted from the settling time
    short = step_metrics(t, np.minimum(q, 0.99), np.zeros_like(t), tau, 1.0, 0.0, stuck_tol=1e-3)
    signs = [np.sign(x) for x in tau[t >= 0.45 - 1e-12] if abs(x) > 1e-6 * 5.0]
    flips = sum(a * b < 0 for a, b in zip(signs, signs[1:]))
    assert flips > 10 and short["chatter"][0] == pytest.approx(flips / (2.0 - 0.45))
    never = step_metrics(t, 0.5 * q, np.zeros_like(t), tau, 1.0, 0.0)
    assert np.isnan(never["chatter"][0]) and np.isnan(never["torque_rms"][0])
