"""Result objects a user can read (issue 16): every fit and tuning result has a one-line
``repr`` with its key numbers, a ``report()`` whose numbers are the right ones (each
checked against a computation of its own from the raw trajectories, tables or data),
``to_pandas()`` with the documented columns and ``plot(path)`` that writes the figure."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from scipy.optimize import brentq

from frictune.simulation.batch import simulate_batch
from frictune.verification.certificate import certify
from frictune.codegen.export import export_gains
from frictune.model.friction import TABLE1_J, Friction
from frictune.identify import fit_dynamic, fit_static, read_static
from frictune.identify.readers.synthetic import emps_like_record
from frictune.model.schemes import Indri, Plant
from frictune.simulation.simulate import simulate
from frictune.studies.results import StudyResult
from frictune.studies.study import Study
from frictune.tune import tune
from frictune.tune.strategies.frontier import Frontier, FrontierPoint

DATA = Path(__file__).resolve().parent.parent / "data"
TABLE1 = Friction.preset("table1")
INDRI = Indri(76.176, 14.436, 52.128, Jhat=0.026)
S16 = {"Ts": 1e-3, "counts": 65536, "resolution": None, "delay": 0, "velocity_filter": None, "observer": "exact"}


@pytest.fixture(scope="module")
def objs():
    """One of each result, computed for real (the tuning is 2 inertias, to keep it short)."""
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
PLOTS = ["SimulationResult", "BatchResult", "StudyResult", "StaticFit", "DynamicFit", "Verification", "TuneResult",
         "Certificate", "Frontier"]
#: the results of issue 21's protocol (the export's files are its output, not a table)
PROTOCOL = [n for n in ALL if n != "ExportResult"]


@pytest.mark.parametrize("name", PROTOCOL)
def test_every_result_has_the_protocol(objs, name):
    """repr, report(), to_dict(), to_pandas(), plot(); the dict is JSON-ready and the table a DataFrame."""
    import json

    from frictune.outputs import to_jsonable

    o = objs[name]
    assert isinstance(o.report(), str) and o.report()
    assert isinstance(o.to_pandas(), pd.DataFrame) and len(o.to_pandas())
    json.dumps(to_jsonable(o.to_dict()))
    assert callable(o.plot)


@pytest.mark.parametrize("name", ALL)
def test_repr_is_one_short_line(objs, name):
    r = repr(objs[name])
    assert r.startswith(f"{name}(") and r.endswith(")"), r
    assert "\n" not in r and len(r) <= 200, (len(r), r)


@pytest.mark.parametrize("name", PLOTS)
def test_plot_writes_the_figure(objs, name, tmp_path):
    path = tmp_path / f"{name}.png"
    objs[name].plot(path=path)
    assert path.stat().st_size > 10_000  # a drawn figure, not an empty canvas


def _settling(t, q, qr, band):
    """First time after which |q - qr| <= band until the end (the metric's definition)."""
    outside = np.flatnonzero(np.abs(q - qr) > band)
    return t[0] if outside.size == 0 else t[outside[-1] + 1] - t[0]


def test_simulation_result(objs):
    """Its numbers, recomputed from the trajectory: the settling time from the 2 % band, the
    largest torque, the final error."""
    r = objs["SimulationResult"]
    ts, tau, e = _settling(r.t, r.q, r.qr, 0.02 * abs(r.qr - r.q0)), np.abs(r.tau).max(), r.q[-1] - r.qr
    assert f"settles in {ts:.3g} s" in repr(r) and f"max |tau| {tau:.3g}" in repr(r)
    rep = r.report()
    assert r.info["label"] in rep and f"{ts:.3g} s (band 0.02 rad)" in rep
    assert f"max |tau|          {tau:.4g} N m" in rep and f"final error        {e:.3e} rad" in rep
    df = r.to_pandas()
    assert {"q", "v", "tau", "e"} <= set(df.columns)
    np.testing.assert_array_equal(df["e"].to_numpy(), r.q - r.qr)


def test_batch_result(objs):
    """The spread of the metrics over the scenarios, recomputed from the trajectories."""
    r = objs["BatchResult"]
    assert "3 scenarios x 1001 samples" in repr(r) and "J 0.02-0.03" in repr(r)
    rep = r.report()
    tau = np.abs(r.tau).max(axis=1)
    ts = [_settling(r.t, q, qr, 0.02 * abs(qr - q0)) for q, qr, q0 in zip(r.q, r.qr, r.q0)]
    def row(label):  # the min, median, max the report prints for one metric
        line = next(ln for ln in rep.splitlines() if ln.startswith(label))
        return [float(x) for x in line[len(label):].split()]

    assert row("max |tau| [N m]") == pytest.approx([tau.min(), np.median(tau), tau.max()], rel=5e-4)
    assert row("settling time [s]") == pytest.approx([min(ts), np.median(ts), max(ts)], rel=5e-4)
    df = r.to_pandas()
    assert list(df.columns) == ["scenario", "t", "q", "v", "tau"] and len(df) == r.q.size
    np.testing.assert_array_equal(df.loc[df.scenario == 2, "tau"].to_numpy(), r.tau[2])


def _wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson's score interval of a binomial proportion, from its formula."""
    z, p = stats.norm.ppf(0.5 + confidence / 2), k / n
    centre, half = p + z * z / (2 * n), z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - half) / (1 + z * z / n), (centre + half) / (1 + z * z / n)


