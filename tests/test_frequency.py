"""The sensitivity peak and margins of the linearised loop (frictune.model.frequency)
against loops built independently: the continuous controllers from their transfer
functions derived by hand (Indri's PID of docs/design.md, Mallon's observer), the sampled
ones as a state space probed from SampledController (what the drive runs) with
python-control's own zero-order hold of the axis; and the NLP's constraint on symbols."""

import casadi as ca
import control
import numpy as np
import pytest

from frictune.model.frequency import (controller_coefficients, margins, peak_sensitivity, sensitivity,
                                      sensitivity_constraints)
from frictune.model.friction import Friction
from frictune.model.sampling import SampledController, Sampling
from frictune.model.schemes import Indri, Mallon, Plant

F = Friction.preset("table1")
B = 0.5 * (F.positive.B + F.negative.B)
DESIGNS = [Indri(4900.0, 140.0, 70.0, Jhat=0.026), Indri(74.514, 14.28, 52.168, Jhat=0.026),
           Mallon(2.347, 0.31471, 584.74, Jhat=0.026, bhat=0.08073), Mallon(20.0, 1.0, 600.0, Jhat=0.026, bhat=0.0806)]
IDS = ["indri-fast", "indri-demo", "mallon-demo", "mallon-fast"]


def _continuous_controller(sch):
    """tau = -K(s) q, derived by hand: Indri's PID Jhat [(Kv + mu) s^2 + (Kp + Kv mu) s +
    Kp mu] / s; Mallon's observer (s + b/J + L) vhat = uc/J + L s q with uc = -n1 q - n2
    vhat, tau = uc (the compensation is not linear)."""
    s = control.tf("s")
    if isinstance(sch, Indri):
        Kp, Kv, mu, Jh = sch.Kp, sch.Kv, sch.mu, sch.Jhat
        return Jh * ((Kv + mu) * s**2 + (Kp + Kv * mu) * s + Kp * mu) / s
    n1, n2, L, Jh, bh = sch.n1, sch.n2, sch.L, sch.Jhat, sch.bhat
    vhat = (L * s - n1 / Jh) / (s + bh / Jh + L + n2 / Jh)  # vhat / q
    return n1 + n2 * vhat


def _sampled_loop(sch, J, smp):
    """L(z) = K(z) P(z): the controller as a state space probed from SampledController (no
    quantisation, target 0: linear), the axis 1/(J s^2 + B s) through python-control's ZOH."""
    lin = sch.linear_part()
    names = ["c", "q_prev"] + ["v_f"] * (smp.velocity_filter is not None) + [f"p{i}" for i in range(smp.delay)]
    n = len(names)
    cols = np.vstack([np.zeros(n + 1), np.eye(n + 1)])  # probe 0 the origin, then each state, then the input
    ctrl = SampledController(lin, smp, 0.0, 0.0, n=n + 2)
    get = dict(zip(names + ["q"], cols.T))
    ctrl.c = (get["c"].copy(),)
    ctrl.q_prev = get["q_prev"].copy()
    ctrl.v_f = get["v_f"].copy() if "v_f" in get else np.zeros(n + 2)
    ctrl.pending = [get[f"p{i}"].copy() for i in range(smp.delay)]
    tau = np.asarray(ctrl.step(get["q"].copy()), float)
    nxt = [ctrl.c[0], ctrl.q_prev] + ([ctrl.v_f] if "v_f" in get else []) + list(ctrl.pending)
    Y = np.array([np.broadcast_to(np.asarray(y, float), (n + 2,)) for y in [tau] + nxt])
    M = Y[:, 1:] - Y[:, :1]  # columns: states, then the input q
    A, Bm, C, D = M[1:, :n], M[1:, n:], M[:1, :n], M[:1, n:]
    K = control.ss(A, Bm, C, D, smp.Ts)  # tau = K q
    P = control.c2d(control.tf([1.0], [J, B, 0.0]), smp.Ts, "zoh")
    return -K * P


def _peak(L, w, dt=None):
    x = 1j * w if dt is None else np.exp(1j * w * dt)
    S = 1.0 / (1.0 + L(x))
    return float(np.abs(S).max())


