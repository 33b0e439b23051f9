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


def test_continuous_stick_in_closed_form_equals_stepping_through():
    """Indri's stick phases in closed form against the same compiled engine stepping DOP853
    through them (same tolerances): the same events, breakaways within 1e-9 s, over a 20 s
    run with a 15.6 s stick and several stick-slip cycles around the target. The reference
    engine gives the same events and breakaways within 1e-9 s, except after 18 s: the load
    there creeps up to Fs so slowly that the slip phases' integration error (1e-9 relative)
    moves the crossing by microseconds, as it moves the compiled engine's own when its
    tolerance goes from 1e-9 to 1e-12. The reference's difference must be explained by
    that: within 5x the compiled engine's own change (2.8e-6 s and 1.1e-5 s measured)."""
    plant = Plant(0.052, F)
    sch = Indri(74.5, 14.3, 52.2, Jhat=0.026, tau_max=2.869).for_plant(plant)
    loop = compile_loop(sch, plant, 0.1)
    grid = np.arange(0.0, 20.0 + 5e-4, 1e-3)
    y0 = np.array([0.0, 0.0, sch.initial_state(0.0, 0.0, 0.1)[0]])
    a = loop.run_continuous(y0, grid, 20.0, 1e-9, 1e-12, 20000, True)
    b = loop.run_continuous(y0, grid, 20.0, 1e-9, 1e-12, 20000, False)
    assert [k for _, k in a[1]] == [k for _, k in b[1]] and len(a[1]) >= 12
    ta, tb = _breakaways(a[1]), _breakaways(b[1])
    assert np.max(np.abs(ta - tb)) < 1e-9 and np.max(np.abs(a[0][:, 0] - b[0][:, 0])) < 1e-10
    assert np.max(np.diff([t for t, _ in a[1]])) > 15.0  # the long stick, jumped
    ref = simulate(sch, plant, qr=0.1, horizon=20.0, engine="reference")
    assert [k for _, k in ref.events] == [k for _, k in a[1]]
    tight = _breakaways(loop.run_continuous(y0, grid, 20.0, 1e-12, 1e-14, 20000, True)[1])
    own = np.abs(ta - tight)  # the compiled engine's sensitivity to its own tolerance
    diff = np.abs(_breakaways(ref.events) - ta)
    assert np.all(diff <= 1e-9 + 5 * own), (diff, own)
    assert np.all(diff[ta < 18.0] < 1e-9)


def test_the_run_that_raised_ends_at_rest_and_a_limit_on_events_is_reported():
    """The demo's slow Indri design on a 1 mrad move, J = 0.052, 60 s (the issue's run that
    ended "more than 20000 friction/switch events (Zeno?)", exit 1): both engines end at
    rest at the same point 1e-11 rad from the target, and a limit on events is reported in
    the result (``stopped``, the run cut where it stopped), not raised."""
    plant = Plant(0.052, F)
    sch = Indri(74.514, 14.28, 52.168, Jhat=0.026)
    runs = {e: simulate(sch, plant, qr=0.001, horizon=60.0, engine=e) for e in ("compiled", "reference")}
    for res in runs.values():
        assert res.stopped is None and res.rest_from() is not None and abs(res.q[-1] - 0.001) < 1e-9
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
