"""Long enough to see hunting: constructed loops whose truth only a long look shows.

- a slow creep: stuck from 0.67 s, breaking away again at 10.6 s; a 5 s run ends at rest
  and calls the rest final;
- hunting with stick phases of seconds and a period over 10 s, which the tail rule of
  ``limit_cycle`` (two reversals in the last 40 % of the run) cannot see;
- a loop stuck a count outside its window whose controller has settled (frozen): at rest
  for good, and it fails.

The loops are Indri designs on Table 1 friction (J = 0.026), continuous unless said.
"""

import numpy as np
import pandas as pd
import pytest

from frictune.model.friction import Friction
from frictune.model.sampling import Sampling
from frictune.model.schemes import Indri, Plant
from frictune.simulation.simulate import simulate
from frictune.tune import Spec, TuneProblem, verify

F = Friction.preset("table1")
TAU = 2.848


def _breakaways(res):
    return [t for t, k in res.events if k.startswith("breakaway")]


def test_a_slow_creep_that_a_5s_horizon_calls_at_rest():
    """Kp 900, Kv 60, mu 10, a 0.1 rad move: the axis sticks at 0.67 s and its observer
    drives the load up to breakaway at 10.6 s. Over 5 s the run ends at rest (v = 0 on the
    last 2 %); over the 30 s verification horizon the same loop moves again after 10 s and
    is at rest only from then on."""
    plant = Plant(0.026, F)
    sch = Indri(900, 60, 10, Jhat=0.026, tau_max=TAU).for_plant(plant)
    short = simulate(sch, plant, 0.1, horizon=5.0)
    assert short.metrics(band=2e-3, stuck_tol=2e-3).at_rest
    assert all(t < 1.0 for t in _breakaways(short))
    long = simulate(sch, plant, 0.1, horizon=30.0)
    late = [t for t in _breakaways(long) if t > 5.0]
    assert late and 9.0 < late[0] < 12.0, _breakaways(long)
    assert long.rest_from() > 10.0


def test_hunting_with_a_period_over_10s_is_hunting():
    """Kp 900, Kv 20, mu 0.3 on a plant whose Coulomb level is 30 % of its Stribeck peak,
    a 10 mrad move: stick-slip on alternating sides of the target, 6 s and 15 s apart,
    never inside a 0.2 mrad window. Over 30 s it is hunting (the rest-phase rule), and the
    tail rule alone, two reversals in the last 12 s, does not see it."""
    plant = Plant(0.026, F.scaled(Fs=1.0, Fc=0.3))
    sch = Indri(900, 20, 0.3, Jhat=0.026, tau_max=TAU).for_plant(plant)
    res = simulate(sch, plant, 0.01, horizon=30.0)
    sticks = [t for t, k in res.events if k == "stick"]
    sides = [np.sign(np.interp(t, res.t, res.q) - res.qr) for t in sticks if t > 0.5]
    assert np.count_nonzero(np.diff(sides)) >= 2
    assert max(np.diff(sticks)) > 10.0  # a slow cycle
    m = res.metrics(band=2e-4, stuck_tol=2e-4)
    assert m.limit_cycle
    assert res.finding(2e-4).startswith("hunting")
    tail = res.t >= 18.0
    assert np.count_nonzero(np.diff(np.sign(res.v[tail][res.v[tail] != 0]))) < 2  # the tail rule's blind spot


def test_stuck_a_count_outside_its_window_with_a_frozen_controller_fails():
    """Mallon's PD and observer without its compensation (r = 0, no integral action), a
    move of three encoder counts: the PD's torque, 20 x 2.9e-4 = 0.0058 N m, is far below
    Fs, so the axis never starts, the observer settles and the torque stops changing.
    Verification over the 30 s horizon: at rest for good, stuck outside its two-count
    window: fails, and says so."""
    smp = Sampling(1e-3, counts=65536)
    move = 3 * smp.step
    pr = TuneProblem("mallon", F, [0.026], Jhat=0.026, tau_max=TAU, sampling=smp, moves=[move], r=0.0,
                     spec=Spec(settle=0.5))
    v = verify(pr, {"n1": 20.0, "n2": 1.0, "L": 600.0}, dense=False, sampling=smp, check_gap=False)
    t = v.table
    assert len(t) == 2 and not t.passed.any()
    assert t.stuck.all() and (t.final_error.abs() > t.window).all()
    assert np.allclose(t.window, 2 * smp.step)
    assert (t.rest_from < 1.0).all()  # at rest for good early: nothing left to see
    assert all("outside its" in r and "for good" in r for r in t.reason), list(t.reason)
