"""The drive's torque limit: the plant receives clip(tau, -tau_max, tau_max) and each observer
the clipped torque (anti-windup), in the exact simulator (continuous and sampled), the batch
simulator, the sampled controller and the tuning NLP.

The reference here is written apart from the product: a fixed-step loop with the clip and
the observers of docs/design.md stated in this file (Indri ``xi' = -mu xi - mu^2 v - mu
tau_a/Jhat``, Mallon ``z' = -(b/J + L)(z + L q) + (tau_a - ufc)/J``), the set-valued
friction by the implicit (Moreau) impulse, semi-implicit Euler; first order in ``dt``."""

import math

import numba
import numpy as np
import pytest

from frictune.model.friction import Friction
from frictune.model.sampling import SampledController, Sampling
from frictune.model.schemes import Indri, Mallon, Plant, saturate
from frictune.simulation.batch import simulate_batch
from frictune.simulation.simulate import simulate

F = Friction.preset("table1")
TMAX = 2.848
COUNT = 2 * math.pi / 65536
P_FRICTION = np.array([F.positive.Fs, F.positive.Fc, F.positive.vs, F.positive.B,
                       F.negative.Fs, F.negative.Fc, F.negative.vs, F.negative.B])


@numba.njit(cache=False)
def _reference(kind, g, J, qr, horizon, dt, tmax, anti_windup, Ts, res, out_dt):
    """Fixed-step closed loop: kind 0 Indri (g = Kp, Kv, mu, Jhat), 1 Mallon (g = n1, n2, L,
    Jhat, bhat), Table 1 friction (beta = 1), torque clipped at tmax; ``anti_windup`` False
    feeds the observer the command instead of the clipped torque. Ts > 0: the controller
    runs every Ts on the reading floor(q/res) res (res 0: exact), its state by forward
    Euler over Ts (exact for Indri's integrator). Returns q, v, tau on the output grid."""
    Fsp, Fcp, vsp, Bp, Fsn, Fcn, vsn, Bn = (P_FRICTION[0], P_FRICTION[1], P_FRICTION[2], P_FRICTION[3],
                                            P_FRICTION[4], P_FRICTION[5], P_FRICTION[6], P_FRICTION[7])
    n = int(round(horizon / dt))
    every_out = int(round(out_dt / dt))
    every_ctrl = int(round(Ts / dt)) if Ts > 0 else 1
    m = n // every_out + 1
    qs, vs, taus = np.empty(m), np.empty(m), np.empty(m)
    q = v = 0.0
    c = 0.0  # Indri xi (dhat(0) = 0), Mallon z = vhat - L q (vhat(0) = 0)
    q_prev = 0.0
    tau = 0.0
    j = 0
    for k in range(n + 1):
        if k % every_ctrl == 0:
            qm = q if res == 0.0 else math.floor(q / res) * res
            if Ts > 0:
                vm = (qm - q_prev) / Ts
                q_prev = qm
                h = Ts
            else:
                vm = v
                h = dt
            if kind == 0:
                Kp, Kv, mu, Jh = g[0], g[1], g[2], g[3]
                u = -Kp * (qm - qr) - Kv * vm - (c + mu * vm)
                cmd = Jh * u
                tau = min(max(cmd, -tmax), tmax)
                fed = tau if anti_windup else cmd
                dc = -mu * c - mu * mu * vm - mu * fed / Jh
            else:
                n1, n2, L, Jh, bh = g[0], g[1], g[2], g[3], g[4]
                vh = c + L * qm
                uc = n1 * (qr - qm) - n2 * vh
                if vh > 0:
                    ufc = Fcp + (Fsp - Fcp) * math.exp(-vh / vsp)
                elif vh < 0:
                    ufc = -(Fcn + (Fsn - Fcn) * math.exp(vh / vsn))
                else:
                    ufc = 0.0
                cmd = uc + ufc
                tau = min(max(cmd, -tmax), tmax)
                fed = (tau - ufc) if anti_windup else uc
                dc = -(bh / Jh + L) * (c + L * qm) + fed / Jh
            c = c + h * dc
        if k % every_out == 0:
            qs[j], vs[j], taus[j] = q, v, tau
            j += 1
        if k == n:
            break
        p = J * v + dt * tau
        gp = Fcp + (Fsp - Fcp) * math.exp(-max(v, 0.0) / vsp)
        gn = Fcn + (Fsn - Fcn) * math.exp(-max(-v, 0.0) / vsn)
        vp = (p - dt * gp) / (J + dt * Bp)
        vn = (p + dt * gn) / (J + dt * Bn)
        v = vp if vp > 0 else (vn if vn < 0 else 0.0)
        q = q + dt * v
    return qs, vs, taus


def _scheme(kind, g):
    if kind == 0:
        return Indri(*g[:3], Jhat=g[3], tau_max=TMAX)
    return Mallon(*g[:3], Jhat=g[3], bhat=g[4], model_friction=F, tau_max=TMAX)


# fast designs (the hand-picked ones): the 1 rad move spends most of its time at the limit
CASES = [(0, np.array([4900.0, 140.0, 70.0, 0.026])), (1, np.array([20.0, 1.0, 600.0, 0.026, 0.0806]))]


