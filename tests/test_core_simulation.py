"""Exact stick-slip simulation: stick/breakaway, the two simulators against each other,
and the behaviours the derived analysis of docs/design.md predicts."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from frictune.simulation.batch import simulate_batch
from frictune.model.friction import Friction
from frictune.model.schemes import HeldTorque, Indri, Mallon, Plant, table1_plant
from frictune.simulation.simulate import simulate

F1 = Friction.preset("table1")


ConstantTorque = HeldTorque


@pytest.mark.parametrize("tau0", [0.99 * 0.5738, 0.55, -0.99 * 0.5121, -0.5, 0.0])
def test_stuck_below_static_friction_stays_exactly_at_rest(tau0):
    plant = table1_plant()
    ev = simulate(ConstantTorque(tau0), plant, qr=1.0, q0=0.3, horizon=3.0)
    assert np.all(ev.v == 0.0) and np.all(ev.q == 0.3) and ev.events == []
    b = simulate_batch(ConstantTorque(tau0), plant, qr=1.0, q0=0.3, horizon=3.0, dt=1e-3)
    assert np.all(b.v == 0.0) and np.all(b.q == 0.3)


@pytest.mark.parametrize("tau0, direction", [(1.01 * 0.5738, 1), (-1.01 * 0.5121, -1), (-0.55, -1)])
def test_breakaway_just_above_static_friction(tau0, direction):
    """Breaks away in the right direction (note 0.55 sticks forwards, slips backwards:
    the asymmetry), and the motion matches an independent integration of the branch ODE."""
    plant = table1_plant()
    T = 1.0
    ev = simulate(ConstantTorque(tau0), plant, qr=1.0, horizon=T)
    assert np.sign(ev.v[-1]) == direction and ev.events[0][1] == ("breakaway+" if direction > 0 else "breakaway-")
    side = F1.positive if direction > 0 else F1.negative

    def branch(t, y):
        s = abs(y[1])
        g = side.Fc + (side.Fs - side.Fc) * np.exp(-s / side.vs)
        return [y[1], (tau0 - direction * g - side.B * y[1]) / plant.J]

    ref = solve_ivp(branch, (0, T), [0.0, 0.0], rtol=1e-11, atol=1e-13, method="DOP853")
    assert ev.q[-1] == pytest.approx(ref.y[0, -1], rel=1e-7)
    assert ev.v[-1] == pytest.approx(ref.y[1, -1], rel=1e-7)


def test_mallon_seed_gain_ends_stuck_and_rule_gain_converges():
    plant = table1_plant()
    rule = Mallon(0.4, 0.02, 80).for_plant(plant).observer_gain_rule()
    assert rule == pytest.approx((0.1819 / 0.0667 - 0.0809) / 0.026)  # 101.8 1/s
    low = simulate(Mallon(0.4, 0.02, 80), plant, qr=1.0, horizon=10.0).metrics()
    assert low.stuck and low.at_rest and 1e-4 < abs(low.final_error) < 2e-3
    high = simulate(Mallon(0.4, 0.02, 150), plant, qr=1.0, horizon=20.0).metrics()
    assert not high.stuck and not high.limit_cycle and abs(high.final_error) < 1e-6


def test_slip_ending_past_zero_velocity_sticks_instead_of_running_away():
    """Exact compensation, L at 1000 1/s: v decays to ~1e-11 in slip and vhat's switch events
    end a segment just past v = 0. That v = 0 event must still be taken: without it the
    wrong friction branch drove the mass 0.44 rad off the target (seen in verification)."""
    plant = Plant(0.014746062788541013, Friction.preset("table1"))
    # the controller as tuning builds it (Jhat = Table 1's J, bhat = mean B, model = the true friction)
    sch = Mallon(2.365129265243388, 0.30553870547738815, 999.9041811620586, Jhat=0.026, bhat=0.08065,
                 model_friction=Friction.preset("table1"))
    res = simulate(sch, plant, qr=-1.0, horizon=5.0)
    m = res.metrics(band=0.02, stuck_tol=1e-3)
    assert m.at_rest and abs(m.final_error) < 1e-6
    assert np.max(np.abs(res.q[res.t >= 1.0] + 1.0)) < 2e-4
    assert any(kind == "stick" for _, kind in res.events)


def _equilibrium_band(plant, sch):
    """Largest |qr - q| at which a stuck state exists (derived analysis, r < 1, q'>0 side)."""
    s = sch.for_plant(plant)
    b, J, L = s.bhat, s.Jhat, s.L
    side = plant.friction.positive
    vh = brentq(lambda x: (b + J * L) * x + s.r * side.curve(x) - side.Fs, 0.0, 10.0)
    return vh * (b + s.n2 + J * L) / s.n1


def test_mallon_under_compensation_ends_in_equilibrium_band():
    plant = table1_plant()
    sch = Mallon(0.4, 0.02, 150, r=0.7)
    m = simulate(sch, plant, qr=1.0, horizon=10.0).metrics()
    band = _equilibrium_band(plant, sch)
    assert m.stuck and 0 < -m.final_error <= band
    assert m.final_error == pytest.approx(-0.1832, abs=2e-3)  # independent fine-step run: ~0.185 (docs/performance.md)


def test_mallon_over_compensation_limit_cycles():
    plant = table1_plant()
    m = simulate(Mallon(0.4, 0.02, 150, r=1.3), plant, qr=1.0, horizon=20.0).metrics()
    assert m.limit_cycle and not m.at_rest
    # the exact compensation with the same gains does not cycle
    assert not simulate(Mallon(0.4, 0.02, 150), plant, qr=1.0, horizon=20.0).metrics().limit_cycle


def test_indri_known_inertia_converges():
    plant = table1_plant()
    for q_r in (1.0, -1.0):
        m = simulate(Indri(900, 60, 50), plant, qr=q_r, horizon=3.0).metrics()
        assert abs(m.final_error) < 1e-6 and not m.stuck and not m.limit_cycle
        assert m.settling_time is not None and m.settling_time < 0.5


def test_indri_inertia_mismatch_follows_frozen_polynomial():
    """Routh boundary of the frozen cubic (d = 0): rho* = mu Kp / ((Kv + mu)(Kp + mu Kv))."""
    Kp, Kv, mu = 900.0, 60.0, 50.0
    rho_crit = mu * Kp / ((Kv + mu) * (Kp + mu * Kv))
    sch = Indri(Kp, Kv, mu, Jhat=0.026)
    stable = simulate(sch, Plant(0.026 / (2.5 * rho_crit), F1), qr=1.0, horizon=10.0)
    unstable = simulate(sch, Plant(0.026 / (0.75 * rho_crit), F1), qr=1.0, horizon=10.0)
    assert sch.frozen_stable(0.026 / (2.5 * rho_crit)) and not sch.frozen_stable(0.026 / (0.75 * rho_crit))
    ms, mu_ = stable.metrics(), unstable.metrics()
    assert abs(ms.final_error) < 1e-3 and not ms.limit_cycle
    assert np.max(np.abs(unstable.q - 1.0)) > 10.0 and mu_.settling_time is None


CASES = {
    "mallon": (Mallon, dict(n1=[0.4, 0.4, 0.4], n2=[0.02, 0.02, 0.02], L=[150.0, 80.0, 150.0], r=[1.0, 1.0, 0.7])),
    "indri": (Indri, dict(Kp=[900.0, 25.0], Kv=[60.0, 10.0], mu=[50.0, 5.0])),
}


@pytest.mark.parametrize("name", CASES)
def test_batch_agrees_with_event_driven(name):
    """The batch scheme is first order: its error against the exact simulator must shrink
    in proportion to dt (ratio ~5 from dt = 1e-4 to 2e-5: the consistency check), and at
    dt = 2e-5 the positions agree within 1e-3 rad (0.1 % of the step, 20x below the 2 %
    settling band used in verification) with identical discrete verdicts.
    Cases: Mallon converging (L=150), stuck (L=80), under-compensated (r=0.7); Indri with
    a hand design and with weak gains that end stuck."""
    cls, gains = CASES[name]
    plant = table1_plant()
    T = 3.0
    n = len(next(iter(gains.values())))
    refs = [simulate(cls(**{k: v[i] for k, v in gains.items()}), plant, qr=1.0, horizon=T, dt_out=1e-4) for i in range(n)]
    errs = []
    for dt in (1e-4, 2e-5):
        b = simulate_batch(cls(**{k: np.array(v) for k, v in gains.items()}), plant, qr=1.0, horizon=T, dt=dt)
        errs.append(np.abs(b.q[:, -1] - np.array([r.q[-1] for r in refs])))
    for i, ref in enumerate(refs):
        mref, mb = ref.metrics(), b.result(i).metrics()
        assert errs[1][i] < 1e-3
        if errs[0][i] > 1e-9:  # Indri (900, 60, 50) converges exactly in both: no rate to see
            assert 2.5 < errs[0][i] / errs[1][i] < 10.0
        assert mb.stuck == mref.stuck and mb.limit_cycle == mref.limit_cycle
        if mref.settling_time is not None:
            assert mb.settling_time == pytest.approx(mref.settling_time, abs=5e-3)


def test_batch_many_scenarios_match_single_runs():
    """One batch over inertias x gains equals the same scenarios run one at a time."""
    J = np.array([0.013, 0.026, 0.052])
    L = np.array([120.0, 150.0, 300.0])
    plant = Plant(J, F1)
    b = simulate_batch(Mallon(0.4, 0.02, L, Jhat=0.026), plant, qr=np.array([1.0, -1.0, 0.5]), horizon=1.0, dt=1e-3)
    for i in range(3):
        s = simulate_batch(Mallon(0.4, 0.02, L[i], Jhat=0.026), Plant(J[i], F1), qr=[1.0, -1.0, 0.5][i],
                           horizon=1.0, dt=1e-3)
        assert np.array_equal(b.q[i], s.q[0])
    assert len(b.metrics()) == 3


def test_result_objects_export_and_plot(tmp_path):
    res = simulate(Mallon(0.4, 0.02, 150), table1_plant(), qr=1.0, horizon=1.0)
    df = res.to_pandas()
    assert list(df.columns[:4]) == ["q", "v", "tau", "e"] and len(df) == 1001
    res.plot(tmp_path / "r.png")
    assert (tmp_path / "r.png").stat().st_size > 10000
    assert "settling time" in str(res)
