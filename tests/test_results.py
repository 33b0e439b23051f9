"""Result objects a user can read (issue 16): every fit and tuning result has a one-line
``repr`` with its key numbers, a ``report()`` (what ``str()`` prints) that contains them,
``to_pandas()`` with the documented columns and ``plot(path)`` that writes the figure."""

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from frictune.simulation.batch import simulate_batch
from frictune.verification.certificate import certify
from frictune.codegen.export import export_gains
from frictune.model.friction import TABLE1_J, Friction
from frictune.identify import fit_dynamic, fit_static, read_static
from frictune.identify.static import result as static_result_module
from frictune.identify.readers.synthetic import emps_like_record
from frictune.model.schemes import Indri, Plant
from frictune.simulation.simulate import simulate
from frictune.studies.study import Study
from frictune.tune import tune
from frictune.tune.strategies.frontier import Frontier, FrontierPoint

DATA = Path(__file__).resolve().parent.parent / "data"
TABLE1 = Friction.preset("table1")
INDRI = Indri(76.176, 14.436, 52.128, Jhat=0.026)
S16 = {"Ts": 1e-3, "counts": 65536, "resolution": None, "delay": 0, "velocity_filter": None, "observer": "exact"}


@pytest.fixture(scope="module")
def objs():
    """One of each result, computed for real (about 5 s: the tuning is 2 inertias)."""
    tuned = tune("indri", TABLE1, f"{0.5 * TABLE1_J}:{2 * TABLE1_J}:2", settle=0.5)
    ver = tuned.verification
    frontier = Frontier(settle=FrontierPoint(0.4321, dict(tuned.gains), [ver], passes_rest=True),
                        tau_max=FrontierPoint(None, None, []),
                        curve=pd.DataFrame({"tau_max": [2.5, 3.0], "settle": [0.61, np.nan], "nlp_settle": [0.6, 0.5],
                                            **{k: [v, v] for k, v in tuned.gains.items()}}))
    doc = {**INDRI.to_dict(), "friction": TABLE1.to_dict(),
           "task": {"inertias": [0.026], "step": 1.0, "directions": [1.0], "verify_horizon": 0.5,
                    "spec": {"final_error": 1e-3}, "sampling": S16}}
    return {
        "SimulationResult": simulate(INDRI, Plant(0.026, TABLE1), qr=1.0, horizon=1.0),
        "BatchResult": simulate_batch(INDRI, Plant(np.array([0.02, 0.026, 0.03]), TABLE1), qr=1.0, horizon=1.0,
                                      dt=1e-3),
        "StudyResult": Study(INDRI, inertia=(0.013, 0.052), samples=20, horizon=1.0).run(backend="inprocess",
                                                                                           progress=False),
        "StaticFit": fit_static(read_static(DATA / "table1_steady_state.csv")),
        "DynamicFit": fit_dynamic(emps_like_record(np.random.default_rng(0), n=1000)[0]),
        "Verification": ver,
        "TuneResult": tuned,
        "Certificate": tuned.certificates[0],
        "Frontier": frontier,
        "ExportResult": export_gains(doc),
    }


ALL = ["SimulationResult", "BatchResult", "StudyResult", "StaticFit", "DynamicFit", "Verification", "TuneResult",
       "Certificate", "Frontier", "ExportResult"]
PLOTS = ["SimulationResult", "BatchResult", "StudyResult", "StaticFit", "DynamicFit", "Verification", "TuneResult"]


@pytest.mark.parametrize("name", ALL)
def test_repr_is_one_short_line(objs, name):
    r = repr(objs[name])
    assert r.startswith(f"{name}(") and r.endswith(")"), r
    assert "\n" not in r and len(r) <= 200, (len(r), r)


@pytest.mark.parametrize("name", [n for n in ALL if n not in ("ExportResult", "TuneResult")])
def test_str_is_the_report(objs, name):
    o = objs[name]
    assert str(o) == o.report()


@pytest.mark.parametrize("name", PLOTS)
def test_plot_writes_the_figure(objs, name, tmp_path):
    path = tmp_path / f"{name}.png"
    objs[name].plot(path=path)
    assert path.stat().st_size > 10_000  # a drawn figure, not an empty canvas


def test_simulation_result(objs):
    r = objs["SimulationResult"]
    m = r.metrics()
    assert f"settles in {m.settling_time:.3g} s" in repr(r) and f"max |tau| {m.max_torque:.3g}" in repr(r)
    assert f"{m.max_torque:.4g} N m" in r.report() and r.info["label"] in r.report()
    assert {"q", "v", "tau", "e"} <= set(r.to_pandas().columns)


