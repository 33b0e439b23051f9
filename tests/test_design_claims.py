"""The derived results of docs/design.md, checked against the schemes' own equations.

Each test writes the derived formula by hand and compares it with what the code computes
from ``Scheme.torque``, ``Scheme.controller_rhs`` and ``Plant.acceleration`` (the only
places the laws are written), at random states; the last one also runs the exact
simulator from a stuck equilibrium the analysis predicts.
"""

from dataclasses import dataclass

import numpy as np
import pytest

from frictune.model.friction import TABLE1_B_OBSERVER, TABLE1_J, Friction, StribeckSide
from frictune.model.sampling import linear_poles
from frictune.model.schemes import Indri, Mallon, Plant
from frictune.simulation.simulate import simulate

TABLE1 = Friction.preset("table1")
RNG = np.random.default_rng(16)
N = 200  # random states per check


def _sliding_states(n=N):
    q = RNG.uniform(-2, 2, n)
    v = RNG.uniform(0.01, 3, n) * RNG.choice([-1.0, 1.0], n)
    c = RNG.uniform(-50, 50, n)
    qr = RNG.uniform(-2, 2, n)
    return q, v, c, qr


def test_indri_observer_filters_the_disturbance():
    """dhat' = mu (q'' - u - dhat), and q'' - u is the friction and offset disturbance plus
    the inertia mismatch (Jhat/J - 1) u."""
    J, Jhat = 0.02, 0.026
    plant = Plant(J, Friction(TABLE1.positive, TABLE1.negative, 0.05))
    sch = Indri(900.0, 60.0, 50.0, Jhat=Jhat)
    q, v, xi, qr = _sliding_states()
    tau = sch.torque(q, v, (xi,), qr)
    u = tau / Jhat
    acc = plant.acceleration(v, tau)
    dxi = sch.controller_rhs(q, v, (xi,), qr)[0]
    dhat = xi + sch.mu * v
    np.testing.assert_allclose(dxi + sch.mu * acc, sch.mu * (acc - u - dhat), rtol=1e-12, atol=1e-9)
    disturbance = -(TABLE1.sliding(v) + 0.05) / J + (Jhat / J - 1) * u
    np.testing.assert_allclose(acc - u, disturbance, rtol=1e-12, atol=1e-9)