@pytest.mark.parametrize("sch", DESIGNS, ids=IDS)
@pytest.mark.parametrize("J", [0.013, 0.052])
def test_continuous_peak_against_the_hand_derived_controller(sch, J):
    plant = Plant(J, F)
    L = _continuous_controller(sch) * control.tf([1.0], [J, B, 0.0])
    w = np.geomspace(0.1, 1e5, 40001)
    ms, _ = peak_sensitivity(sch, plant)
    assert ms == pytest.approx(_peak(L, w), rel=1e-6)
    assert np.allclose(sensitivity(sch, plant, w[::100]), 1 / (1 + L(1j * w[::100])), rtol=1e-9)


@pytest.mark.parametrize("sch", DESIGNS, ids=IDS)
@pytest.mark.parametrize("smp", [Sampling(1e-3), Sampling(1e-3, delay=1), Sampling(1e-3, delay=2),
                                 Sampling(1e-3, velocity_filter=150.0)], ids=["d0", "d1", "d2", "filter"])
def test_sampled_peak_against_the_probed_state_space_and_python_controls_hold(sch, smp):
    J = 0.013
    L = _sampled_loop(sch, J, smp)
    w = np.geomspace(0.1, np.pi / smp.Ts * (1 - 1e-9), 40001)
    ms, _ = peak_sensitivity(sch, Plant(J, F), smp)
    stable = np.all(np.abs(control.feedback(L, 1).poles()) < 1)
    if not stable:
        assert ms == np.inf
    else:
        assert ms == pytest.approx(_peak(L, w, smp.Ts), rel=1e-5)


def test_margins_against_python_control_on_the_independent_loops():
    """Gain, phase and delay margins of the fast Indri design at 1 kHz (delays 0 and 1) and
    of the demo Mallon continuous: python-control's stability_margins of the independent
    loops (the crossings where |L| = 1 holds: for the delayed loop its polynomial root
    finder also reports one at 17 rad/s, where |L| is 94); one more sample of delay takes
    1 ms off the delay margin."""
    sch = DESIGNS[0]
    got = [margins(sch, Plant(0.013, F), Sampling(1e-3, delay=d)) for d in (0, 1)]
    for m, d in zip(got, (0, 1)):
        loop = _sampled_loop(sch, 0.013, Sampling(1e-3, delay=d))
        gm, pm, _, _, wgc, _ = control.stability_margins(loop, returnall=True)
        real = [p for p, w in zip(np.atleast_1d(pm), np.atleast_1d(wgc))
                if abs(abs(complex(np.squeeze(loop(np.exp(1j * w * 1e-3))))) - 1.0) < 1e-3]
        assert len(real) == 1
        assert m.gain_margin == pytest.approx(min(g for g in np.atleast_1d(gm) if g > 1), rel=1e-3)
        assert m.phase_margin == pytest.approx(real[0], rel=1e-3)
    assert got[0].delay_margin - got[1].delay_margin == pytest.approx(1e-3, rel=1e-3)
    assert 1.2 < got[0].ms < 1.6 and got[1].ms > 2.0  # the exact discrete loop (docs/design.md)
    mal = DESIGNS[2]
    m = margins(mal, Plant(0.026, F))
    gm, pm, _, _, wgc, _ = control.stability_margins(_continuous_controller(mal) * control.tf([1.0], [0.026, B, 0.0]))
    assert m.phase_margin == pytest.approx(pm, rel=1e-3) and m.crossover == pytest.approx(wgc, rel=1e-3)


@pytest.mark.parametrize("sch", DESIGNS[::2], ids=IDS[::2])
def test_the_nlp_constraint_on_symbols_is_the_numeric_sensitivity(sch):
    """1 - |S|^2/Ms^2 evaluated on CasADi symbols (the gains as symbols) equals it from the
    numeric sweep, continuous and sampled with a delay."""
    names = sch.gain_names
    x = ca.SX.sym("g", len(names))
    sym = type(sch)(*[x[i] for i in range(len(names))], **{k: getattr(sch, k) for k in ("Jhat",) +
                                                            (("bhat",) if isinstance(sch, Mallon) else ())})
    vals = [float(getattr(sch, k)) for k in names]
    w = np.geomspace(1.0, 3000.0, 9)
    for smp in (None, Sampling(1e-3, delay=1)):
        g = ca.Function("g", [x], [ca.vertcat(*sensitivity_constraints(sym, 0.013, B, smp, 2.0, w))])(vals)
        S = sensitivity(sch, Plant(0.013, F), w, smp)
        assert np.allclose(np.asarray(g).ravel(), 1 - np.abs(S) ** 2 / 4.0, rtol=1e-9, atol=1e-12)
    assert float(controller_coefficients(sym)["Cc"].is_zero() if isinstance(sch, Indri) else 1.0)
