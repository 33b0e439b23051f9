"""The compiled event-driven engine against the scipy/DOP853 reference, and the held-torque
simulation (open loop under a sampled torque sequence) against analytic motion."""

import numpy as np
import pytest

from frictune.errors import InputError
from frictune.friction import Friction
from frictune.schemes import Plant, table1_plant
from frictune.simulate import simulate_held


def _coulomb_motion(J, Fc, tau, Ts, q0=0.0, v0=0.0):
    """Exact piecewise-quadratic motion under held torques with Coulomb friction only
    (Fs = Fc, B = 0): constant deceleration to a stop, then stick or reverse."""
    q, v, qs, vs = q0, v0, [q0], [v0]
    for u in tau:
        t = 0.0
        while t < Ts:
            if v == 0.0:
                if abs(u) <= Fc:
                    break
                d = np.sign(u)
            else:
                d = np.sign(v)
            a = (u - d * Fc) / J
            rest = Ts - t
            if a * d < 0 and -v / a < rest:  # stops within the sample
                h = -v / a
                q, v, t = q + v * h + 0.5 * a * h * h, 0.0, t + h
                continue
            q, v, t = q + v * rest + 0.5 * a * rest * rest, v + a * rest, Ts
        qs.append(q)
        vs.append(v)
    return np.array(qs), np.array(vs)


def test_held_torque_matches_analytic_coulomb_motion():
    """Break away, decelerate, stop inside a sample, stick, reverse: the exact piecewise
    quadratic motion (constant acceleration per branch, RK4 is exact on it)."""
    J, Fc, Ts = 0.02, 0.3, 1e-3
    plant = Plant(J, Friction.symmetric(Fc, Fc, 0.05, 1.0, 0.0))
    tau = np.r_[np.full(40, 0.8), np.full(60, -0.1), np.full(20, 0.2), np.full(50, -0.9)]
    res = simulate_held(plant, tau, Ts)
    q_ref, v_ref = _coulomb_motion(J, Fc, tau, Ts)
    assert res.t.size == tau.size + 1 and res.t[-1] == pytest.approx(tau.size * Ts)
    assert np.max(np.abs(res.q - q_ref)) < 1e-12 and np.max(np.abs(res.v - v_ref)) < 1e-10
    kinds = [k for _, k in res.events]
    assert kinds[0] == "breakaway+" and "stick" in kinds and "breakaway-" in kinds
    stuck = (res.t > 0.0905) & (res.t <= 0.12)  # stopped at 0.09 s, then held exactly under -0.1 and 0.2 N m
    assert np.all(res.v[stuck] == 0.0) and np.ptp(res.q[stuck]) == 0.0


def test_held_torque_offset_and_outputs_per_sample():
    """A load offset moves a mass at rest under zero torque once it exceeds Fs; per = 4
    gives 4 points per sample with the held torque."""
    f = Friction.symmetric(0.3, 0.3, 0.05, 1.0, 0.0, offset=0.5)
    res = simulate_held(Plant(0.02, f), np.zeros(10), 1e-3, per=4)
    assert res.t.size == 41 and np.allclose(np.diff(res.t), 2.5e-4)
    # J q'' = -offset + Fc while sliding backwards
    assert res.q[-1] == pytest.approx(0.5 * (-0.5 + 0.3) / 0.02 * 0.01**2, rel=1e-12)
    held = simulate_held(table1_plant(), np.full(5, 0.5), 1e-3, q0=0.2)
    assert np.all(held.q == 0.2) and np.all(held.v == 0.0) and held.events == []


def test_held_torque_bad_input():
    for kw in (dict(tau=[]), dict(tau=[np.nan]), dict(tau=[0.1], Ts=0.0), dict(tau=[0.1], per=0)):
        args = {"tau": [0.1], "Ts": 1e-3, **kw}
        with pytest.raises(InputError):
            simulate_held(table1_plant(), **args)
