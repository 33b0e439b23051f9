"""One verdict for tuning and studies: the rules that fail a move are the ones that say why,
and a study of a design's verified moves judges each as the verification did."""

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from frictune.model.friction import Friction
from frictune.studies.study import Study
from frictune.tune import Spec, TuneProblem, verify
from frictune.verification.verdict import Criteria

TABLE1 = Friction.preset("table1")


def _table():
    return pd.DataFrame({
        "settling_time": [0.3, np.nan, 0.3, 0.3, 0.3, np.nan, 0.9, 0.9],
        "entry_time": [0.1, np.nan, 0.1, 0.1, 0.1, np.nan, 0.8, 0.2],
        "final_error": [1e-4, 1e-4, 5e-3, 1e-4, np.inf, 2e-3, 1e-5, 1e-5],
        "overshoot": [1.0, 1.0, 1.0, 30.0, 1.0, 0.0, 0.0, 0.0],
        "max_torque": [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 3.0, 1.0],
        "at_rest": [True, False, True, True, False, True, True, True],
        "stuck": [False, False, True, False, False, True, False, False],
        "limit_cycle": [False, True, False, False, False, False, False, False],
        "diverged": [False, False, False, False, True, False, False, False],
        "band": [0.02] * 8})


@pytest.mark.parametrize("crit", [Criteria(), Criteria(symptoms=("not_settled",), max_final_error=1e-3,
                                                         max_overshoot=20.0),
                                  Criteria(symptoms=(), max_settling_time=0.5, max_torque=2.0),
                                  Criteria(symptoms=("stuck",), max_settling_time=0.5)])
def test_a_row_fails_exactly_when_there_is_a_reason(crit):
    df = _table()
    why = crit.reasons(df)
    assert crit.failed(df).tolist() == [bool(w) for w in why]
    assert any(why) and not all(why)  # the table tells passing and failing rows apart


def test_the_reasons_name_what_fails():
    df = _table()
    why = Criteria(max_settling_time=0.5, max_overshoot=20.0, max_torque=2.0).reasons(df, horizon=30.0)
    assert why[0] == []
    assert why[1] == ["hunting (stick-slip around the target beyond its 0.02 rad window)"]
    # settled in its band but at rest beyond the (finer) stuck tolerance
    assert why[2] == ["stuck 0.005 rad from the target for good (in its window, beyond the stuck tolerance)"]
    assert why[3] == ["overshoot 30 % > 20 %"]
    assert why[4] == ["diverges (unstable loop)"]
    assert why[5] == ["stuck 0.002 rad from the target, outside its 0.02 rad window, for good"]
    assert why[6] == ["settles in 0.9 s > 0.5 s", "|tau| reaches 3 > 2 N m"]
    assert why[7] == ["reaches its 0.02 rad window at 0.2 s but leaves it again (stick-slip around the target): "
                      "in it for good from 0.9 s > 0.5 s"]


def test_the_window_has_a_floor_and_stuck_follows_it():
    crit = Criteria(band=0.02, in_position=1e-3)
    band, stuck = crit.tolerances([1.0, -0.01, 0.001])
    assert band.tolist() == [0.02, 1e-3, 1e-3] and stuck.tolist() == band.tolist()
    assert Criteria().tolerances([1.0]) == (None, None)  # the metrics' own defaults


