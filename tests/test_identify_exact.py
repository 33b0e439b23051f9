"""The exact friction law in dynamic identification and the simulation score (issue 15).

Independent references: the EMPS protocol figures of issue 15 (published IDIM-LS
parameters of the EMPS description simulated with exact stiction: 5.27 / 8.39 mm; the
asymmetric IDIM-LS: 12.7 mm; a brute-force Nelder-Mead 4-parameter model: 3.27 / 4.68 mm)
and the event-driven simulator ``frictune.simulation.simulate.simulate_held``, which shares no code
with the fit's Moreau-Jean step. Synthetic records are made by ``simulate_held``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from frictune.cli import main
from frictune.model.friction import Friction, StribeckSide
from frictune.identify import emps_record, fit_dynamic
from frictune.identify.dynamic.model import simulate
from frictune.identify.models import ModelSpec
from frictune.identify.dynamic.protocol import simulation_score
from frictune.identify.readers.timeseries import TimeSeries
from frictune.model.schemes import Plant
from frictune.simulation.simulate import simulate_held

IDIM = (95.1089, Friction.symmetric(20.3935, 20.3935, 1.0, 1.0, 203.5034, -3.1648))
IDIM_ASYM = (95.1540, Friction(StribeckSide(20.1440, 20.1440, 1.0, 1.0, 166.7061),
                               StribeckSide(20.6277, 20.6277, 1.0, 1.0, 240.4236), 0.0))
BRUTE_FORCE = (92.2, Friction.symmetric(20.96, 20.96, 1.0, 1.0, 205.1, -3.30))


@pytest.fixture(scope="module")
def emps():
    return emps_record(), emps_record("validation")


def test_protocol_reproduces_the_published_idim_ls_scores(emps):
    """Issue 15's table: published IDIM-LS 5.27 mm (DATA_EMPS), 8.39 mm (DATA_EMPS_PULSES)."""
    train, test = emps
    assert simulation_score(*IDIM, train).score == pytest.approx(5.27, abs=0.01)
    assert simulation_score(*IDIM, test).score == pytest.approx(8.39, abs=0.01)


@pytest.mark.slow
def test_protocol_reproduces_the_other_rows(emps):
    """Asymmetric IDIM-LS 12.7 mm on the test record; the brute-force 4-parameter model 3.27 / 4.68 mm
    (its parameters are published to 3-4 digits, hence the tolerances)."""
    train, test = emps
    assert simulation_score(*IDIM_ASYM, test).score == pytest.approx(12.7, abs=0.05)
    assert simulation_score(*BRUTE_FORCE, train).score == pytest.approx(3.27, abs=0.01)
    assert simulation_score(*BRUTE_FORCE, test).score == pytest.approx(4.68, abs=0.02)


# --------------------------------------------------------------------------- synthetic, exact stiction
J_TRUE = 1.0
FR_TRUE = Friction(StribeckSide(1.0, 1.0, 1.0, 1.0, 0.5), StribeckSide(0.8, 0.8, 1.0, 1.0, 0.7), 0.0)
ASYM_CV = ModelSpec(kind="coulomb-viscous", offset=False, symmetric=False)


def stick_slip_record(noise=2e-4, seed=1, n=4001, dt=1e-3, J=J_TRUE, fr=FR_TRUE):
    """Exact stick-slip (simulate_held): long stick phases at the reversals, a stuck start."""
    t = np.arange(n) * dt
    tau = 1.6 * np.sin(2 * np.pi * 0.5 * t) + 0.5 * np.sin(2 * np.pi * 1.7 * t + 1.0)
    tau[:50] = 0.3  # inside the stick band: at rest, so the first-difference start is exact
    res = simulate_held(Plant(J, fr), tau, dt, 0.0, 0.0, per=1)
    q = res.q[:n] + noise * np.random.default_rng(seed).standard_normal(n)
    return TimeSeries(t, q, tau, None, "stick-slip"), res


def test_exact_step_matches_the_event_driven_simulator():
    rec, res = stick_slip_record(noise=0.0)
    assert np.mean(res.v[: len(rec)] == 0.0) > 0.15  # long stick phases
    err = [np.max(np.abs(simulate(J_TRUE, FR_TRUE, rec, "exact", 0.0, substeps=n, x0=(0.0, 0.0))["q"]
                         - res.q[: len(rec)])) for n in (4, 16)]
    # first order (the stick and breakaway instants): docs/performance.md, "figures behind the tests"
    assert err[0] < 1e-4 * np.ptp(rec.q) and err[1] < 0.3 * err[0], err