def test_study_result(objs):
    """The failure count and its Wilson interval, from the table's ``failed`` column."""
    r = objs["StudyResult"]
    k, n = int(r.table.failed.sum()), len(r.table)
    lo, hi = _wilson(k, n)
    said = f"{100 * k / n:.3g} % ({k} of {n}; 95 % Wilson CI {100 * lo:.3g}-{100 * hi:.3g} %)"
    assert said in repr(r) and said in r.report() and f"{n} cases" in repr(r)
    assert {"J", "settling_time", "failed"} <= set(r.to_pandas().columns)


@pytest.mark.parametrize("k, n", [(0, 20), (7, 40), (13, 13)])
def test_failure_rate_is_wilsons_and_clopper_pearsons(k, n):
    res = StudyResult(pd.DataFrame({"failed": [True] * k + [False] * (n - k)}))
    fr = res.failure_rate()
    assert (fr.failures, fr.n, fr.rate) == (k, n, k / n)
    assert (fr.low, fr.high) == pytest.approx(_wilson(k, n), abs=1e-12)
    exact = res.failure_rate(0.9, "exact")  # Clopper-Pearson from the beta quantiles
    lo = 0.0 if k == 0 else stats.beta.ppf(0.05, k, n - k + 1)
    hi = 1.0 if k == n else stats.beta.ppf(0.95, k + 1, n - k)
    assert (exact.low, exact.high) == pytest.approx((lo, hi), abs=1e-9)


def test_static_fit(objs):
    """The report's half-widths are Student's t at the residual degrees of freedom (25
    points a side, 4 free parameters) times the standard errors; the table's intervals
    are value -+ that half-width."""
    f = objs["StaticFit"]
    p = f.columns["positive"]
    assert f"Fs={p.value['Fs']:.4g}" in repr(f) and f"{f.data.n} points" in repr(f)
    t = stats.t.ppf(0.975, 25 - 4)
    for k in ("Fs", "Fc", "vs", "B"):
        assert f"{p.value[k]:.4g} +- {t * p.stderr[k]:.2g}" in f.report(), k
    df = f.to_pandas()
    assert list(df.columns) == ["column", "parameter", "value", "stderr", "ci95_low", "ci95_high", "unit"]
    row = df.set_index(["column", "parameter"]).loc[("positive", "Fc")]
    assert (row.ci95_low, row.ci95_high) == pytest.approx((row.value - t * row.stderr, row.value + t * row.stderr))
    assert row.unit == "N m" and row.value == p.value["Fc"]


def test_verification(objs):
    """Each row of the table holds the metrics of its own simulated response: recomputed
    here from that response's trajectory."""
    v = objs["Verification"]
    n_fail = int((~v.table.passed).sum())
    assert f"worst cost {v.worst_cost:.4g}" in repr(v) and f"{len(v.table)} scenarios, {n_fail} failed" in repr(v)
    assert v.summary() in v.report() and ("PASSED" if v.passed else "FAILED") in v.report()
    df = v.to_pandas()
    assert len(df) == len(v.results) >= 4 and set(df.J) == set(v.table.J)
    for row, res in zip(df.itertuples(), v.results):
        assert row.qr == res.qr and row.max_torque == pytest.approx(np.abs(res.tau).max(), rel=1e-12)
        assert row.final_error == pytest.approx(res.q[-1] - res.qr, rel=1e-12)
        assert row.settling_time == pytest.approx(_settling(res.t, res.q, res.qr, row.window), rel=1e-12)
        assert row.window == pytest.approx(max(0.02 * abs(res.qr), 0.1 * df.move.min()), rel=1e-12)
    assert f"max |tau| {max(np.abs(r.tau).max() for r in v.results):.3g} N m" in v.summary()


def test_tune_result(objs):
    r = objs["TuneResult"]
    for k, g in r.gains.items():
        assert f"{k}={g:.4g}" in repr(r)
    rep = r.report()
    assert r.verification.report() in rep and rep.endswith("VERDICT: PASSED")
    assert str(r).splitlines()[-1] == "VERDICT: PASSED" and len(str(r).splitlines()) <= 25  # str: the summary
    assert set(r.to_pandas().loop) == {"continuous"}