@pytest.mark.parametrize("kind,g", CASES, ids=["indri", "mallon"])
@pytest.mark.parametrize("J", [0.013, 0.052])
def test_exact_continuous_against_a_fine_fixed_step_reference_with_the_clip(kind, g, J):
    """A 1 rad move that starts at the limit and stays there 67-190 ms (the large inertia
    enters it again braking): the event-driven simulator (its limit events, the observer
    fed the clip) against the reference at dt 2e-6 and 1e-6 s: the reference converges to
    it at first order and the two agree to 3e-4 rad, the torque at the limit for the same
    time within 1 ms."""
    sch, plant = _scheme(kind, g), Plant(J, F)
    tol = {"rtol": 1e-11, "atol": 1e-13} if kind == 1 else {}
    ex = simulate(sch, plant, qr=1.0, horizon=1.0, dt_out=1e-3, **tol)
    assert abs(ex.tau[0]) == TMAX and any(k == "limit off" for _, k in ex.events)
    if J == 0.052:
        assert any(k == "limit-" for _, k in ex.events)  # braking at the limit
    errs = []
    for dt in (2e-6, 1e-6):
        q, v, tau = _reference(kind, g, J, 1.0, 1.0, dt, TMAX, True, 0.0, 0.0, 1e-3)
        errs.append(np.max(np.abs(q - ex.q)))
    assert errs[1] < 3e-4 and errs[1] < 0.7 * errs[0]  # converging at (about) first order
    at_limit = np.abs(ex.tau) >= TMAX * (1 - 1e-9)
    at_limit_ref = np.abs(tau) >= TMAX * (1 - 1e-9)
    assert at_limit.sum() >= 60 and abs(at_limit.sum() - at_limit_ref.sum()) <= 1
    assert np.max(np.abs(ex.tau)) <= TMAX * (1 + 1e-12)


@pytest.mark.parametrize("kind,g", CASES, ids=["indri", "mallon"])
def test_exact_sampled_against_the_reference_with_the_clip(kind, g):
    """The drive at 1 kHz, ideal encoder, the controller state by forward Euler (as the
    reference restates it): the sampled loop's held torque is exactly clipped and the same
    sequence as the reference's, the motion within the reference's first-order error."""
    sch, plant = _scheme(kind, g), Plant(0.052, F)
    smp = Sampling(1e-3, observer="euler")
    ex = simulate(sch, plant, qr=1.0, horizon=1.0, sampling=smp)
    q, v, tau = _reference(kind, g, 0.052, 1.0, 1.0, 1e-6, TMAX, True, 1e-3, 0.0, 1e-3)
    assert np.max(np.abs(ex.tau)) <= TMAX and (np.abs(ex.tau) == TMAX).sum() > 100  # over 0.1 s at the limit
    assert np.max(np.abs(q - ex.q)) < 1e-3
    assert np.mean(np.abs(tau[:-1] - ex.tau[:-1]) < 1e-3) > 0.95  # the held torques, sample by sample


def test_a_design_that_winds_up_without_the_applied_torque_and_not_with_it():
    """Indri's observer is an integrator: fed the unclipped command it integrates torque the
    plant never got and the 1 rad move at J = 0.026 runs off to over 3 rad (the reference
    without anti-windup: 9.4 rad); fed the clipped torque (frictune's law) it overshoots by
    8 %, as the reference with anti-windup does, and settles."""
    kind, g = CASES[0]
    q_wind, _, _ = _reference(kind, g, 0.026, 1.0, 3.0, 2e-6, TMAX, False, 0.0, 0.0, 1e-3)
    q_aw, _, _ = _reference(kind, g, 0.026, 1.0, 3.0, 2e-6, TMAX, True, 0.0, 0.0, 1e-3)
    ex = simulate(_scheme(kind, g), Plant(0.026, F), qr=1.0, horizon=3.0)
    assert q_wind.max() > 3.0
    assert ex.q.max() - 1.0 < 0.1 and q_aw.max() - 1.0 < 0.1
    assert ex.metrics(band=0.02, stuck_tol=0.02).settling_time < 0.3
    assert np.max(np.abs(ex.q - q_aw)) < 1e-3


def test_the_batch_simulator_and_the_controller_clip_and_feed_the_clip():
    """The batch simulator (first order) follows the exact one on a saturated move; the
    sampled controller returns the clipped torque and its state moves as the law with the
    clipped torque says."""
    sch = _scheme(*CASES[0])
    ex = simulate(sch, Plant(0.052, F), qr=1.0, horizon=1.0)
    b = simulate_batch(sch, Plant(0.052, F), qr=1.0, horizon=1.0, dt=1e-5)
    assert np.max(np.abs(b.tau)) <= TMAX and np.max(np.abs(b.q[0, ::100] - ex.q)) < 2e-3
    ctrl = SampledController(sch.for_plant(Plant(0.052, F)), Sampling(1e-3), 0.0, 1.0)
    tau = ctrl.sample(0.0)  # the first reading: error 1 rad, the command 0.026 x 4900 = 127 N m
    assert tau == TMAX and ctrl.c[0] == pytest.approx(1e-3 * (-70.0 * TMAX / 0.026), rel=1e-12)


def test_saturate_is_the_clip_and_its_smooth_stand_in_tends_to_it():
    x = np.linspace(-10, 10, 2001)
    assert np.array_equal(saturate(x, 2.0), np.clip(x, -2.0, 2.0)) and saturate(3.0, math.inf) == 3.0
    for w, err in ((0.2, 0.11), (0.02, 0.011)):
        d = np.abs(saturate(x, 2.0, w) - np.clip(x, -2.0, 2.0))
        assert d.max() < err and np.argmax(d) in (np.abs(x - 2.0).argmin(), np.abs(x + 2.0).argmin())
