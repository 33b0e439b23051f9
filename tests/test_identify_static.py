"""Static friction identification (issue 3): every number is checked against something
independent: the parameters the data were generated with, an independent
scipy.optimize.least_squares fit, numpy's linear least squares, or published values."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from scipy.optimize import least_squares

from frictune.cli import main
from frictune.data import make_table1_data as t1
from frictune.model.friction import Friction, load_friction
from frictune.identify import StaticData, fit_static, read_emps, read_static

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "data"
DRIVES = DATA / "screw_drives"
NOMINAL = 9.84e-3  # N m, Maxon motor of the screw-drive data (docs/data.md)
TABLE1 = Friction.preset("table1")
ROWS = ("Fs", "Fc", "vs", "B")
TABLE_ROWS = ("beta",) + ROWS


def _table1_points(noise=0.0, seed=0, beta=1.0, speeds=t1.SPEEDS):
    f = TABLE1 if beta == 1.0 else Friction(
        {**TABLE1.positive.to_dict(), "beta": beta}, {**TABLE1.negative.to_dict(), "beta": beta})
    v, tau = t1.make(seed=seed, noise_std=noise, speeds=speeds, friction=f)
    return StaticData(v, tau, source="generated"), f


# ------------------------------------------------------------------ Table 1 recovery
def _scipy_half_widths(v, tau, sign, side, beta_free):
    """95 % half-widths of one side's parameters from scipy: least_squares from the truth,
    its 3-point finite-difference Jacobian J at the optimum, covariance s^2 (J^T J)^-1 with
    s^2 = SSR/(n - p), Student t at n - p (Fs = Fc + dF: the variance of the sum)."""
    m = np.sign(v) == sign
    a, y = np.abs(v[m]), sign * tau[m]  # the side's curve: Fc + dF exp(-(|v|/vs)^beta) + B |v|

    def res(p):
        return y - (p[0] + p[1] * np.exp(-(a / p[2]) ** (p[4] if beta_free else 1.0)) + p[3] * a)

    x0 = [side.Fc, side.Fs - side.Fc, side.vs, side.B] + ([side.beta] if beta_free else [])
    sol = least_squares(res, x0, jac="3-point", xtol=1e-15, ftol=1e-15, gtol=1e-15, x_scale="jac")
    n, k = sol.jac.shape
    cov = 2 * sol.cost / (n - k) * np.linalg.inv(sol.jac.T @ sol.jac)
    rows = {"Fc": [1, 0, 0, 0, 0], "Fs": [1, 1, 0, 0, 0], "vs": [0, 0, 1, 0, 0], "B": [0, 0, 0, 1, 0],
            "beta": [0, 0, 0, 0, 1]}
    t = stats.t.ppf(0.975, n - k)
    return {name: t * np.sqrt(np.array(w[:k]) @ cov @ np.array(w[:k])) for name, w in rows.items()
            if name != "beta" or beta_free}


@pytest.mark.parametrize("beta", [1.0, None], ids=["beta=1", "beta-free"])
def test_table1_within_95_percent_interval(beta):
    """The generating values lie inside the 95 % intervals, and the intervals are the
    Gauss-Newton ones: equal to scipy's (_scipy_half_widths) to 1e-6. The two agree to
    about 4e-9 (same optimum to the solvers' tolerances, a finite-difference Jacobian good
    to about 1e-8), while a change of method moves them by percent (the normal quantile
    instead of Student's t: 6 %; one residual variance pooled over both sides: 13 % on q'>0)."""
    data = read_static(DATA / "table1_steady_state.csv")
    fit = fit_static(data, beta=beta)
    for col, sign, side in (("positive", 1, TABLE1.positive), ("negative", -1, TABLE1.negative)):
        c = fit.columns[col]
        halves = _scipy_half_widths(data.velocity, data.torque, sign, side, beta is None)
        assert set(halves) == set(ROWS + (("beta",) if beta is None else ()))
        for k, ref in halves.items():
            true, est, half = float(getattr(side, k)), c.value[k], c.ci95[k]
            assert abs(est - true) <= half, f"{col}.{k}: {est:.5g} +- {half:.2g} misses {true}"
            assert half == pytest.approx(ref, rel=1e-6), f"{col}.{k}: +-{half:.6g}, scipy +-{ref:.6g}"
            p = fit.params(col)[k]  # the parameter type carries the same interval
            assert p.vary and p.ci95 == pytest.approx((est - ref, est + ref), rel=1e-6)
        assert ("beta" in fit.params(col)) and fit.params(col)["beta"].vary == (beta is None)


def test_shipped_table1_csv_is_reproducible():
    v, tau = t1.make()
    got = np.loadtxt(DATA / "table1_steady_state.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(got[:, 0], v, atol=1e-6)
    np.testing.assert_allclose(got[:, 1], tau, atol=1e-6)


def test_interval_coverage_over_replicates():
    """The 95 % intervals cover the true value in about 95 % of noisy replicates."""
    hits, n = {k: 0 for k in ROWS}, 40
    for seed in range(n):
        fit = fit_static(_table1_points(noise=t1.NOISE_STD, seed=seed)[0])
        c = fit.columns["positive"]
        for k in ROWS:
            hits[k] += abs(c.value[k] - float(getattr(TABLE1.positive, k))) <= c.ci95[k]
    for k, h in hits.items():
        assert 0.82 <= h / n <= 1.0, f"{k}: coverage {h}/{n}"


@pytest.mark.parametrize("beta_true,beta_fit", [(1.0, 1.0), (1.0, None), (2.0, None)],
                         ids=["beta1-fixed", "beta1-free", "beta2-free"])
def test_noise_free_recovery_six_digits(beta_true, beta_fit):
    data, truth = _table1_points(beta=beta_true)
    f = fit_static(data, beta=beta_fit).friction
    for side in ("positive", "negative"):
        for k in ROWS + ("beta",):
            est, true = float(getattr(getattr(f, side), k)), float(getattr(getattr(truth, side), k))
            assert est == pytest.approx(true, rel=5e-7), f"{side}.{k}"


def test_noise_free_recovery_with_offset_symmetric():
    truth = Friction.preset("table1-symmetric")
    v = np.concatenate([t1.SPEEDS, -t1.SPEEDS])
    fit = fit_static(StaticData(v, truth.sliding(v) + 0.05), offset=True)
    s = fit.symmetric_friction
    for k in ROWS:
        assert float(getattr(s.positive, k)) == pytest.approx(float(getattr(truth.positive, k)), rel=5e-7)
    assert float(s.offset) == pytest.approx(0.05, rel=5e-7)


# ------------------------------------------------------------------ scipy cross-check
def _np_model(p, v):
    """The asymmetric Stribeck model written again in numpy, p = 5 values per side."""
    out = np.empty_like(v)
    for sign, q in ((1, p[:5]), (-1, p[5:])):
        fc, dF, vs, beta, B = q
        m = np.sign(v) == sign
        out[m] = sign * (fc + dF * np.exp(-(np.abs(v[m]) / vs) ** beta)) + B * v[m]
    return out


def _scipy_fit(v, tau, beta_free, starts=None):
    """Independent model and solver (scipy's trust-region reflective): best cost over starts.

    Default start: the true Table 1 values; otherwise a list of 10-vectors (Fc, dF, vs, beta, B per side).
    """
    truth = [TABLE1.positive.Fc, TABLE1.positive.Fs - TABLE1.positive.Fc, TABLE1.positive.vs, 1.0,
             TABLE1.positive.B, TABLE1.negative.Fc, TABLE1.negative.Fs - TABLE1.negative.Fc,
             TABLE1.negative.vs, 1.0, TABLE1.negative.B]
    free = np.array([True, True, True, beta_free, True] * 2)
    lb = np.array([0, 0, 1e-6, 0.2, 0] * 2)[free]
    ub = np.array([np.inf, np.inf, np.inf, 5, np.inf] * 2)[free]
    best = np.inf
    for x0 in starts or [truth]:
        x0 = np.asarray(x0, dtype=float)

        def res(z):
            p = x0.copy()
            p[free] = z
            return tau - _np_model(p, v)

        sol = least_squares(res, np.clip(x0[free], lb, ub), bounds=(lb, ub), xtol=1e-15, ftol=1e-15, gtol=1e-15,
                            x_scale="jac")
        best = min(best, sol.cost)
    return best


def _grid_starts(v, tau):
    """Naive starts independent of frictune's: per side mean level, 10 % rise, vs on a grid, B = 0."""
    fp, fn = np.mean(tau[v > 0]), -np.mean(tau[v < 0])
    return [[fp, 0.1 * fp, vs, 1.0, 0.0, fn, 0.1 * fn, vs, 1.0, 0.0]
            for vs in np.geomspace(np.min(np.abs(v)), np.max(np.abs(v)), 8)]


@pytest.mark.parametrize("beta", [1.0, None], ids=["beta=1", "beta-free"])
def test_same_optimum_as_scipy_least_squares(beta):
    data = read_static(DATA / "table1_steady_state.csv")
    fit = fit_static(data, beta=beta)
    ref = _scipy_fit(data.velocity, data.torque, beta_free=beta is None)
    assert fit.cost == pytest.approx(ref, rel=1e-6)
    assert fit.cost <= ref * (1 + 1e-9), "CasADi optimum worse than scipy's"


@pytest.mark.parametrize("source", ["table1", "drive3"])
def test_newton_and_ipopt_fallback_reach_the_same_optimum(source, monkeypatch):
    """The bounded Newton iteration and IPOPT (its fallback) find the same optimum."""
    from frictune.identify.static import solver as static_solver  # where _solve looks up _newton and _ipopt

    data = read_static(DATA / "table1_steady_state.csv") if source == "table1" else \
        read_static(DRIVES / "driveNo3", nominal_torque=NOMINAL)
    fit = fit_static(data, beta=None)
    assert fit.solutions["asymmetric"].status in static_solver.CONVERGED
    used, real = [], static_solver._ipopt
    monkeypatch.setattr(static_solver, "_newton", lambda fgh, cost, x0, *a, **k: (x0, "Maximum_Iterations_Exceeded"))
    monkeypatch.setattr(static_solver, "_ipopt", lambda *a: used.append(a) or real(*a))
    ipopt = fit_static(data, beta=None)
    assert used and ipopt.solutions["asymmetric"].status in static_solver.CONVERGED
    for which in ("asymmetric", "symmetric"):
        a, b = fit.solutions[which].cost, ipopt.solutions[which].cost
        assert a == pytest.approx(b, rel=1e-9) and a <= b * (1 + 1e-9), which
    if source == "table1":  # well determined: the same numbers in the table (drive3 has flat directions)
        for col in ("positive", "negative", "symmetric"):
            for k in TABLE_ROWS:
                assert fit.columns[col].value[k] == pytest.approx(ipopt.columns[col].value[k], rel=1e-6), (col, k)
                assert fit.columns[col].ci95[k] == pytest.approx(ipopt.columns[col].ci95[k], rel=1e-4), (col, k)


# ------------------------------------------------------------------ real data
@pytest.mark.parametrize("drive", [1, 2, 3])
def test_screw_drives_fit_without_editing(drive, tmp_path):
    data = read_static(DRIVES / f"driveNo{drive}", nominal_torque=NOMINAL)
    assert data.n == len(list((DRIVES / f"driveNo{drive}").glob("*.csv")))
    fit = fit_static(data)
    for col in ("positive", "negative"):
        c = fit.columns[col]
        # the per-run means scatter far less about the fit than the samples within a run
        assert c.rmse < 0.5 * np.median(data.scatter)
    # asymmetric: the two Coulomb levels differ by far more than their intervals
    p, n = fit.columns["positive"], fit.columns["negative"]
    assert abs(p.value["Fc"] - n.value["Fc"]) > p.ci95["Fc"] + n.ci95["Fc"] or drive == 2
    fit.plot(tmp_path / "fit.png")
    assert (tmp_path / "fit.png").stat().st_size > 10_000
    # never a worse optimum than an independent multistart scipy fit of the same model
    ref = _scipy_fit(data.velocity, data.torque, False, _grid_starts(data.velocity, data.torque))
    assert fit.cost <= ref * (1 + 1e-8), (fit.cost, ref)


def test_drive3_one_sided_stribeck_dip():
    fit = fit_static(read_static(DRIVES / "driveNo3", nominal_torque=NOMINAL))
    p, n = fit.columns["positive"], fit.columns["negative"]
    rise_p = p.value["Fs"] - p.value["Fc"]
    assert rise_p > 0.3 * p.value["Fc"] and rise_p > 3 * p.stderr["Fs"]
    assert n.value["Fs"] - n.value["Fc"] < 0.02 * n.value["Fc"]
    assert any("q'<0: Fs = Fc" in w for w in fit.warnings)
    # the asymmetric fit explains the data far better than the symmetric one
    assert max(p.rmse, n.rmse) < 0.2 * fit.columns["symmetric"].rmse


def test_epos_reader_drops_glitches_and_signs():
    f = DRIVES / "driveNo3" / "1.csv"  # first sample hand-marked '-1200,,was -8.9' (% of nominal)
    d = read_static(f, nominal_torque=NOMINAL)
    assert d.n == 1 and -0.1e-2 < d.torque[0] < 0 and d.velocity[0] < 0
    neg = read_static(f, nominal_torque=NOMINAL, negate=True)
    assert neg.torque[0] == pytest.approx(-d.torque[0]) and neg.velocity[0] == pytest.approx(-d.velocity[0])
    allp = read_static(f, nominal_torque=NOMINAL, reduce="all")
    assert allp.n > 400 and np.mean(allp.torque) == pytest.approx(d.torque[0])
    assert d.velocity[0] == pytest.approx(-1 * 2 * np.pi / 60, rel=0.15)  # 1 rpm run, recorded sign


def test_emps_plateaus_against_published_reference():
    """EMPS (Janot et al. 2019): symmetric Fc 20.3935 N, Fv 203.5034 N s/m, offset -3.1648 N."""
    data = read_emps()
    assert data.n >= 24 and set(np.round(np.abs(data.velocity), 3)) == {0.042, 0.083, 0.125}
    fit = fit_static(data, model="coulomb-viscous", offset=True)
    c, off = fit.columns["symmetric"], fit.offset["symmetric"]["value"]
    # independent: the same symmetric model is linear, numpy's least squares must agree
    X = np.c_[data.velocity, np.sign(data.velocity), np.ones(data.n)]
    fv, fc, o = np.linalg.lstsq(X, data.torque, rcond=None)[0]
    assert (c.value["B"], c.value["Fc"], off) == pytest.approx((fv, fc, o), rel=1e-6)
    assert abs(off - (-3.1648)) < 0.5
    # the plateaus' estimator is 6-7 % off the reference (docs/performance.md, "figures behind the tests"; the five-percent fit:
    # test_emps_within_five_percent)
    assert c.value["Fc"] == pytest.approx(20.3935, rel=0.08)
    assert c.value["B"] == pytest.approx(203.5034, rel=0.08)


def _emps_signals(cutoff_hz=20.0):
    from scipy.io import loadmat
    from scipy.signal import butter, filtfilt

    d = loadmat(str(DATA / "emps" / "DATA_EMPS.mat"))
    qm, qg = d["qm"].ravel(), d["qg"].ravel()
    dt = float(np.median(np.diff(d["t"].ravel())))
    force = d["vir"].ravel() * float(d["gtau"][0, 0])
    b, a = butter(4, 2 * cutoff_hz * dt)
    v = np.gradient(filtfilt(b, a, qm), dt)
    return dt, qg, v, np.gradient(v, dt), force, (b, a)


def test_emps_reference_is_a_whole_record_estimate_the_plateaus_disagree_with():
    """Why the 5 % target on the plateaus is missed (issue 3): the data, not the fit.

    Two independent computations, neither using frictune's plateau detection or fit:
    (1) the PDF's own method, inverse-model least squares over the whole record
    (M a + Fv v + Fc sign v + offset), reproduces the reference values; (2) the plateaus
    taken where the *reference* velocity qg' is constant (32 of them, exact from qg), with
    any settling time from 0.05 to 0.25 s, give Fv and Fc more than 5 % off under the same
    symmetric model, because the steady friction is asymmetric (slopes ~155 vs ~230 N s/m)."""
    from scipy.signal import filtfilt

    dt, qg, v, acc, force, (b, a) = _emps_signals()
    keep = slice(100, -100)  # filter edge transients
    X = np.c_[acc, v, np.sign(v), np.ones_like(v)][keep]
    M, fv, fc, off = np.linalg.lstsq(X, filtfilt(b, a, force)[keep], rcond=None)[0]
    assert M == pytest.approx(95.11, rel=0.02) and fv == pytest.approx(203.5034, rel=0.02)
    assert fc == pytest.approx(20.3935, rel=0.02) and off == pytest.approx(-3.1648, abs=0.05)

    vg = np.gradient(qg, dt)
    flat = (np.abs(np.gradient(vg, dt)) < 1e-6) & (np.abs(vg) > 1e-3)
    edges = np.flatnonzero(np.diff(np.r_[0, flat.astype(int), 0]))
    assert len(edges) // 2 == 32
    for settle in (0.05, 0.1, 0.15, 0.2, 0.25):
        k = int(round(settle / dt))
        pts = [(v[s + k:e].mean(), force[s + k:e].mean()) for s, e in zip(edges[::2], edges[1::2]) if e - s - k >= 50]
        V, F = np.array(pts).T
        fv_p, fc_p, _ = np.linalg.lstsq(np.c_[V, np.sign(V), np.ones_like(V)], F, rcond=None)[0]
        assert fv_p < 0.95 * 203.5034 and fc_p > 1.05 * 20.3935, settle
        pos, neg = V > 0, V < 0
        slope_pos = np.polyfit(V[pos], F[pos], 1)[0]
        slope_neg = np.polyfit(V[neg], F[neg], 1)[0]
        assert slope_neg > 1.3 * slope_pos  # asymmetric: one symmetric Fv cannot fit both


@pytest.mark.xfail(strict=True, reason="steady plateaus alone give Fc 21.8 N (+6.7 %) and Fv 191 N s/m (-5.9 %): "
                   "the reference is a whole-record inverse-model estimate of a symmetric model the asymmetric "
                   "steady friction does not follow (see the test above)")
def test_emps_within_five_percent():
    fit = fit_static(read_emps(), model="coulomb-viscous", offset=True)
    c = fit.columns["symmetric"]
    assert c.value["Fc"] == pytest.approx(20.3935, rel=0.05)
    assert c.value["B"] == pytest.approx(203.5034, rel=0.05)


# ------------------------------------------------------------------ CSV reading
def test_column_detection_and_units(tmp_path):
    v, tau = t1.make()
    p = tmp_path / "rpm.csv"
    rows = [f"{a * 60 / (2 * np.pi):.9f};{b * 1e3:.9f};x" for a, b in zip(v, tau)]
    p.write_text("qd [rpm];tau [mN m];comment\n" + "\n".join(rows) + "\n")
    d = read_static(p)
    np.testing.assert_allclose(d.velocity, v, rtol=1e-8)
    np.testing.assert_allclose(d.torque, tau, rtol=1e-8, atol=1e-11)
    q = tmp_path / "percent.csv"
    q.write_text("speed,effort\n" + "\n".join(f"{a:.9f},{b / 0.5 * 100:.9f}" for a, b in zip(v, tau)) + "\n")
    d2 = read_static(q, torque_unit="%", nominal_torque=0.5)
    np.testing.assert_allclose(d2.torque, tau, rtol=1e-8, atol=1e-11)


# ------------------------------------------------------------------ CLI
def test_cli_writes_json_csv_plot_that_load_back(tmp_path, capsys):
    out, csv, png = tmp_path / "f.json", tmp_path / "f.csv", tmp_path / "f.png"
    rc = main(["identify", "static", str(DATA / "table1_steady_state.csv"), "--out", str(out), "--table", str(csv),
               "--plot", str(png)])
    text = capsys.readouterr().out
    assert rc == 0 and "q'>0" in text and "symmetric" in text and "RMSE" in text
    f = load_friction(out)
    d = json.loads(out.read_text())
    assert {"positive", "negative", "offset", "symmetric", "stderr", "ci95", "fit", "units"} <= set(d)
    assert f.positive.Fs == pytest.approx(d["positive"]["Fs"]) and d["stderr"]["positive"]["Fs"] > 0
    assert d["fit"]["columns"]["positive"]["n"] == 25
    assert "Fs" in csv.read_text() and png.stat().st_size > 10_000
    # existing file, no --force: exit 2, file unchanged
    before = out.read_text()
    assert main(["identify", "static", str(DATA / "table1_steady_state.csv"), "--out", str(out)]) == 2
    assert out.read_text() == before


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


_GOOD = "\n".join(f"{a},{b}" for a, b in zip(*t1.make()))
_POS = "\n".join(f"{a},{b}" for a, b in zip(*t1.make()) if a > 0)
BAD = {
    "empty file": ("", []),
    "header only": ("velocity,torque\n", []),
    "missing column": ("velocity,current\n" + _GOOD, []),
    "misnamed column": ("velocity,torque\n" + _GOOD, ["--torque-col", "trq"]),
    "non-numeric cell": ("velocity,torque\n" + _GOOD + "\n0.5,abc\n", []),
    "empty cell": ("velocity,torque\n0.1,\n" + _GOOD, []),
    "NaN": ("velocity,torque\n0.1,nan\n" + _GOOD, []),
    "inf": ("velocity,torque\ninf,0.4\n" + _GOOD, []),
    "all one sign": ("velocity,torque\n" + _POS, []),
    "too few points on a side": ("velocity,torque\n" + _POS + "\n-0.1,-0.5\n-0.2,-0.45\n", []),
    "all-zero velocity": ("velocity,torque\n" + "\n".join(f"0,{0.1 * i}" for i in range(20)), []),
    "duplicate header": ("velocity,torque,velocity\n" + "\n".join(f"{r},1" for r in _GOOD.splitlines()), []),
    "wrong delimiter": ("velocity;torque\n" + _GOOD.replace(",", ";"), ["--delimiter", ","]),
    "single column": ("velocity torque\n" + _GOOD.replace(",", " "), []),
    "percent without nominal": ("velocity,torque\n" + _GOOD, ["--torque-unit", "%"]),
    "unknown unit": ("velocity,torque\n" + _GOOD, ["--velocity-unit", "furlong/s"]),
    "bad beta": ("velocity,torque\n" + _GOOD, ["--beta", "-1"]),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_one_line_exit_2_no_output(case, tmp_path, capsys):
    text, extra = BAD[case]
    p = _write(tmp_path, "data.csv", text)
    out = tmp_path / "out.json"
    rc = main(["identify", "static", str(p), "--out", str(out), *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("error:") and "Traceback" not in err
    assert not out.exists()


def test_missing_file_exit_2(tmp_path, capsys):
    assert main(["identify", "static", str(tmp_path / "nope.csv")]) == 2
    assert "not found" in capsys.readouterr().err
