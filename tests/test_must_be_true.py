"""Issue 20's "must be true", checked beyond the tuner's own grid: the CLI's designs for the
1 kHz, 16-bit drive (J 0.013-0.052, 5 inertias, Jhat 0.026, Table 1 friction) re-verified
by the exact sampled simulator on 17 inertias x the default move set x both directions
over 30 s, a grid the tuner never saw (its dense grid has 20 inertias, of which only the
ends coincide with these 17). Every move in its window within the settling spec and for
good, no hunting, the sensitivity peak within 2 at every inertia. Slow (about 3 minutes)."""

import json

import numpy as np
import pandas as pd
import pytest

from frictune.cli import main
from frictune.model.friction import Friction
from frictune.model.sampling import Sampling
from frictune.tune import Spec, TuneProblem, verify

pytestmark = pytest.mark.slow

BASE = ["tune", "--friction", "table1", "--inertia", "0.013:0.052:5", "--jhat", "0.026", "--sample-time", "0.001",
        "--encoder-counts", "65536", "--no-compare", "-q"]


@pytest.mark.parametrize("scheme,extra,settle", [("indri", [], 0.5), ("mallon", ["--settle", "1.0", "--chatter", "2"], 1.0)])
def test_the_tuned_design_holds_on_17_inertias(tmp_path, scheme, extra, settle):
    out = tmp_path / "g.json"
    rc = main([*BASE, "--scheme", scheme, *extra, "--out", str(out)])
    doc = json.loads(out.read_text())
    if rc == 3:  # Mallon may answer with a frontier: its window, given back, must verify
        window = doc["frontier"]["in_position"]
        rc = main([*BASE, "--scheme", scheme, *extra, "--in-position", str(window), "--out", str(out), "--force"])
        doc = json.loads(out.read_text())
    assert rc == 0
    task = doc["task"]
    smp = Sampling(1e-3, counts=65536)
    pr = TuneProblem(scheme, Friction.preset("table1"), task["inertias"], Jhat=0.026, sampling=smp,
                     moves=task["moves"], standstill=task["standstill"],
                     spec=Spec(**{k: v for k, v in task["spec"].items()
                                  if k in ("settle", "band", "chatter", "in_position", "max_sensitivity", "final_error")}))
    Js = np.geomspace(0.013, 0.052, 17)
    grid = pd.concat([pr.scenarios([J]) for J in Js], ignore_index=True).assign(grid="dense")
    v = verify(pr, doc["gains"], None, sampling=smp, grid=grid, check_gap=False)
    t = v.table
    assert len(t) == 17 * len(pr.moves) * 2
    assert v.passed, v.failures[:3]
    assert (t.settling_time <= settle).all() and not t.limit_cycle.any()
    assert max(m.ms for m in v.margins) <= 2.0