def _routh_boundary(sch, B):
    """The J above which continuous Indri with viscous B is unstable: Routh-Hurwitz
    a2 a1 = a0 of s^3 + (rho (Kv + mu) + B/J) s^2 + rho (Kp + mu Kv) s + rho mu Kp,
    rho = Jhat/J (docs/design.md, "Indri: PD + disturbance observer")."""
    def a2a1_minus_a0(J):
        rho = sch.Jhat / J
        return (rho * (sch.Kv + sch.mu) + B / J) * rho * (sch.Kp + sch.mu * sch.Kv) - rho * sch.mu * sch.Kp
    return brentq(a2a1_minus_a0, sch.Jhat, 100 * sch.Jhat, xtol=1e-14)


def test_certificate():
    good = certify(INDRI, TABLE1, (0.013, 0.052))
    assert f"margin {good.margin:.3g}" in repr(good) and ": stable" in repr(good)
    assert good.report().startswith("linear loop certified stable for all J in [0.013, 0.052] (continuous)")
    # the loop crosses into instability where Routh's condition says, with the plant's mean B
    bad = certify(INDRI, TABLE1, (0.013, 1.0))
    J_star = _routh_boundary(INDRI, 0.5 * (TABLE1.positive.B + TABLE1.negative.B))
    assert bad.crossings == pytest.approx((J_star,), rel=1e-9) and J_star < bad.where <= 1.0
    assert f"NOT stable for all J in [0.013, 1] (continuous): unstable at J = {bad.where:.4g}" in bad.report()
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
    hold = Frontier(hold={"in_position": 2.1e-3, "final_error": 2e-3, "move": 0.01, "settle_in_band": 0.7,
                          "final_error_gains": {"Kp": 1.0}})
    assert repr(hold) == "Frontier(holds a 0.0021 rad window, settle 0.7 s)"
    h = hold.to_pandas()
    assert h.final_error[0] == 2e-3 and h.in_position[0] == 2.1e-3 and h.settle[0] == 0.7
    assert "--in-position 0.0021" in hold.message(objs["TuneResult"].problem, "every move")
    # the plot puts each design where the verification measured it
    curve, point = f.plot().axes[0].lines[:2]
    assert list(curve.get_xdata()) == [2.5, 3.0] and list(curve.get_ydata())[0] == 0.61
    assert list(point.get_xdata()) == [pytest.approx(df.max_torque[0])] and list(point.get_ydata()) == [0.4321]


def test_export_result(objs):
    e = objs["ExportResult"]
    assert f"{len(e.files)} files" in repr(e) and f"{len(e.vectors)} test-vector samples" in repr(e)



def _run(e_tail, v_tail, tau_tail, qr=1e-3, T=10.0, n=2001):
    """A constructed 1 mrad move: a ramp into the target over the first second, then the
    given error, velocity and torque (arrays over the samples from t = 1 s) to the end."""
    from frictune.simulation.results import SimulationResult

    t = np.linspace(0.0, T, n)
    late = t >= 1.0
    q, v, tau = qr * t, np.full(n, qr), np.full(n, 0.1)
    q[late], v[late], tau[late] = qr + e_tail(t[late]), v_tail(t[late]), tau_tail(t[late])
    return SimulationResult(t, q, v, tau, np.zeros((n, 1)), qr, 0.0)


def test_finding_names_what_the_run_ends_in():
    zero = np.zeros_like
    held = _run(zero, zero, lambda t: np.full_like(t, 0.05))
    assert held.finding().startswith("in position for good from 0.985 s") and "at rest from 1 s" in held.finding()
    # inside the window, slipping by 1e-9 rad every 0.1 s to the end while the torque
    # toggles: the last pause, a few samples long, is no rest (fails if any final pause counts)
    def slips(t):  # moving at t = 1.05, 1.15, ..., 9.95 s
        r = (t - 0.95) % 0.1
        return np.where(np.isclose(r, 0.0) | np.isclose(r, 0.1), 1e-6, 0.0)

    toggling = _run(lambda t: 1e-9 * np.round(10 * (t - 0.95)), slips,
                    lambda t: 0.5 * np.sign(np.sin(2 * np.pi * 6 * t + 0.1)))
    assert toggling.rest_from() is not None and not toggling.metrics(band=2e-5).at_rest
    f = toggling.finding()
    assert "still moving at the end of the run (the torque reverses 12 times a second)" in f, f
    stuck = _run(lambda t: np.full_like(t, -5e-4), zero, lambda t: np.full_like(t, 0.2))
    assert stuck.finding(window=1e-4).startswith("stuck 0.0005 rad from the target"), stuck.finding(window=1e-4)


def test_tuned_gains_are_parameters_with_the_bounds_searched(objs):
    t = objs["TuneResult"]
    ps = t.params
    assert ps.valuesdict() == t.gains
    assert {p.name: (p.lo, p.hi) for p in ps} == t.problem.bounds
    assert ps.report("Gains") in t.report() and "bounds [" in ps.report()