def test_a_study_of_the_verified_moves_judges_them_as_the_verification_did():
    """The study command of a GAINS.json runs the task's moves in its windows: the exact
    study of the verified inertias and moves gives each the verification's verdict and
    settling time (a slow design, so some moves fail and some pass)."""
    pr = TuneProblem("indri", TABLE1, [0.013, 0.052], moves=[0.01, 1.0]).resolve()
    gains = {"Kp": 74.5, "Kv": 14.3, "mu": 52.2}
    ver = verify(pr, gains, dense=False)
    t = ver.table
    assert t.passed.any() and not t.passed.all(), t[["J", "qr", "settling_time", "reason"]]
    signed = sorted(set(float(q) for q in t.qr))
    crit = replace(pr.criteria(sampled=False), max_sensitivity=None)  # Ms: the linear loop's, not a trajectory's
    assert np.allclose(crit.window(t.qr), t.window)
    study = Study(pr.make_scheme(gains), inertia=list(pr.inertias), samples=len(t), friction=pr.friction,
                  horizon=pr.verify_horizon, dt=1e-3, design="grid", simulator="exact", criteria=crit,
                  moves=signed, chunk_size=len(t))
    got = study.run(progress=False).table.round({"J": 12, "step": 12})
    both = t.assign(J=t.J.round(12), step=t.qr.round(12)).merge(got, on=["J", "step"], suffixes=("", "_study"))
    assert len(both) == len(t)
    assert (both.failed == ~both.passed).all(), both[["J", "step", "passed", "failed", "reason"]]
    ok = both.passed
    assert np.allclose(both.settling_time_study[ok], both.settling_time[ok], atol=2e-3)


def test_the_study_command_runs_the_files_moves_in_their_windows(tmp_path, capsys):
    import json

    from frictune.cli import main
    from frictune.model.schemes import Indri

    doc = Indri(900.0, 60.0, 50.0, Jhat=0.026).to_dict()
    doc["task"] = {"inertias": [0.013, 0.052], "step": 1.0, "moves": [0.01, 1.0], "directions": [1.0, -1.0],
                   "window_floor": 1e-3, "spec": {"settle": 0.5, "band": 0.02}}
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps(doc))
    out = tmp_path / "r.csv"
    assert main(["study", str(gains), "--samples", "8", "--horizon", "2", "--backend", "inprocess", "-q",
                 "--out", str(out)]) == 0
    assert "(at least 0.001 rad)" in capsys.readouterr().err
    df = pd.read_csv(out)
    assert df.step.tolist() == [0.01, -0.01, 1.0, -1.0] * 2
    assert np.allclose(df.band, np.maximum(0.02 * df.step.abs(), 1e-3))
    # a given list replaces the file's moves
    assert main(["study", str(gains), "--samples", "3", "--horizon", "2", "--backend", "inprocess", "-q",
                 "--step", "0.1,-0.1,0.5", "--out", str(tmp_path / "s.csv"), "--force"]) == 0
    assert pd.read_csv(tmp_path / "s.csv").step.tolist() == [0.1, -0.1, 0.5]


def test_the_frontier_judges_the_rest_of_the_spec_by_the_same_criteria():
    """A frontier design must meet everything but its own quantity: an Ms above the spec
    (or a failing variant run) is not left out with the settling time."""
    from types import SimpleNamespace

    from frictune.tune.strategies.frontier import _rest_passes

    pr = TuneProblem("indri", TABLE1, [0.026], moves=[1.0], spec=Spec(settle=0.05)).resolve()
    ver = verify(pr, {"Kp": 900.0, "Kv": 60.0, "mu": 50.0}, dense=False)
    tuner = SimpleNamespace(problem=pr)
    assert not ver.passed and (ver.table.settling_time > 0.05).all()  # too slow for its 0.05 s spec
    assert _rest_passes(ver, tuner, ("settle",)) and not _rest_passes(ver, tuner, ())
    ver.table["ms"] = 5.0
    assert not _rest_passes(ver, tuner, ("settle",))
    ver.table["ms"] = 1.2
    ver.table["variant_passed"], ver.table["variant_settling"] = False, np.nan  # never settles on the variant
    assert not _rest_passes(ver, tuner, ("settle",))


def test_reason_counts_groups_the_first_reason_of_each_failing_row_by_kind():
    from frictune.verification.verdict import reason_counts

    rows = ["hunting (stick-slip around the target beyond its 2 counts window)",
            "settles in 0.61 s > 0.5 s; sensitivity peak Ms 2.3 > 2",
            "", "hunting (stick-slip around the target beyond its 1 counts window)",
            "torque chatters after settling: 80 sign changes/s > 2", "settles in 0.7 s > 0.5 s"]
    assert reason_counts(rows) == "2 hunting, 2 too slow, 1 torque chatters after settling"
    assert reason_counts(["", ""]) == ""