@pytest.fixture(scope="module")
def stick_slip():
    return stick_slip_record()[0]


@pytest.fixture(scope="module")
def homotopy_fit(stick_slip):
    return fit_dynamic(stick_slip, ASYM_CV, interval=20, substeps=4, start="free")


TRUTH = np.r_[J_TRUE, ASYM_CV.theta(FR_TRUE)]


def test_homotopy_recovers_true_parameters_where_single_eps_does_not(stick_slip, homotopy_fit):
    """Noise 2e-4, 4 steps/sample: every parameter within 1 % of the truth and the exact check
    agrees; the single-eps (tanh) fit is more than 10 % off and its exact check fails."""
    exact = homotopy_fit
    assert np.abs(exact.values / TRUTH - 1).max() < 1e-2, exact.fit_report()
    assert exact.exact[0]["agrees"], exact.fit_report()
    assert len(exact.stats["homotopy"]) >= 3 and exact.stats["homotopy"][-1]["move"] < 1e-3
    smooth = fit_dynamic(stick_slip, ASYM_CV, interval=20, law="smooth", start="free")
    assert np.abs(smooth.values / TRUTH - 1).max() > 0.1, smooth.fit_report()
    iv = smooth.interval95()
    assert not ((iv[:, 0] <= TRUTH) & (TRUTH <= iv[:, 1])).any(), smooth.fit_report()
    # the smoothed law creeps through the stick phases: the exact check notices it
    assert not smooth.exact[0]["agrees"]


def test_discretisation_bias_is_below_half_a_standard_error(homotopy_fit):
    """The estimator's bias is what a noise-free record gives (same excitation, same fit): with the
    Moreau-Jean step's trapezoidal position it is below half a standard error of the noisy fit
    (the former position update q + h v_{k+1} was not: docs/performance.md, "figures behind the tests")."""
    clean = fit_dynamic(stick_slip_record(noise=0.0)[0], ASYM_CV, interval=20, substeps=4, start="free",
                        exact_check=False)
    bias = (clean.values - TRUTH) / homotopy_fit.stderr
    assert np.all(np.abs(bias) < 0.5), dict(zip(clean.names, bias))


@pytest.mark.slow
def test_homotopy_is_unbiased_over_seeds():
    """8 noise seeds: no parameter is biased, the mean standardised error of each is within 3
    standard errors of its mean (1.06 for 8 seeds). The intervals are too narrow, though: at
    least 32 of the 40 hold the truth, not 38, see the next test (the figures: docs/performance.md, "figures behind the tests")."""
    z, inside = [], 0
    for seed in range(1, 9):
        fit = fit_dynamic(stick_slip_record(seed=seed)[0], ASYM_CV, interval=20, substeps=4, start="free",
                          exact_check=False)
        z.append((fit.values - TRUTH) / fit.stderr)
        iv = fit.interval95()
        inside += int(np.sum((iv[:, 0] <= TRUTH) & (TRUTH <= iv[:, 1])))
    z = np.array(z)
    assert np.all(np.abs(z.mean(axis=0)) < 3 / np.sqrt(len(z))), z.mean(axis=0)
    assert inside >= 32, inside  # 80 %: what the Gauss-Newton intervals of the exact law give (next test)


@pytest.mark.xfail(strict=True, reason="the Gauss-Newton 95 % intervals of the exact-law fit are 10-50 % too narrow "
                   "on stick-slip records: the linearisation of a trajectory that switches between stick and slip "
                   "understates the spread (coverage over 32 seeds: docs/performance.md, 'figures behind the tests')")
def test_homotopy_truth_inside_the_95_percent_intervals(homotopy_fit):
    iv = homotopy_fit.interval95()
    assert ((iv[:, 0] <= TRUTH) & (TRUTH <= iv[:, 1])).all(), homotopy_fit.fit_report()


def test_far_start_reaches_the_same_optimum(stick_slip):
    good = fit_dynamic(stick_slip, ASYM_CV, interval=20, start="free", exact_check=False)
    far = Friction(StribeckSide(10.0, 10.0, 1.0, 1.0, 5.0), StribeckSide(8.0, 8.0, 1.0, 1.0, 7.0), 0.0)
    off = fit_dynamic(stick_slip, ASYM_CV, interval=20, J0=10 * J_TRUE, init=far, start="free", exact_check=False)
    assert np.allclose(off.values, good.values, rtol=1e-4), (off.values, good.values)


