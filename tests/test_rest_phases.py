"""Rest phases advanced in closed form: the compiled engine does not step through a stick
phase of a loop whose torque is affine in its one controller state (Indri); it computes the
next breakaway. Against stepping through, the breakaways are the same events at the same
times (to 1e-9 s), with delay and quantisation; and a dense switching sequence at the
breakaway threshold is resolved or reported, never raised."""

import numpy as np
import pytest

from frictune.model.friction import Friction
from frictune.model.sampling import Sampling
from frictune.model.schemes import Indri, Mallon, Plant
from frictune.simulation import held
from frictune.simulation.engine import compile_loop
from frictune.simulation.simulate import simulate

F = Friction.preset("table1")


def _breakaways(events):
    return np.array([t for t, k in events if k.startswith("breakaway")])


@pytest.mark.parametrize("seed", range(3))
def test_sampled_rest_jump_equals_stepping_with_delay_and_quantisation(seed):
    """Random Indri designs, inertias, moves (1 mrad to 1 rad), delays 0-2, a 16-bit
    encoder, the torque limit: the closed-form rest phases and stepping every sample give the
    same event sequence, breakaways at the same sample (1e-9 s) and the same trajectory."""
    rng = np.random.default_rng(seed)
    jumped = 0
    for _ in range(12):
        J = rng.uniform(0.013, 0.052)
        plant = Plant(J, F.scaled(Fs=rng.uniform(0.9, 1.1)))
        sch = Indri(rng.uniform(300, 6000), rng.uniform(30, 300), rng.uniform(5, 250), Jhat=0.026,
                    tau_max=2.869).for_plant(plant)
        smp = Sampling(1e-3, counts=65536, delay=int(rng.integers(0, 3)))
        qr = float(rng.choice([1, -1]) * rng.choice([1e-3, 1e-2, 0.1, 1.0]))
        loop = compile_loop(sch, plant, qr)
        n_sub = held.n_substeps(plant, 1e-3, 1)
        a = loop.run_sampled(smp, 0.0, 0.0, 4000, 1, n_sub, 1e-9, 1e-12, jump=True)
        b = loop.run_sampled(smp, 0.0, 0.0, 4000, 1, n_sub, 1e-9, 1e-12, jump=False)
        assert [k for _, k in a[4]] == [k for _, k in b[4]]
        ta, tb = _breakaways(a[4]), _breakaways(b[4])
        assert ta.size == tb.size and (ta.size == 0 or np.max(np.abs(ta - tb)) < 1e-9)
        assert np.max(np.abs(a[0] - b[0])) < 1e-9 and np.max(np.abs(a[2] - b[2])) < 1e-9 * 2.869
        jumped += int(np.count_nonzero(np.diff(a[0]) == 0) > 100)
    assert jumped >= 6  # most runs rest (and were jumped) for a good part of their 4 s


def test_continuous_stick_in_closed_form_equals_the_reference_engine():
    """Indri's stick phases in closed form (the compiled engine) against the reference
    engine's DOP853 through them: the same events, breakaways within 1e-9 s, over a 20 s
    run with several stick-slip cycles around the target."""
    plant = Plant(0.052, F)
    sch = Indri(74.5, 14.3, 52.2, Jhat=0.026, tau_max=2.869)
    fast = simulate(sch, plant, qr=0.1, horizon=20.0, engine="compiled")
    ref = simulate(sch, plant, qr=0.1, horizon=20.0, engine="reference")
    assert [k for _, k in fast.events] == [k for _, k in ref.events] and len(fast.events) >= 6
    ta, tb = _breakaways(fast.events), _breakaways(ref.events)
    assert np.max(np.abs(ta - tb)) < 1e-9 and np.max(np.abs(fast.q - ref.q)) < 1e-8


def test_a_dense_switching_sequence_is_resolved_or_reported_never_raised():
    """The demo's slow Indri design on a 1 mrad move, J = 0.052, 60 s: around 39 s the
    axis sits 4.6e-11 rad from the target with the load at the breakaway threshold. The
    reference engine meets a cascade of breakaway/stick events there (20,000 events in
    1.3 ms before this was resolved) and resolves it as sticking; the compiled engine's
    closed form sees the next breakaway beyond the horizon. Both end at rest at the same
    point; a limit on events is reported in the result, not raised."""
    plant = Plant(0.052, F)
    sch = Indri(74.514, 14.28, 52.168, Jhat=0.026)
    runs = {e: simulate(sch, plant, qr=0.001, horizon=60.0, engine=e) for e in ("compiled", "reference")}
    for res in runs.values():
        assert res.stopped is None and res.rest_from() is not None and abs(res.q[-1] - 0.001) < 1e-9
    assert "dense switching" in [k for _, k in runs["reference"].events]
    assert runs["compiled"].q[-1] == pytest.approx(runs["reference"].q[-1], abs=1e-10)
    capped = simulate(sch, plant, qr=0.001, horizon=60.0, max_events=5)
    assert "more than 5" in capped.stopped and capped.t[-1] < 60.0


def test_mallon_stationary_rest_is_filled_to_the_horizon():
    """Mallon with a standstill band comes to rest with its observer settled: the sampled
    loop's state stops changing, and the rest of the 30 s is written without stepping (the
    same as stepping)."""
    plant = Plant(0.026, F)
    sch = Mallon(2.347, 0.31471, 584.74, Jhat=0.026, bhat=0.08073, standstill=6.8e-5).for_plant(plant)
    smp = Sampling(1e-3, counts=65536)
    loop = compile_loop(sch, plant, 0.1)
    n_sub = held.n_substeps(plant, 1e-3, 1)
    a = loop.run_sampled(smp, 0.0, 0.0, 30000, 1, n_sub, 1e-9, 1e-12, jump=True)
    b = loop.run_sampled(smp, 0.0, 0.0, 30000, 1, n_sub, 1e-9, 1e-12, jump=False)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])