def test_indri_observer_integrates_the_error_while_stuck():
    """With v = 0 the observer state integrates the position error: xi' = mu Kp (q - qr)."""
    sch = Indri(900.0, 60.0, 50.0, Jhat=TABLE1_J)
    q, _, xi, qr = _sliding_states()
    dxi = sch.controller_rhs(q, 0.0, (xi,), qr)[0]
    np.testing.assert_allclose(dxi, sch.mu * sch.Kp * (q - qr), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("J", [0.013, 0.026, 0.2])
def test_indri_frozen_polynomial_is_the_linear_loop(J):
    """The derived cubic with rho = Jhat/J and d = B/J (viscous slope) has the poles of the
    loop linearised from the code's equations; at rho = 1, d = 0 it factors."""
    sch = Indri(900.0, 60.0, 50.0, Jhat=TABLE1_J)
    plant = Plant(J, TABLE1)
    B = 0.5 * (TABLE1.positive.B + TABLE1.negative.B)
    want = np.real(np.poly(linear_poles(sch, plant)))
    np.testing.assert_allclose(np.asarray(sch.frozen_polynomial(J, d=B / J), float), want, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(sch.frozen_polynomial(TABLE1_J), float),
                               np.polymul([1.0, 50.0], [1.0, 60.0, 900.0]), rtol=1e-15)


def _mallon(L=150.0, r=1.0, friction=TABLE1, J=TABLE1_J, b=TABLE1_B_OBSERVER):
    return Mallon(0.4, 0.02, L, r=r, Jhat=J, bhat=b, model_friction=friction)


def test_mallon_z_form_is_the_observer():
    """z = vhat - L q with the code's z' gives the paper's observer
    vhat' = -(b/J) vhat + uc/J + L (q' - vhat), uc = n1 (qr - q) - n2 vhat."""
    sch = _mallon()
    q, v, z, qr = _sliding_states()
    vhat = z + sch.L * q
    dvhat = sch.controller_rhs(q, v, (z,), qr)[0] + sch.L * v
    uc = sch.n1 * (qr - q) - sch.n2 * vhat
    paper = -(sch.bhat / sch.Jhat) * vhat + uc / sch.Jhat + sch.L * (v - vhat)
    np.testing.assert_allclose(dvhat, paper, rtol=1e-12, atol=1e-9)


def test_mallon_z_form_integrates_to_the_paper_observer():
    """Along a given motion q(t), the paper's observer integrated in its own variable
    (vhat' = -(b/J) vhat + uc/J + L (q' - vhat), vhat(0) = 0) and the code's z-form
    (its initial state, controller_rhs, then vhat(q, z)) give the same estimate, both by
    scipy at tight tolerances."""
    from scipy.integrate import solve_ivp

    sch, qr = _mallon(), 1.0
    q = lambda t: 0.4 + 0.3 * np.sin(5 * t) + 0.1 * t  # noqa: E731
    dq = lambda t: 1.5 * np.cos(5 * t) + 0.1  # noqa: E731

    def paper(t, x):
        uc = sch.n1 * (qr - q(t)) - sch.n2 * x[0]
        return [-(sch.bhat / sch.Jhat) * x[0] + uc / sch.Jhat + sch.L * (dq(t) - x[0])]

    def code(t, x):
        return [sch.controller_rhs(q(t), dq(t), (x[0],), qr)[0]]

    ts = np.linspace(0.0, 2.0, 201)
    tol = {"method": "DOP853", "rtol": 1e-12, "atol": 1e-12, "t_eval": ts}
    vhat = solve_ivp(paper, (0.0, 2.0), [0.0], **tol).y[0]
    z = solve_ivp(code, (0.0, 2.0), list(sch.initial_state(q(0.0), dq(0.0), qr)), **tol).y[0]
    assert np.ptp(vhat) > 1.0  # the estimate moves: the comparison is not of zeros
    np.testing.assert_allclose(sch.vhat(q(ts), (z,)), vhat, rtol=0, atol=1e-9 * np.ptp(vhat))


@pytest.mark.parametrize("r", [0.7, 1.0, 1.3])
def test_mallon_error_coordinates(r):
    """e = q' - vhat obeys e' = -(b/J + L) e + [r g(vhat) sgn(vhat) - g(|v|) sgn(v)]/J when
    plant and observer share J and the viscous b (the Coulomb + Stribeck part only: with the
    viscous term in the last bracket the equation is off by -(b/J) q')."""
    b, J = 0.08, 0.03
    side = lambda s: StribeckSide(s.Fs, s.Fc, s.vs, s.beta, b)  # noqa: E731
    fr = Friction(side(TABLE1.positive), side(TABLE1.negative))
    plant, sch = Plant(J, fr), _mallon(r=r, friction=fr, J=J, b=b)
    q, v, z, qr = _sliding_states()
    vhat = sch.vhat(q, (z,))
    vhat = np.where(np.abs(vhat) < 1e-3, 1e-3, vhat)  # away from the switch of sgn(vhat)
    z = vhat - sch.L * q
    e = v - vhat
    tau = sch.torque(q, v, (z,), qr)
    de = plant.acceleration(v, tau) - (sch.controller_rhs(q, v, (z,), qr)[0] + sch.L * v)
    coulomb = fr.coulomb_stribeck
    derived = -(b / J + sch.L) * e + (r * coulomb(vhat) - coulomb(v)) / J
    np.testing.assert_allclose(de, derived, rtol=1e-10, atol=1e-8)
    with_viscous = -(b / J + sch.L) * e + (r * coulomb(vhat) - fr.sliding(v)) / J
    np.testing.assert_allclose(with_viscous - de, -(b / J) * v, rtol=1e-10, atol=1e-8)


@dataclass(frozen=True)
class _MallonFrom(Mallon):
    """Mallon's controller started with a given observer state z0 (instead of vhat = 0)."""

    z0: float = 0.0

    def initial_state(self, q0, v0, qr):
        return (self.z0,)


def _stuck_torque(sch, vhat):
    """Applied torque of the derived stuck state: (b + J L) vhat + r g(vhat) sgn(vhat)."""
    return (sch.bhat + sch.Jhat * sch.L) * vhat + sch.r * TABLE1.coulomb_stribeck(vhat)


def test_mallon_stuck_equilibrium_exists_only_below_the_rule():
    """Below the observer rule (Table 1: L* = 101.8 1/s) a rest state with q != qr exists:
    the observer is stationary, the torque is inside the friction band, and the exact
    simulator started there stays exactly at rest. Above the rule no observer value gives
    a torque inside the band (either direction)."""
    qr = 1.0
    rule = _mallon().observer_gain_rule()
    assert rule == pytest.approx(101.78, abs=0.01)
    vh = np.geomspace(1e-6, 10.0, 20001)
    above = _mallon(L=1.01 * rule)
    assert np.all(_stuck_torque(above, vh) > TABLE1.positive.Fs)
    assert np.all(_stuck_torque(above, -vh) < -TABLE1.negative.Fs)

    below = _mallon(L=80.0)
    margin = TABLE1.positive.Fs - _stuck_torque(below, vh)
    assert margin.max() > 0
    vstar = float(vh[np.argmax(margin)])
    q_star = qr - (below.bhat + below.n2 + below.Jhat * below.L) * vstar / below.n1
    z_star = vstar - below.L * q_star
    sch = _MallonFrom(below.n1, below.n2, below.L, r=1.0, Jhat=below.Jhat, bhat=below.bhat,
                      model_friction=TABLE1, z0=z_star)
    assert sch.controller_rhs(q_star, 0.0, (z_star,), qr)[0] == pytest.approx(0.0, abs=1e-12)
    assert float(sch.torque(q_star, 0.0, (z_star,), qr)) == pytest.approx(_stuck_torque(below, vstar), rel=1e-12)
    res = simulate(sch, Plant(TABLE1_J, TABLE1), qr=qr, q0=q_star, horizon=5.0)
    assert res.events == [] and np.all(res.v == 0.0) and np.all(res.q == q_star)
    assert qr - q_star > 1e-4  # a real error, not round-off
