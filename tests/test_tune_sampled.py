"""Tuning for a sampled, quantised drive (issue 7): pole bounds in the NLP, sampled
re-verification beside the continuous one.

The pole bound is checked with numpy's eigenvalues of the same loop, independent of the
Jury conditions the NLP uses; the verdicts come from the exact sampled simulator.
"""

from __future__ import annotations

import json

import casadi as ca
import numpy as np
import pytest

from frictune.cli import main
from frictune.model.friction import TABLE1_J, Friction
from frictune.model.sampling import (POLE_LIMIT, Sampling, char_poly3, disk_conditions, linear_matrix, linear_poles,
                                     realisability)
from frictune.model.schemes import Indri, Mallon, Plant, load_gains

TABLE1 = Friction.preset("table1")
J_SET = f"{0.5 * TABLE1_J}:{2 * TABLE1_J}:3"
SPEC = {"indri": 0.5, "mallon": 1.0}
TS, COUNTS = 1e-3, 65536


def test_disk_conditions_agree_with_the_roots():
    """Jury's conditions hold exactly when every root lies inside the disk (np.roots)."""
    rng = np.random.default_rng(7)
    R = 600.0
    agree = inside = 0
    for _ in range(4000):
        # roots of both kinds around the disk edge: real triples and a complex pair + real
        if rng.random() < 0.5:
            r = -R * rng.uniform(0.0, 1.6, 3)
        else:
            m, ang = R * rng.uniform(0.0, 1.6), rng.uniform(0.5, np.pi)
            r = [m * np.exp(1j * ang), m * np.exp(-1j * ang), -R * rng.uniform(0.0, 1.6)]
        a = np.real(np.poly(r))
        ok = all(c > 0 for c in disk_conditions((a[1], a[2], a[3]), R))
        truth = np.max(np.abs(np.roots(a))) < R
        agree += ok == truth
        inside += truth
    assert agree == 4000
    assert 500 < inside < 3500  # both outcomes were exercised


@pytest.mark.parametrize("sch", [Indri(82.9, 15.1, 52.4, Jhat=TABLE1_J),
                                 Mallon(2.37, 0.306, 1000.0, Jhat=TABLE1_J, bhat=0.0809, model_friction=TABLE1)],
                         ids=["indri", "mallon"])
def test_symbolic_characteristic_polynomial_matches_numeric(sch):
    """The NLP's polynomial (CasADi symbols) equals numpy's of the numeric loop."""
    plant = Plant(0.5 * TABLE1_J, TABLE1)
    th = ca.SX.sym("g", 3)
    sym = sch.with_gains(**{k: th[i] for i, k in enumerate(sch.gain_names)})
    f = ca.Function("cp", [th], list(char_poly3(linear_matrix(sym, plant))))
    got = np.array([float(x) for x in f([sch.gains()[k] for k in sch.gain_names])])
    want = np.real(np.poly(linear_poles(sch, plant)))[1:]
    assert got == pytest.approx(want, rel=1e-9)


@pytest.fixture(scope="module", params=["indri", "mallon"])
def sampled_tune(request, tmp_path_factory):
    scheme = request.param
    d = tmp_path_factory.mktemp(f"sampled-{scheme}")
    out, table = d / "GAINS.json", d / "side.csv"
    rc = main(["tune", "--scheme", scheme, "--friction", "table1", "--inertia", J_SET, "--settle", str(SPEC[scheme]),
               "--sample-time", str(TS), "--encoder-counts", str(COUNTS), "--no-compare", "-q", "--moves", "1",
               "--out", str(out), "--table", str(table)])  # one move: the subject is the drive's poles
    return scheme, rc, json.loads(out.read_text()), table


def test_sampled_tuning_passes_both_loops(sampled_tune):
    """Tuned with --sample-time 0.001 --encoder-counts 65536: the sampled, quantised loop
    and the continuous loop both pass on every scenario of the dense grid."""
    scheme, rc, doc, _ = sampled_tune
    assert rc == 0, doc["reason"]
    ver, cont = doc["verification"], doc["continuous_verification"]
    assert ver["loop"] == "sampled" and ver["sampling"]["Ts"] == TS and ver["sampling"]["counts"] == COUNTS
    assert cont["loop"] == "continuous"
    for v in (ver, cont):
        assert v["passed"] and len(v["scenarios"]) >= 4 * 3 * 2
        assert all(r["passed"] for r in v["scenarios"])
        assert max(abs(r["final_error"]) for r in v["scenarios"]) <= 1e-3
        assert max(r["settling_time"] for r in v["scenarios"]) <= SPEC[scheme]