def test_batch_result(objs):
    r = objs["BatchResult"]
    m = r.metrics()
    assert "3 scenarios x 1001 samples" in repr(r) and "J 0.02-0.03" in repr(r)
    rep = r.report()
    assert f"stuck {int(m.stuck.sum())}" in rep and f"{m.max_torque.max():.4g}" in rep
    assert list(r.to_pandas().columns) == ["scenario", "t", "q", "v", "tau"]


def test_study_result(objs):
    r = objs["StudyResult"]
    fr = str(r.failure_rate())
    assert fr in repr(r) and fr in r.report() and "20 cases" in repr(r)
    assert {"J", "settling_time", "failed"} <= set(r.to_pandas().columns)


def test_static_fit(objs, monkeypatch):
    f = objs["StaticFit"]
    p = f.columns["positive"]
    assert f"Fs={p.value['Fs']:.4g}" in repr(f) and f"{f.data.n} points" in repr(f)
    assert f"{p.value['Fc']:.4g} +- {p.ci95['Fc']:.2g}" in f.report() and "Student t" in f.report()
    df = f.to_pandas()
    assert list(df.columns) == ["column", "parameter", "value", "stderr", "ci95_low", "ci95_high", "unit"]
    row = df.set_index(["column", "parameter"]).loc[("positive", "Fc")]
    assert row.ci95_high - row.value == pytest.approx(p.ci95["Fc"])
    # the old name still works, warns once per process
    monkeypatch.setattr(static_result_module, "_TO_FRAME_WARNED", False)
    with pytest.warns(DeprecationWarning, match="to_pandas"):
        pd.testing.assert_frame_equal(f.to_frame(), df)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f.to_frame()


def test_verification(objs):
    v = objs["Verification"]
    n_fail = int((~v.table.passed).sum())
    assert f"worst cost {v.worst_cost:.4g}" in repr(v) and f"{len(v.table)} scenarios, {n_fail} failed" in repr(v)
    assert v.summary() in v.report() and ("PASSED" if v.passed else "FAILED") in v.report()
    pd.testing.assert_frame_equal(v.to_pandas(), v.table)


def test_tune_result(objs):
    r = objs["TuneResult"]
    for k, g in r.gains.items():
        assert f"{k}={g:.4g}" in repr(r)
    rep = r.report()
    assert r.verification.report() in rep and rep.endswith("VERDICT: PASSED")
    assert str(r).splitlines()[-1] == "VERDICT: PASSED" and len(str(r).splitlines()) <= 25  # str: the summary
    assert set(r.to_pandas().loop) == {"continuous"}


def test_certificate():
    good = certify(INDRI, TABLE1, (0.013, 0.052))
    assert f"margin {good.margin:.3g}" in repr(good) and ": stable" in repr(good)
    assert good.report() == str(good)
    # continuous Indri loses stability for J above about Jhat (1 + mu Kv/Kp)(1 + Kv/mu) = 0.36
    bad = certify(INDRI, TABLE1, (0.013, 1.0))
    assert f"NOT stable at J={bad.where:.4g}" in repr(bad) and len(repr(bad)) <= 200
    df = bad.to_pandas()
    assert len(df) == 1 and not df.linear_stable[0] and df["where"][0] == pytest.approx(bad.where)
    assert df.pole_real[0] == pytest.approx(complex(bad.pole).real)


def test_frontier(objs):
    f = objs["Frontier"]
    assert "settle 0.432 s" in repr(f) and "tau_max: none found" in repr(f) and "curve of 2 points" in repr(f)
    rep = f.report()
    assert "0.4321 s" in rep and "no design meeting the rest" in rep and "0.61" in rep
    df = f.to_pandas()
    assert list(df.design) == ["settle", "tau_max", "curve", "curve"]
    assert df.settle[0] == 0.4321 and df.max_torque[0] == pytest.approx(objs["Verification"].table.max_torque.max())
    assert list(df.tau_limit[2:]) == [2.5, 3.0] and list(df.passes_rest) == [True, False, True, False]
    hold = Frontier(hold={"final_error": 2e-3, "band": 0.03, "settle_in_band": 0.7, "final_error_gains": {"Kp": 1.0}})
    assert repr(hold) == "Frontier(holds |final error| <= 0.002 rad, band 3 %, settle 0.7 s)"
    assert hold.to_pandas().final_error[0] == 2e-3 and hold.to_pandas().settle[0] == 0.7


def test_export_result(objs):
    e = objs["ExportResult"]
    assert f"{len(e.files)} files" in repr(e) and f"{len(e.vectors)} test-vector samples" in repr(e)
