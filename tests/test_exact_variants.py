"""The exact simulator on the axis the rigid model leaves out. The sampled two-mass loop
against an independent fine integration (scipy DOP853 with events, the plant written out
here), a stiff shaft against the rigid exact engine, the compiled engine against the
reference, its rest phases jumped against stepping, the batch simulator's first-order
convergence toward it; LuGre presliding (rigid and two-mass) against Radau; the continuous
two-mass loop of the reference engine; the verification's choice of simulator."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from frictune.errors import InputError
from frictune.model.friction import Friction
from frictune.model.lugre import Presliding
from frictune.model.resonance import Resonance
from frictune.model.sampling import SampledController, Sampling
from frictune.model.schemes import Indri, Mallon, Plant
from frictune.simulation.batch import simulate_batch
from frictune.simulation.simulate import simulate

TABLE1 = Friction.preset("table1")
DRIVE = Sampling(Ts=1e-3)
#: runs with stick, slip and reversals on a 100 Hz shaft (both encoders, both schemes)
CASES = [
    (Indri(4900.0, 30.0, 70.0, Jhat=0.026), 0.026, "motor", 0.1),
    (Mallon(2.0, 0.3, 600.0, r=1.3, Jhat=0.026, bhat=0.0806), 0.013, "load", 0.1),
]


def _two_mass_plant(plant, res):
    """The two-mass plant written out here: one sample of held torque by DOP853 at rtol
    1e-12 with terminal events (``vm = 0`` in slip; the stuck motor's net load reaching
    ``Fs`` plus the simulators' hysteresis). A function ``(x, d, tau, Ts) -> (x, d,
    events)`` (``d`` the slip direction, 0 stuck; event times from the sample's start)."""
    f, J = plant.friction, float(plant.J)
    Jm = J / (1 + res.ratio)
    Jl = J - Jm
    Jr = Jm * Jl / J
    k = res.frequency ** 2 * Jr
    c = 2 * res.damping * math.sqrt(k * Jr)
    off, tol = float(f.offset), 1e-9 * max(f.positive.Fs, f.negative.Fs)

    def friction(v, d):
        s = f.positive if d > 0 else f.negative
        return d * (s.Fc + (s.Fs - s.Fc) * math.exp(-(abs(v) / s.vs) ** s.beta)) + s.B * v

    def net_load(x, tau):  # the stuck motor's: the shaft pulls with k (ql - qm) + c ql'
        return tau - off + k * (x[2] - x[0]) + c * x[3]

    def side(x, tau):
        L = net_load(x, tau)
        return 1 if L > f.positive.Fs + tol else (-1 if L < -f.negative.Fs - tol else 0)

    def sample(x, d, tau, Ts):
        t, events = 0.0, []
        if d == 0 and side(x, tau):
            d = side(x, tau)
            events.append((0.0, "breakaway+" if d > 0 else "breakaway-"))
        while t < Ts * (1 - 1e-12):
            def rhs(_, y, d=d):
                S = k * (y[0] - y[2]) + c * (y[1] - y[3])
                return [y[1], (tau - off - friction(y[1], d) - S) / Jm if d else 0.0, y[3], S / Jl]

            if d == 0:
                evs = [lambda _, y: net_load(y, tau) - f.positive.Fs - tol,
                       lambda _, y: net_load(y, tau) + f.negative.Fs + tol]
                evs[0].direction, evs[1].direction = 1, -1
            else:
                evs = [lambda _, y: y[1]]
                evs[0].direction = -d
            for e in evs:
                e.terminal = True
            sol = solve_ivp(rhs, (t, Ts), x, method="DOP853", rtol=1e-12, atol=1e-15, events=evs)
            x, t = sol.y[:, -1].copy(), sol.t[-1]
            if sol.status == 1:
                if d == 0:
                    d = 1 if sol.t_events[0].size else -1
                    events.append((t, "breakaway+" if d > 0 else "breakaway-"))
                else:
                    x[1] = 0.0
                    d = side(x, tau)
                    events.append((t, "stick" if d == 0 else "reversal"))
        return x, d, events

    return sample


def _two_mass_reference(sch, plant, res, sampling, qr, horizon):
    """The sampled loop on :func:`_two_mass_plant`: the encoder's position at the samples
    and the events."""
    sample = _two_mass_plant(plant, res)
    ctrl = SampledController(sch.for_plant(plant), sampling, 0.0, qr)
    x, d, enc = np.zeros(4), 0, 2 if res.encoder == "load" else 0
    out, events = [0.0], []
    for n in range(int(round(horizon / sampling.Ts))):
        x, d, ev = sample(x, d, float(ctrl.sample(x[enc])), sampling.Ts)
        events += [(n * sampling.Ts + t, kind) for t, kind in ev]
        out.append(x[enc])
    return np.array(out), events


@pytest.mark.parametrize("sch, J, encoder, qr", CASES)
def test_two_mass_exact_sampled_equals_a_fine_independent_integration(sch, J, encoder, qr):
    """Stick, slip and reversals on a 100 Hz shaft: the exact sampled loop's encoder
    positions within 1e-6 of the move of DOP853 at 1e-12 with events, the same events at
    the same times (to 1e-7 s)."""
    plant, res = Plant(J, TABLE1), Resonance(2 * math.pi * 100, 0.05, 1.0, encoder)
    ref, ref_events = _two_mass_reference(sch, plant, res, DRIVE, qr, 1.0)
    got = simulate(sch, plant, qr=qr, horizon=1.0, sampling=DRIVE, resonance=res, dt_out=DRIVE.Ts)
    kinds = [k for _, k in got.events]
    assert {"stick", "reversal", "breakaway+"} <= set(kinds), kinds
    assert kinds == [k for _, k in ref_events]
    assert np.max(np.abs(np.array([t for t, _ in got.events]) - [t for t, _ in ref_events])) < 1e-7
    assert np.max(np.abs(got.q - ref)) < 1e-6 * abs(qr)


def test_a_stiff_shaft_approaches_the_rigid_exact_engine():
    """Raising the resonance from 1 to 3 kHz brings the moves ~w^-2 closer to the rigid
    axis's (the shaft's deflection is torque / k): same events, and the error falls by
    more than 5x."""
    sch, plant, qr = Indri(900.0, 60.0, 50.0, Jhat=0.026), Plant(0.026, TABLE1), 0.01
    rigid = simulate(sch, plant, qr=qr, horizon=1.0, sampling=DRIVE)
    err = {}
    for f in (1e3, 3e3):
        shaft = simulate(sch, plant, qr=qr, horizon=1.0, sampling=DRIVE, resonance=Resonance(2 * math.pi * f))
        assert [k for _, k in shaft.events] == [k for _, k in rigid.events]
        err[f] = np.max(np.abs(shaft.q - rigid.q)) / qr
    assert err[3e3] < 1e-5 and err[1e3] / err[3e3] > 5, err


def test_compiled_engine_equals_the_reference_engine():
    """The same held-torque pieces in Python and compiled, the drive's controller with a
    delay, a velocity filter and a 16-bit encoder on the load: the same trajectory to
    rounding, the same events."""
    drive = Sampling(Ts=1e-3, counts=65536, delay=1, velocity_filter=200.0)
    sch, J, qr = Mallon(1.0, 0.1, 300.0, Jhat=0.026, bhat=0.0806), 0.013, 0.01
    res = Resonance(2 * math.pi * 80, 0.08, 2.0, "load")
    kw = dict(qr=qr, horizon=0.4, sampling=drive, resonance=res, dt_out=2.5e-4)
    fast, ref = (simulate(sch, Plant(J, TABLE1), engine=e, **kw) for e in ("compiled", "reference"))
    assert fast.info["engine"] == "compiled" and ref.info["engine"] == "reference"
    assert len(fast.events) > 3 and [k for _, k in fast.events] == [k for _, k in ref.events]
    assert np.array_equal(fast.t, ref.t) and np.max(np.abs(fast.q - ref.q)) < 1e-12
    assert np.max(np.abs(fast.tau - ref.tau)) < 1e-9


def test_the_batch_simulator_converges_to_the_exact_one_at_first_order():
    """The batch two-mass axis (first order) against the exact sampled loop: its error
    halves with the step."""
    sch, J, encoder, qr = CASES[0]
    plant, res = Plant(J, TABLE1), Resonance(2 * math.pi * 100, 0.05, 1.0, encoder)
    exact = simulate(sch, plant, qr=qr, horizon=0.5, sampling=DRIVE, resonance=res)
    err = {}
    for dt in (1e-4, 5e-5):
        q = simulate_batch(sch, plant, qr=qr, horizon=0.5, dt=dt, sampling=DRIVE, resonance=res, dt_out=DRIVE.Ts).q[0]
        err[dt] = np.max(np.abs(q - exact.q)) / qr
    assert err[1e-4] < 2e-2 and 1.7 < err[1e-4] / err[5e-5] < 2.3, err


def test_the_continuous_loop_on_the_two_mass_axis_runs_on_the_reference_engine():
    """The continuous controller on the two-mass axis (reference engine, DOP853 events): the
    batch simulator converges to it at first order (stick-slip on the load's encoder, Indri
    and Mallon), and a 3 kHz shaft gives the rigid exact moves within 1e-5 of the move. The
    compiled engine refuses it."""
    cases = ((Indri(1902.0, 92.1, 79.9, Jhat=0.026), 0.026, "load", 0.001),
             (Mallon(1.0, 0.1, 300.0, Jhat=0.026, bhat=0.0806), 0.013, "load", 0.01))
    for sch, J, encoder, qr in cases:
        plant, res = Plant(J, TABLE1), Resonance(2 * math.pi * 100, 0.05, 1.0, encoder)
        exact = simulate(sch, plant, qr=qr, horizon=0.3, resonance=res)
        assert exact.info["engine"] == "reference" and exact.stopped is None
        assert {"breakaway+", "stick"} <= {k for _, k in exact.events}
        err = {}
        for dt in (1e-5, 5e-6):
            q = simulate_batch(sch, plant, qr=qr, horizon=0.3, dt=dt, resonance=res, dt_out=1e-3).q[0]
            err[dt] = np.max(np.abs(q - exact.q))
        assert err[1e-5] < 5e-3 * qr and 1.7 < err[1e-5] / err[5e-6] < 2.3, err
        stiff = simulate(sch, plant, qr=qr, horizon=0.3, resonance=Resonance(2 * math.pi * 3000, 0.05, 1.0, encoder))
        assert np.max(np.abs(stiff.q - simulate(sch, plant, qr=qr, horizon=0.3).q)) < 1e-5 * qr
    with pytest.raises(InputError, match="sampled loop only"):
        simulate(CASES[0][0], Plant(0.026, TABLE1), horizon=0.1, resonance=Resonance(2 * math.pi * 100),
                 engine="compiled")


def test_rest_phases_jumped_equal_stepping_through():
    """A stuck motor's rest phases advanced in closed form (the rigid rule on the band
    narrowed by the swing's bound, the swing in closed form) give the stepped run: an
    Indri integrator ramping to the next breakaway, and a settled loop."""
    from frictune.simulation.engine import compile_loop
    from frictune.simulation.held import two_mass_array, two_mass_substeps

    drive, res = Sampling(Ts=1e-3, counts=65536), Resonance(2 * math.pi * 100, 0.05, 1.0)
    for sch, J, qr in ((Indri(900.0, 60.0, 50.0, Jhat=0.026), 0.026, 0.01), (CASES[0][0], 0.026, 0.1)):
        plant = Plant(J, TABLE1)
        s = sch.for_plant(plant)
        loop, P = compile_loop(s, plant, qr), two_mass_array(plant, res, drive.Ts)
        n_sub = two_mass_substeps(plant, res, drive.Ts, 1)
        jumped, stepped = (loop.run_sampled_two_mass(drive, P, 0.0, 0.0, 5000, 1, n_sub, jump=j) for j in (True, False))
        assert [k for _, k in jumped[4]] == [k for _, k in stepped[4]] and len(jumped[4]) > 4
        assert np.max(np.abs(np.array([t for t, _ in jumped[4]]) - [t for t, _ in stepped[4]])) < 1e-9
        assert np.max(np.abs(jumped[0] - stepped[0])) < 1e-12 and np.max(np.abs(jumped[2] - stepped[2])) < 1e-9


COUNT = 2 * math.pi / 65536


def _lugre_radau(sch, plant, pre, sampling, qr, horizon, res=None):
    """The sampled loop with LuGre presliding (rigid, or two-mass with the encoder on the
    load), the plant written out here: each sample by Radau at rtol 1e-10."""
    from frictune.model.friction import stribeck_curve

    f, J = plant.friction, float(plant.J)
    Jm = J if res is None else J / (1 + res.ratio)
    Jl = J - Jm
    k = c = 0.0
    if res is not None:
        Jr = Jm * Jl / J
        k = res.frequency ** 2 * Jr
        c = 2 * res.damping * math.sqrt(k * Jr)
    s0 = max(f.positive.Fs, f.negative.Fs) / pre.displacement
    s1 = 2 * pre.damping * math.sqrt(s0 * Jm)

    def rhs(_, x, tau):
        side = f.positive if x[1] >= 0 else f.negative
        g = float(stribeck_curve(abs(x[1]), side.Fs, side.Fc, side.vs, side.beta))
        zd = x[1] - s0 * abs(x[1]) * x[2] / g
        S = k * (x[0] - x[3]) + c * (x[1] - x[4]) if res is not None else 0.0
        out = [x[1], (tau - s0 * x[2] - s1 * zd - side.B * x[1] - f.offset - S) / Jm, zd]
        return out + ([x[4], S / Jl] if res is not None else [])

    ctrl = SampledController(sch.for_plant(plant), sampling, 0.0, qr)
    x, enc = np.zeros(3 if res is None else 5), 0 if res is None else 3
    out = [0.0]
    for _ in range(int(round(horizon / sampling.Ts))):
        tau = float(ctrl.sample(x[enc]))
        x = solve_ivp(rhs, (0, sampling.Ts), x, method="Radau", rtol=1e-10, atol=1e-14, args=(tau,)).y[:, -1]
        out.append(x[enc])
    return np.array(out)


def test_lugre_exact_sampled_converges_to_radau():
    """Presliding of 10 counts (bristle frequency 6.5e3 rad/s), a move with two reversals and
    one that stays in presliding: the exact sampled loop within 1e-7 of the move of Radau
    at 1e-10, the error falling more than 10x from rtol 1e-8 to 1e-10 (error control),
    the reversals located."""
    sch, plant, pre = Indri(4900.0, 30.0, 70.0, Jhat=0.026), Plant(0.026, TABLE1), Presliding(10 * COUNT)
    for qr, reversals in ((0.01, 2), (-0.001, 0)):
        ref = _lugre_radau(sch, plant, pre, DRIVE, qr, 0.5)
        err = {}
        for rtol in (1e-8, 1e-10):
            got = simulate(sch, plant, qr=qr, horizon=0.5, sampling=DRIVE, presliding=pre, rtol=rtol, atol=1e-3 * rtol)
            err[rtol] = np.max(np.abs(got.q - ref)) / abs(qr)
            assert [k for _, k in got.events] == ["reversal"] * reversals
        assert err[1e-10] < 1e-7 and err[1e-8] / err[1e-10] > 10, err


def test_lugre_on_the_two_mass_axis_converges_to_radau():
    """Presliding on the motor of a 100 Hz two-mass axis, the encoder on the load: within
    1e-6 of the move of Radau at 1e-10."""
    sch, plant, pre = Indri(4900.0, 30.0, 70.0, Jhat=0.026), Plant(0.026, TABLE1), Presliding(10 * COUNT)
    res = Resonance(2 * math.pi * 100, 0.05, 1.0, "load")
    ref = _lugre_radau(sch, plant, pre, DRIVE, 0.01, 0.25, res)
    got = simulate(sch, plant, qr=0.01, horizon=0.25, sampling=DRIVE, presliding=pre, resonance=res, rtol=1e-10,
                   atol=1e-13)
    assert "reversal" in [k for _, k in got.events]
    assert np.max(np.abs(got.q - ref)) / 0.01 < 1e-6


def test_lugre_compiled_engine_equals_the_reference_engine():
    sch, plant, pre = CASES[1][0], Plant(0.013, TABLE1), Presliding(10 * COUNT)
    drive = Sampling(Ts=1e-3, counts=65536, delay=1)
    for res in (None, Resonance(2 * math.pi * 100, 0.05, 1.0, "load")):
        kw = dict(qr=0.01, horizon=0.05, sampling=drive, presliding=pre, resonance=res, dt_out=5e-4)
        fast, ref = (simulate(sch, plant, engine=e, **kw) for e in ("compiled", "reference"))
        assert fast.info["engine"] == "compiled" and ref.info["engine"] == "reference"
        assert np.max(np.abs(fast.q - ref.q)) < 1e-13 and np.max(np.abs(fast.tau - ref.tau)) < 1e-10
        assert [k for _, k in fast.events] == [k for _, k in ref.events]


def test_the_continuous_loop_with_presliding_against_a_tighter_run_and_the_batch_simulator():
    """The continuous Indri loop with LuGre presliding of 10 counts (reference engine,
    Radau): a 10 mrad move that overshoots by a third and swings back (two reversals), then
    holds, against the same run at rtol 1e-11 and the batch simulator (its own exact
    bristle step), which converges to it at first order."""
    sch = CASES[0][0]
    P, plant = Presliding(10 * COUNT), Plant(0.026, TABLE1)
    run = simulate(sch, plant, qr=0.01, horizon=1.0, presliding=P, dt_out=1e-3)
    fine = simulate(sch, plant, qr=0.01, horizon=1.0, presliding=P, dt_out=1e-3, rtol=1e-11, atol=1e-14)
    assert run.info["simulator"].startswith("Radau") and not run.info.get("stopped")
    assert [k for _, k in run.events] == ["reversal", "reversal"] and run.q.max() > 0.013
    assert np.max(np.abs(run.q - fine.q)) < 1e-9
    err = [np.max(np.abs(simulate_batch(sch, plant, qr=0.01, horizon=1.0, dt=dt, presliding=P, dt_out=1e-3).q[0]
                         - fine.q)) for dt in (2e-5, 1e-5)]
    assert err[0] < 1e-2 * 0.01 and 0.4 < err[1] / err[0] < 0.6, err  # first order, toward the exact run


def test_the_continuous_loop_with_presliding_is_refused_where_it_does_not_run():
    with pytest.raises(InputError, match="continuous loop with presliding runs without a switching compensation"):
        simulate(CASES[1][0], Plant(0.026, TABLE1), horizon=0.1, presliding=Presliding(10 * COUNT))
    with pytest.raises(InputError, match="on the rigid axis with the reference engine only"):
        simulate(CASES[0][0], Plant(0.026, TABLE1), horizon=0.1, presliding=Presliding(10 * COUNT),
                 resonance=Resonance(2 * math.pi * 100.0))
    with pytest.raises(InputError, match="on the rigid axis with the reference engine only"):
        simulate(CASES[0][0], Plant(0.026, TABLE1), horizon=0.1, presliding=Presliding(10 * COUNT), engine="compiled")


def test_the_variant_check_runs_the_drive_s_two_mass_loop_exactly():
    """variant_runs: the exact sampled simulator for the drive's loop on the two-mass axis
    (its runs are the simulator's, row for row), the batch one for presliding and a
    compensated loop (unless asked: there it is the slower) and for the continuous loop;
    variant_verdict's reason names the simulator."""
    from frictune.tune import Spec, TuneProblem
    from frictune.tune.verify import exact_variant, variant_runs, variant_verdict, verification_grid

    drive, axis = Sampling(Ts=1e-3, counts=65536), Resonance(2 * math.pi * 20, 0.05, 1.0, "load")
    kw = dict(Jhat=0.026, moves=[0.01], sampling=drive, spec=Spec(max_sensitivity=None))
    pr = TuneProblem("indri", TABLE1, [0.026], resonance=axis, **kw).resolve()
    scheme = pr.make_scheme({"Kp": 4900.0, "Kv": 140.0, "mu": 70.0})
    assert exact_variant(pr, scheme, drive) and not exact_variant(pr, scheme, None)
    with_bristles = TuneProblem("indri", TABLE1, [0.026], presliding=Presliding(10 * COUNT), **kw).resolve()
    assert exact_variant(with_bristles, scheme, drive, faster=False) and not exact_variant(with_bristles, scheme, drive)
    compensated = Mallon(220.0, 10.3, 164.0, Jhat=0.026, bhat=0.0806)
    assert exact_variant(pr, compensated, drive, faster=False) and not exact_variant(pr, compensated, drive)
    table = verification_grid(pr, dense=False)
    runs = variant_runs(pr, scheme, table, drive)
    assert [dt for _, _, dt in runs] == [None] * len(runs)
    rows, res, _ = runs[0]
    r = rows.iloc[0]
    one = simulate(scheme, pr.plant(r.J, r.scale, r.fc_scale), qr=r.qr, horizon=pr.verify_horizon, dt_out=drive.Ts,
                   sampling=drive, resonance=axis)
    assert np.array_equal(res.q[0], one.q)
    why = variant_verdict(pr, runs, table, drive).reason
    assert (why != "").all() and all(w.endswith("(exact sampled simulator)") for w in why), why.tolist()


def test_a_slip_the_shaft_stops_within_its_first_step():
    """Breakaway where the load's swing brings the net load back into the band within one
    RK4 step: the motor slips for a moment and sticks, as the independent integration says
    (the sample of a verified move that once stopped its run on a cascade of zero-length
    reversals; the 30 s run now ends)."""
    from frictune.simulation import held

    plant, res = Plant(0.023304634499584247, TABLE1), Resonance(2 * math.pi * 100, 0.05, 1.0)
    x0 = np.array([-0.9998928338138221, 0.0, -0.9998970603388266, 0.00018053182435478842])
    tau, Ts = -0.502458691911708, 1e-3
    x, ev_t, ev_k = x0.copy(), np.empty(8), np.empty(8, np.int64)
    P = held.two_mass_array(plant, res, Ts)
    status, ne = held.two_mass_sample(P, tau, x, Ts, 1, held.two_mass_substeps(plant, res, Ts, 1), np.empty(1),
                                      np.empty(1), 0, 0.0, ev_t, ev_k, 0)
    ref, _, ref_events = _two_mass_plant(plant, res)(x0.copy(), 0, tau, Ts)
    assert status == 0 and [held.EVENT_KINDS[k] for k in ev_k[:ne]] == [k for _, k in ref_events] == \
        ["breakaway-", "stick"]
    assert abs(ev_t[1] - ref_events[1][0]) < 1e-9 and np.max(np.abs(x - ref)) < 1e-10
    drive = Sampling(Ts=1e-3, counts=65536)
    run = simulate(Indri(1902.0, 92.1, 79.9, Jhat=0.026), plant, qr=-1.0, horizon=30.0, sampling=drive, resonance=res)
    assert run.stopped is None and run.t[-1] == 30.0