def test_sampled_tuning_keeps_every_pole_realisable(sampled_tune):
    """Every linear pole of the tuned loop, on every verified inertia, is within
    POLE_LIMIT / Ts (numpy eigenvalues, not the NLP's Jury conditions)."""
    scheme, _, doc, _ = sampled_tune
    sch, _ = load_gains(doc)
    s = Sampling(TS, counts=COUNTS)
    for J in sorted({r["J"] for r in doc["verification"]["scenarios"]}):
        lam = linear_poles(sch, Plant(J, TABLE1))
        assert np.max(np.abs(lam)) * TS <= POLE_LIMIT * (1 + 1e-6), (J, lam)
        assert realisability(sch, Plant(J, TABLE1), s) == []
    if scheme == "mallon":  # the continuous optimum sits at L = 1000 (pole ~1000 1/s): the bound binds
        assert doc["gains"]["L"] < POLE_LIMIT / TS
        assert doc["gains"]["L"] >= 1.2 * 101.8


def test_side_by_side_table(sampled_tune):
    _, _, doc, table = sampled_tune
    import pandas as pd

    t = pd.read_csv(table)
    assert {"settling_time_cont", "settling_time_sampled", "passed_cont", "passed_sampled"} <= set(t.columns)
    assert len(t) == len(doc["verification"]["scenarios"])


def test_sampled_gains_file_runs_in_simulate(sampled_tune, capsys):
    _, _, doc, table = sampled_tune
    gains = table.parent / "GAINS.json"
    assert main(["simulate", "--gains", str(gains), "--sample-time", str(TS), "--encoder-counts", str(COUNTS)]) == 0


def test_not_realisable_sample_time_is_explained(capsys):
    """At Ts = 5 ms Mallon's observer rule (L >= 122 1/s) needs a pole faster than 0.6/Ts."""
    rc = main(["tune", "--scheme", "mallon", "--friction", "table1", "--inertia", J_SET, "--sample-time", "0.005",
               "-q"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "not realisable at Ts = 5 ms" in err and "Hz sampling rate" in err and "Traceback" not in err


@pytest.mark.parametrize("option", ["--in-position", "--final-error"])
def test_final_error_finer_than_one_count_is_explained(capsys, option):
    """2^12 counts/rev: one count is 1.53e-3 rad, coarser than a 1e-3 rad window or bound."""
    # moves of 10 mrad and more: a 1 mrad window is also more than half a 1 mrad move (refused for that)
    rc = main(["tune", "--scheme", "indri", "--friction", "table1", "--inertia", J_SET, "--sample-time", "0.001",
               "--encoder-counts", "4096", "--moves", "0.01,1", option, "0.001", "-q"])
    err = capsys.readouterr().err
    assert rc == 2 and f"{option} 0.001 rad is finer than one encoder count (0.00153 rad)" in err
    assert "Traceback" not in err


def test_sampled_verification_fails_fast_continuous_gains():
    """docs/design.md, hard numerics: n1 ~ 400, n2 ~ 20, L ~ 16,000 settle in ~0.2 s in
    continuous time; run at 1 kHz with a forward-Euler observer the sampled verification
    fails every scenario with a verdict and says which poles are too fast and what rate
    they would need."""
    from frictune.tune import TuneProblem, verify
    from frictune.tune.problem import Spec

    pr = TuneProblem("mallon", TABLE1, J_SET, Jhat=TABLE1_J, spec=Spec(settle=1.0),
                     bounds={"n1": (1e-3, 1e3), "n2": (1e-3, 1e2), "L": (1.0, 2e4)})
    ver = verify(pr, {"n1": 400.0, "n2": 20.0, "L": 16000.0}, dense=False,
                 sampling=Sampling(TS, observer="euler"))
    assert not ver.passed and len(ver.failures) == len(ver.table)  # every scenario of every move fails
    assert set(ver.table.move) == set(pr.resolve().moves) and set(np.sign(ver.table.qr)) == {1.0, -1.0}
    assert all("diverges (unstable loop)" in f for f in ver.failures)
    assert ver.table.diverged.all() and ver.table.settling_time.isna().all()
    text = str(ver)
    assert "FAILED" in text and "forward-Euler observer is unstable" in text and "Hz sampling rate" in text