# --------------------------------------------------------------------------- CLI: --validate
def _write_csv(path, rec, t_name="t"):
    lines = [f"{t_name},q,tau"] + [f"{float(a)!r},{float(b)!r},{float(c)!r}" for a, b, c in zip(rec.t, rec.q, rec.tau)]
    path.write_text("\n".join(lines) + "\n")


def _coulomb_viscous_response(J, fr, tau, dt, q0, v0):
    """Position at each sample of a mass with Coulomb + viscous friction (Fs = Fc) and an
    offset under a torque held over each sample, in closed form: while sliding, ``J v' = u -
    B v`` is an exponential approach to ``u / B``; at ``v = 0`` the mass sticks while the
    net torque stays within the static friction. No code of frictune's simulators."""
    q, v, out = float(q0), float(v0), [float(q0)]
    for k in range(len(tau) - 1):
        net, left = float(tau[k]) - fr.offset, dt
        while left > 0:
            if v == 0.0:
                if -fr.negative.Fs <= net <= fr.positive.Fs:
                    break  # stuck for the rest of the sample
                d = 1.0 if net > 0 else -1.0
            else:
                d = 1.0 if v > 0 else -1.0
            side = fr.positive if d > 0 else fr.negative
            a, vinf = side.B / J, (net - d * side.Fc) / side.B
            h = left
            if v != 0.0 and vinf * d < 0:  # decelerating through zero: stop at the crossing
                h = min(left, np.log((v - vinf) / -vinf) / a)
            decay = np.exp(-a * h)
            q += vinf * h + (v - vinf) * (1 - decay) / a
            v = 0.0 if h < left else vinf + (v - vinf) * decay
            left -= h
        out.append(q)
    return np.array(out)


def test_the_closed_form_response_is_the_event_driven_simulators():
    """The test's own simulator against ``simulate_held`` (two independent computations)."""
    rec, res = stick_slip_record(noise=0.0, n=2001)
    q = _coulomb_viscous_response(J_TRUE, FR_TRUE, rec.tau, rec.dt, 0.0, 0.0)
    assert np.max(np.abs(q - res.q[: len(rec)])) < 1e-12 * np.ptp(q)  # both exact: equal to rounding


