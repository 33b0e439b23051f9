"""The compiled event-driven engine against the scipy/DOP853 reference, and the held-torque
simulation (open loop under a sampled torque sequence) against analytic motion."""

from dataclasses import dataclass

import numpy as np
import pytest

from frictune.simulation.engine import NotCompilable, compile_loop
from frictune.errors import InputError
from frictune.model.friction import Friction
from frictune.model.sampling import SampledController, Sampling, linear_poles
from frictune.model.schemes import Indri, Mallon, Plant, table1_plant
from frictune.simulation.simulate import simulate, simulate_held

F1 = Friction.preset("table1")


def _random_case(rng):
    """A random scheme (either), plant (J over the tuning range, friction +-20 %) and step
    (either direction): converging, stuck, under- and over-compensated, limit cycles. Its
    linear loop is stable: on a diverging run the engines' difference measures how fast the
    loop amplifies rounding, not their accuracy."""
    while True:
        sch, plant, qr = _draw(rng)
        if np.all(linear_poles(sch, plant).real < 0):
            return sch, plant, qr


def _draw(rng):
    J = rng.uniform(0.013, 0.052)
    qr = rng.choice([1.0, -1.0]) * rng.uniform(0.05, 1.5)
    if rng.random() < 0.5:
        sch = Indri(rng.uniform(25, 2000), rng.uniform(5, 90), rng.uniform(5, 120), Jhat=0.026)
    else:
        sch = Mallon(rng.uniform(0.2, 3), rng.uniform(0.01, 0.4), rng.uniform(60, 1000),
                     r=rng.choice([0.7, 1.0, 1.0, 1.3]), Jhat=0.026, bhat=0.0806)
    f = F1.scaled(Fs=rng.uniform(0.8, 1.2), Fc=rng.uniform(0.8, 1.0))
    return sch, Plant(J, f), qr


def _both(sch, plant, **kw):
    return [simulate(sch, plant, engine=e, **kw) for e in ("compiled", "reference")]


def _assert_same(fast, ref, dq=2e-5, events=True):
    """Same output grid, positions within ``dq``, same event sequence. The continuous
    default: both engines meet rtol 1e-9 at their steps, but outputs between steps come
    from the order-7 interpolant, and where the observer's fast pole limits DOP853's step
    (|lambda h| ~ 20 on a smooth stretch) that interpolant is good to ~5e-6 rad in either
    engine (the reference against itself at rtol 1e-11: 3e-6)."""
    assert fast.info["engine"] == "compiled" and ref.info["engine"] == "reference"
    assert np.array_equal(fast.t, ref.t)
    assert np.max(np.abs(fast.q - ref.q)) < dq
    if events:
        assert [k for _, k in fast.events] == [k for _, k in ref.events]


@pytest.mark.parametrize("seed", range(4))
def test_compiled_matches_reference_continuous(seed):
    """Random cases, both schemes and directions: the compiled engine and the scipy/DOP853
    reference (Python callbacks) agree to the integrator's tolerance, with the same events
    (stick, breakaway, reversal, Mallon's switches), and a stuck mass is held exactly."""
    rng = np.random.default_rng(seed)
    for _ in range(3):
        sch, plant, qr = _random_case(rng)
        fast, ref = _both(sch, plant, qr=qr, horizon=2.0)
        _assert_same(fast, ref)
        stuck = [t for t, k in fast.events if k == "stick"]
        if stuck:
            t0 = stuck[-1]
            after = [t for t, _ in fast.events if t > t0]
            window = (fast.t > t0 + 1e-9) & (fast.t < (after[0] if after else np.inf))
            assert np.all(fast.v[window] == 0.0) and np.all(fast.q[window] == fast.q[window][:1])


@pytest.mark.parametrize("seed", range(3))
def test_compiled_matches_reference_sampled(seed):
    """The drive's loop (1 kHz, delay 0/1, velocity filter, exact/Euler observer), ideal
    encoder: the same trajectories to rounding (with quantisation a 1e-13 difference can
    cross a count edge, so that comparison is made on the controller alone, below)."""
    rng = np.random.default_rng(100 + seed)
    for _ in range(3):
        sch, plant, qr = _random_case(rng)
        s = Sampling(1e-3, delay=int(rng.integers(0, 2)), velocity_filter=rng.choice([None, 300.0]),
                     observer=str(rng.choice(["exact", "euler"])))
        fast, ref = _both(sch, plant, qr=qr, horizon=1.5, dt_out=2.5e-4, sampling=s)
        _assert_same(fast, ref, dq=1e-9)
        assert np.max(np.abs(fast.tau - ref.tau)) < 1e-9 and np.max(np.abs(fast.ctrl - ref.ctrl)) < 1e-6


@pytest.mark.parametrize("sampling", [Sampling(1e-3, counts=4096), Sampling(1e-3, counts=65536, delay=1),
                                      Sampling(1e-3, counts=65536, velocity_filter=200.0, observer="euler")],
                         ids=["4096", "65536-delay", "filter-euler"])
