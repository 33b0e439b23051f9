"""Tuning that respects the axis (issue 23): the same task tuned without and with the first
resonance, both designs judged on the two-mass axis on 17 inertias of the interval."""

import numpy as np
import pytest

from frictune.model.friction import Friction
from frictune.model.resonance import Resonance
from frictune.model.sampling import Sampling
from frictune.tune import Spec, tune, verify

TABLE1 = Friction.preset("table1")


@pytest.mark.slow
def test_tuned_with_the_resonance_passes_on_the_two_mass_axis_where_the_rigid_design_fails():
    """The drive (1 kHz, 16 bits) with a 100 Hz shaft. Tuned for the rigid axis, the design
    passes there; on the two-mass axis its sensitivity peak exceeds the spec's 2 (the
    stiction holds the collocated motor, so its moves still settle: the Ms bound is what
    catches it). Tuned with ``resonance=``, the design keeps Ms <= 2 on the two-mass loop and
    every move, verified on the two-mass axis at 17 inertias (none of them a tuning inertia
    but the ends), settles in its window within the spec."""
    drive = Sampling(1e-3, counts=65536)
    axis = Resonance.parse("100Hz")
    task = dict(Jhat=0.026, moves=[1.0, 0.001], sampling=drive, spec=Spec(settle=0.5), compare=False, max_rounds=2)
    rigid = tune("indri", TABLE1, "0.013:0.052:5", **task)
    assert rigid.passed, rigid.reason
    tuned = tune("indri", TABLE1, "0.013:0.052:5", resonance=axis, **task)
    assert tuned.passed, tuned.reason
    pr = tuned.problem
    grid = pr.scenarios(np.geomspace(0.013, 0.052, 17)).assign(grid="dense")
    assert len(grid) == 17 * 4  # two moves, both directions

    on_axis = verify(pr, tuned.gains, sampling=drive, grid=grid)
    t = on_axis.table
    assert on_axis.passed and t.variant_passed.all() and len(t) == 68, on_axis.summary()
    assert (t.ms <= 2.0).all()
    assert (t.settling_time <= 0.5).all() and (t.variant_settling <= 0.5).all()

    before = verify(pr, rigid.gains, sampling=drive, grid=grid)
    b = before.table
    assert not before.passed
    assert (b.ms > 2.0).any() and all("Ms" in r for r in b.reason[b.ms > 2.0]), b.reason.tolist()