def test_cli_validate_prints_and_stores_the_simulation_score(tmp_path, capsys):
    """The --validate score is the protocol's: the fitted model (read back from the JSON)
    simulated open loop from the validation record's torque, start = measured position and
    first-difference velocity, RMS position error after 20 samples x 1000, recomputed
    here by the closed-form response."""
    rec, _ = stick_slip_record(n=1501)
    val, _ = stick_slip_record(n=1501, seed=2)
    a, b, out = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "f.json"
    _write_csv(a, rec)
    _write_csv(b, val)
    rc = main(["identify", "dynamic", str(a), "--validate", str(b), "--interval", "20", "--initial-state", "free", "--out",
               str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "simulation score" in text
    d = json.loads(out.read_text())
    assert {"J", "positive", "negative", "offset", "exact_check"} <= set(d)
    fr = Friction.from_dict(d)
    assert fr.positive.Fs == fr.positive.Fc and fr.negative.Fs == fr.negative.Fc  # coulomb-viscous, the default
    q = _coulomb_viscous_response(d["J"], fr, val.tau, val.dt, val.q[0], (val.q[1] - val.q[0]) / val.dt)
    rmse = np.sqrt(np.mean((q[20:] - val.q[20:]) ** 2))
    sc = d["validation"]["simulation"]
    assert sc["skip"] == 20 and sc["per"] == 20
    assert sc["rmse"] == pytest.approx(rmse, rel=1e-9) and sc["score_x1000"] == pytest.approx(1000 * rmse, rel=1e-9)
    assert f"{1000 * rmse:.4g} x 1e-3" in text


@pytest.mark.parametrize("case, words", [("sampling", "resample"), ("units", "same units"), ("short", "too short")])
def test_cli_bad_validation_record_exit_2_one_line_no_output(tmp_path, capsys, case, words):
    rec, _ = stick_slip_record(n=1001)
    a, b, out = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "f.json"
    _write_csv(a, rec, "t [s]")
    val, unit = rec, "s"
    if case == "sampling":
        val = TimeSeries(rec.t * 2, rec.q, rec.tau)
    elif case == "units":
        val, unit = TimeSeries(rec.t * 1e3, rec.q, rec.tau), "ms"
    elif case == "short":
        val = rec.take(np.arange(15))
    _write_csv(b, val, f"t [{unit}]")
    rc = main(["identify", "dynamic", str(a), "--validate", str(b), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and words in err and "\n" not in err, err
    assert not out.exists()


# --------------------------------------------------------------------------- far-start sweep (slow)
@pytest.mark.slow
def test_far_start_sweep_of_50_synthetic_records():
    """50 EMPS-like records (exact stick-slip, multisine, 1 um encoder), each from a start 10x off
    in every parameter: all 50 with every parameter within 1 % of the truth. 8 steps per
    sample: at 4 the first-order error of the stick and breakaway instants puts a near-zero
    offset more than 1 % off on one record (the sweep's figures: docs/performance.md, "figures behind the tests").
    Single shooting from the same start: 0 of 50 (benchmark: the 10x friction holds the
    model at rest, so its residual does not move)."""
    from frictune.identify.models import DYNAMIC_DEFAULT as SPEC
    from frictune.identify.readers.synthetic import emps_like_record

    rng = np.random.default_rng(0)
    worst = []
    for _ in range(50):
        rec, J, fr = emps_like_record(rng)
        truth = np.r_[J, SPEC.theta(fr)]
        s = fr.positive
        far = Friction.symmetric(10 * s.Fc, 10 * s.Fc, 1.0, 1.0, s.B / 10, 10 * float(fr.offset))
        fit = fit_dynamic(rec, SPEC, J0=10 * J, init=far, interval=8, substeps=8, exact_check=False)
        worst.append(float(np.max(np.abs(fit.values / truth - 1))))
    assert max(worst) < 0.01, sorted(worst)[-6:]


# --------------------------------------------------------------------------- EMPS
@pytest.fixture(scope="module")
def recommended(emps):
    """``frictune identify dynamic emps`` with no other option: closed loop, Coulomb + viscous + offset."""
    from frictune.identify.models import DYNAMIC_DEFAULT

    return fit_dynamic(emps[0], DYNAMIC_DEFAULT, closed_loop=True)


def test_recommended_emps_fit_beats_published_idim_ls_on_both_records(emps, recommended):
    """The recommended closed-loop fit scores below the published IDIM-LS parameters' 5.27 /
    8.39 mm on both records (its scores: docs/performance.md, "figures behind the tests")."""
    train, test = emps
    assert simulation_score(recommended.J, recommended.friction, train).score < 5.27
    assert simulation_score(recommended.J, recommended.friction, test).score < 8.39


def test_closed_loop_fit_plots_its_exact_check_and_validation(emps, recommended, tmp_path):
    """The exact check of a closed-loop fit simulates the whole record, the fit covers whole
    intervals only (24,801 of 24,841 samples): the plot drew them against each other and failed."""
    recommended.plot(tmp_path / "fit.png", validation=recommended.validate(emps[1]))
    assert (tmp_path / "fit.png").stat().st_size > 10_000


def test_emps_far_start_reaches_the_recommended_fit(emps, recommended):
    """From 10x the published IDIM-LS values in every parameter (Fv / 10; no data-driven start) the
    closed-loop fit ends where the recommended command does."""
    from frictune.identify.models import DYNAMIC_DEFAULT

    J, fr = IDIM
    s = fr.positive
    far = Friction.symmetric(10 * s.Fc, 10 * s.Fc, 1.0, 1.0, s.B / 10, 10 * float(fr.offset))
    off = fit_dynamic(emps[0], DYNAMIC_DEFAULT, closed_loop=True, J0=10 * J, init=far, exact_check=False)
    assert off.stats["cost"] == pytest.approx(recommended.stats["cost"], rel=1e-9)
    assert np.allclose(off.values, recommended.values, rtol=1e-6), (off.values, recommended.values)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the recommended fit scores above the brute-force model's 3.27 / 4.68 mm; "
                   "the open-loop fit beats it on DATA_EMPS but predicts DATA_EMPS_PULSES worse: "
                   "docs/performance.md, 'figures behind the tests'")
def test_recommended_emps_fit_reaches_the_brute_force_model(emps, recommended):
    train, test = emps
    assert simulation_score(recommended.J, recommended.friction, train).score <= 3.27
    assert simulation_score(recommended.J, recommended.friction, test).score <= 4.68