@pytest.mark.parametrize("sch", [Mallon(0.4, 0.02, 150.0), Indri(900.0, 60.0, 50.0)], ids=str)
def test_compiled_controller_matches_sampled_controller(sch, sampling):
    """The compiled sampled controller reproduces SampledController (encoder floor,
    backward difference, filter, discretisation, delay) to 1e-12 on the same positions:
    those of a reference run (steps across counts, standstill on a count)."""
    plant = table1_plant()
    sch = sch.for_plant(plant)
    ref_run = simulate(sch, plant, qr=1.0, horizon=1.0, sampling=sampling, engine="reference")
    ref = SampledController(sch, sampling, 0.0, 1.0)
    fast = compile_loop(sch, plant, 1.0).controller(sampling, 0.0)
    positions = np.r_[ref_run.q[:-1], 1.0 + np.cumsum(np.random.default_rng(0).normal(scale=3e-4, size=200))]
    taus = np.array([[float(ref.sample(q)), fast(q)] for q in positions])
    assert np.max(np.abs(taus[:, 0] - taus[:, 1])) < 1e-12
    assert np.array_equal(taus[:, 0] == 0.0, taus[:, 1] == 0.0)


def test_zeno_switching_and_event_limit():
    """Exact compensation, L = 1000 1/s, at standstill: v hovers at ~1e-11 and vhat's sign
    flips every ~30 ms (over a hundred switch events, pairs at one instant). Which of two
    round-off-sized events comes first is not reproducible across engines (nor across
    machines), so the sequences differ in detail; the motion must not: same trajectory,
    the same kinds of event, as many within 15 %, at rest at the same point.
    A limit on events stops both, which the result says (verification makes it a failed
    row): the trajectory ends at the stop, before the horizon."""
    plant = Plant(0.014746062788541013, F1)
    sch = Mallon(2.365129265243388, 0.30553870547738815, 999.9041811620586, Jhat=0.026, bhat=0.08065,
                 model_friction=F1)
    fast, ref = _both(sch, plant, qr=-1.0, horizon=5.0)
    _assert_same(fast, ref, events=False)
    kinds = [[k for _, k in r.events] for r in (fast, ref)]
    assert set(kinds[0]) == set(kinds[1]) and kinds[0].count("switch") > 100
    assert abs(len(kinds[0]) - len(kinds[1])) < 0.15 * len(kinds[1])
    assert fast.q[-1] == pytest.approx(ref.q[-1], abs=1e-9)
    for engine in ("compiled", "reference"):
        res = simulate(sch, plant, qr=-1.0, horizon=5.0, max_events=50, engine=engine)
        assert "more than 50 friction/switch events" in res.stopped
        assert res.t[-1] < 5.0 and np.all(np.isfinite(res.q)) and len(res.events) >= 50


def test_standstill_blend_runs_compiled_without_switch_events():
    """Mallon with a standstill band: the compiled blend r g(|vhat|) clip(vhat/w) (checked
    against the scheme's own torque when the loop is built) runs without switch events."""
    sch, plant = Mallon(0.4, 0.02, 150.0, standstill=0.05), table1_plant()
    loop = compile_loop(sch.for_plant(plant), plant, 1.0)
    assert not loop.switches
    for qr in (1.0, -1.0):
        fast, ref = _both(sch, plant, qr=qr, horizon=3.0)
        _assert_same(fast, ref)
        assert not any(k == "switch" for _, k in fast.events)


@dataclass(frozen=True)
class _Cubic(Indri):
    """Not of the engine's form: a cubic term in the torque."""

    def torque(self, q, v, c, qr, eps=None, switch=None):
        return super().torque(q, v, c, qr) - 10.0 * (q - qr) ** 3


def test_a_loop_the_engine_cannot_represent_is_refused_or_runs_on_the_reference():
    plant = table1_plant()
    with pytest.raises(NotCompilable, match="torque"):
        simulate(_Cubic(900.0, 60.0, 50.0), plant, horizon=0.5, engine="compiled")
    res = simulate(_Cubic(900.0, 60.0, 50.0), plant, horizon=0.5)
    assert res.info["engine"] == "reference"
    with pytest.raises(InputError, match="engine"):
        simulate(Indri(900.0, 60.0, 50.0), plant, horizon=0.5, engine="fast")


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


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_held_torque_matches_analytic_coulomb_motion(engine):
    """Break away, decelerate, stop inside a sample, stick, reverse: the exact piecewise
    quadratic motion (constant acceleration per branch, RK4 is exact on it)."""
    J, Fc, Ts = 0.02, 0.3, 1e-3
    plant = Plant(J, Friction.symmetric(Fc, Fc, 0.05, 1.0, 0.0))
    tau = np.r_[np.full(40, 0.8), np.full(60, -0.1), np.full(20, 0.2), np.full(50, -0.9)]
    res = simulate_held(plant, tau, Ts, engine=engine)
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


def test_held_torque_engines_agree_on_stribeck_friction():
    """Table 1 friction (Stribeck, viscous), a torque sequence that sticks, breaks away
    and reverses; and the DOP853 per-sample path (beta < 1, unbounded slope)."""
    rng = np.random.default_rng(3)
    tau = np.repeat(rng.uniform(-1.2, 1.2, 40), 25)
    for f in (F1, Friction.symmetric(0.55, 0.39, 0.07, 0.6, 0.08)):
        plant = Plant(0.026, f)
        a, b = (simulate_held(plant, tau, 1e-3, per=2, engine=e) for e in ("compiled", "reference"))
        assert np.max(np.abs(a.q - b.q)) < 1e-9 and np.max(np.abs(a.v - b.v)) < 1e-7
        assert [k for _, k in a.events] == [k for _, k in b.events] and len(a.events) > 10
