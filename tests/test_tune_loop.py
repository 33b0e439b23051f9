"""Tuning that closes its own loop (issue 13): verification in the loop, the worst case
between the grid points, and the frontier of an impossible request.

Every verdict comes from the exact event-driven simulator; the NLP's own numbers are
never the evidence.
"""

from __future__ import annotations

import json
import re

import pytest

from frictune.cli import main
from frictune.model.friction import TABLE1_J
from frictune.shooting.method import TuneMethod

J5 = f"{0.5 * TABLE1_J}:{2 * TABLE1_J}:5"
BASE = ["tune", "--friction", "table1", "--inertia", J5, "-q", "--no-compare"]


def _run(tmp_path, name, *extra):
    out = tmp_path / f"{name}.json"
    rc = main(BASE + list(extra) + ["--out", str(out)])
    return rc, (json.loads(out.read_text()) if out.exists() else None)


# ---------------------------------------------------------------- impossible requests: the frontier
#: a design that must stay below its torque limit (the model before the drive's clip, an
#: option): with the clip the same request is met, the limit no longer caps the gains
AVOID = ["--saturation", "avoid", "--moves", "1"]


@pytest.fixture(scope="module")
def mallon_2nm(tmp_path_factory):
    """Mallon with |tau| <= 2 N m and settle <= 1 s over [0.013, 0.052]: not reachable."""
    d = tmp_path_factory.mktemp("mallon2")
    return _run(d, "gains", "--scheme", "mallon", "--tau-max", "2", "--settle", "1.0", *AVOID), d


def test_infeasible_request_exits_3_with_the_verified_frontier(mallon_2nm, capsys):
    (rc, doc), _ = mallon_2nm
    assert rc == 3
    assert doc["passed"] is False and doc["verification"]["passed"] is False
    fr = doc["frontier"]
    assert fr["settle"] > 1.0 and fr["settle_gains"] and set(fr["settle_gains"]) == {"n1", "n2", "L"}
    assert fr["tau_max"] > 2.0 and fr["tau_max_gains"]
    assert re.search(r"settling <= 1 s over J in \[0\.013, 0\.052\] with \|tau\| <= 2 N m is not reachable",
                     doc["reason"])
    assert "rerun with --settle" in doc["reason"] and "tau_max" in doc["reason"]


def test_rerun_at_the_printed_settling_time_passes(mallon_2nm):
    (rc, doc), d = mallon_2nm
    settle = 1.02 * doc["frontier"]["settle"]
    rc2, doc2 = _run(d, "rerun", "--scheme", "mallon", "--tau-max", "2", "--settle", f"{settle:.4g}", *AVOID)
    assert rc2 == 0, doc2["reason"]
    assert doc2["verification"]["passed"] and max(
        s["settling_time"] for s in doc2["verification"]["scenarios"]) <= settle


def test_rerun_at_the_printed_torque_limit_passes(mallon_2nm):
    (rc, doc), d = mallon_2nm
    tau = doc["frontier"]["tau_max"]
    rc2, doc2 = _run(d, "rerun_tau", "--scheme", "mallon", "--tau-max", f"{1.02 * tau:.4g}", "--settle", "1.0", *AVOID)
    assert rc2 == 0, doc2["reason"]


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("extra, words", [
    (["--max-rounds", "0"], "--max-rounds"),
    (["--max-rounds", "-2"], "--max-rounds"),
    (["--frontier", "settle:speed"], "--frontier"),
    (["--frontier", "settle"], "--frontier"),
])
def test_bad_loop_options_exit_2_and_write_nothing(tmp_path, capsys, extra, words):
    out = tmp_path / "g.json"
    rc = main(BASE + ["--scheme", "indri"] + extra + ["--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and words in err[0] and "Traceback" not in err[0]
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- the worst case between the grid points
SEED = {"n1": 0.4, "n2": 0.02, "L": 80.0}  # L below the observer rule: the axis sticks short of the target


def _sawtooth_problem():
    """Mallon with the seed's gains sticks short of the target by an amount that is a
    sawtooth in J (where the last stick happens moves with the inertia): over [0.013,
    0.031] its peaks fall between the 8 points of the verification grid. r = 0.999 (just
    under exact compensation) keeps the seed's design from the breakaway-at-Fs hunting of
    r = 1 with L below the rule, and the observer-rule bound (an r = 1 rule) out of the NLP."""
    from frictune.model.friction import Friction
    from frictune.tune import TuneProblem
    from frictune.tune.problem import Spec

    return TuneProblem("mallon", Friction.preset("table1"), "0.013,0.031", spec=Spec(settle=4.0, final_error=5.5e-3),
                       horizon=5.0, r=0.999, directions=(1.0,), moves=[1.0], saturation="avoid", Jhat=0.026,
                       bhat=0.0809).resolve()  # one move below the limit: the problem this case was built on


def test_interval_search_finds_the_worse_inertia_the_grid_misses():
    import numpy as np
    import pandas as pd

    from frictune.tune import verify
    from frictune.tune.strategies.search import interval_search

    pr = _sawtooth_problem()
    grid = verify(pr, SEED)
    assert grid.passed  # every grid point ends within 5.5e-3 rad
    found = interval_search(pr, SEED, grid)
    assert not found.passed
    worst = found.table.iloc[int(found.table.margin.to_numpy().argmin())]
    assert abs(worst.final_error) > 5.5e-3
    # brute force, 121 inertias: the worst point lies between two grid points, and the
    # search comes within 1 % of its margin
    fine = verify(pr, SEED, grid=pd.DataFrame({"J": np.geomspace(0.013, 0.031, 121), "scale": 1.0, "fc_scale": 1.0,
                                               "qr": 1.0, "grid": "scan"})).table
    j = int(fine.margin.to_numpy().argmin())
    gJ = np.sort(grid.table.J.to_numpy())
    k = np.searchsorted(gJ, fine.J.iloc[j])
    assert 0 < k < gJ.size and gJ[k - 1] < worst.J < gJ[k]
    assert worst.margin <= fine.margin.iloc[j] + 0.01


def test_the_loop_adds_the_inertia_the_search_found_and_resolves():
    """A violation found between the grid points is acted on like a grid failure: the
    round adds that inertia to the NLP and narrows its final-error band by the measured
    excess, and the re-solved design meets the spec where the search found the violation.
    The round re-solves from where the loop is, the tuner's own last solution (as in
    ``Tuner.run``); from the seed itself (observer 12x too slow, n1 6x) the re-solve is a far
    start that may run to the wall-time limit (docs/performance.md, "figures behind the tests"): that is not what
    this test is about."""

    from frictune.tune import verify
    from frictune.tune.strategies.refine import Tuner
    from frictune.tune.strategies.search import interval_search

    pr = _sawtooth_problem()
    tuner = Tuner(pr)
    tuner.build()
    first = tuner.solve()
    assert first.success
    found = interval_search(pr, SEED, verify(pr, SEED))
    rnd = tuner.act([found], 1)
    bad = found.table[~found.table.passed]
    bad_J = float(found.table.J.iloc[int(found.table.margin.to_numpy().argmin())])
    assert any(abs(a["J"] - bad_J) < 1e-12 for a in rnd.added)
    fe = rnd.tightened["final-error band in the NLP [window]"]  # a fraction of the 2 % (0.02 rad) window
    assert fe["to"] == pytest.approx(fe["from"] / (bad.final_error.abs().max() / 5.5e-3) * 0.9)
    sol = tuner.resolve_after(rnd, first.gains)
    assert sol.success and sol.met_band
    assert any(abs(j - bad_J) < 1e-12 for j in tuner.nlp.scen.J)
    again = verify(pr, sol.gains, grid=bad[["J", "scale", "fc_scale", "qr", "grid"]])
    assert again.passed and (again.table.final_error.abs() <= fe["to"] * again.table.window).all()  # as asked


# ---------------------------------------------------------------- the README's drive, 5 inertias
@pytest.mark.slow  # 20 s; issue 20's must-be-true tests (slow) run the same drive
def test_indri_sampled_five_inertias_passes_within_the_round_limit(tmp_path):
    """Indri for a 1 kHz drive with a 16-bit encoder over 5 inertias (issue 13's first case:
    one sampled scenario failed its spec and the tool handed that to the user)."""
    rc, doc = _run(tmp_path, "gains", "--scheme", "indri", "--sample-time", "0.001", "--encoder-counts", "65536",
                   "--max-rounds", "4")
    assert rc == 0, doc["reason"]
    assert doc["verification"]["loop"] == "sampled" and doc["verification"]["passed"]
    assert doc["continuous_verification"]["passed"]
    assert len(doc["refinement"]) <= 4
    for r in doc["refinement"]:
        assert r["failed"] and (r["added"] or r["tightened"]) and set(r["gains"]) == {"Kp", "Kv", "mu"}
    assert {c["loop"] for c in doc["certificate"]} == {"continuous", "sampled"}
    assert all(c["linear_stable"] and c["interval"] == pytest.approx([0.013, 0.052]) for c in doc["certificate"])
    assert {s["loop"] for s in doc["search"]} == {"continuous", "sampled"} and all(s["passed"] for s in doc["search"])


# ---------------------------------------------------------------- the other impossible request
@pytest.mark.slow  # 41 s; the mallon_2nm tests above check the same rule (exit 3, the printed settle passes)
def test_mallon_2nm_default_settle_exits_3_and_the_printed_settle_passes(tmp_path, capsys):
    rc, doc = _run(tmp_path, "g", "--scheme", "mallon", "--tau-max", "2", *AVOID)
    assert rc == 3 and doc["frontier"]["settle"] > 0.5 and doc["frontier"]["tau_max"] > 2.0
    out = capsys.readouterr().out
    assert "settling <= 0.5 s" in out and "rerun with --settle" in out
    rc2, doc2 = _run(tmp_path, "g2", "--scheme", "mallon", "--tau-max", "2", "--settle",
                     f"{1.02 * doc['frontier']['settle']:.4g}", *AVOID)
    assert rc2 == 0, doc2["reason"]


@pytest.mark.slow
def test_tradeoff_curve_printed_and_plotted(mallon_2nm, tmp_path, capsys):
    plot = tmp_path / "frontier.png"
    rc = main(BASE + ["--scheme", "mallon", "--tau-max", "2", "--settle", "1.0", "--frontier", "settle:tau_max",
                      *AVOID, "--plot", str(plot), "--out", str(tmp_path / "f.json")])
    out = capsys.readouterr().out
    assert rc == 3 and plot.stat().st_size > 1000
    curve = json.loads((tmp_path / "f.json").read_text())["frontier"]["curve"]
    assert len(curve) >= 4 and "trade-off" in out
    done = [c for c in curve if c["settle"] is not None]
    # more torque never needs more time (verified): the curve is non-increasing within 2 %
    for a, b in zip(done, done[1:]):
        assert b["tau_max"] > a["tau_max"] and b["settle"] <= 1.02 * a["settle"]


@pytest.mark.slow  # 18 s: a whole tuning before its refusal
def test_frontier_on_a_feasible_request_is_refused_and_writes_nothing(tmp_path, capsys):
    rc = main(BASE + ["--scheme", "indri", "--frontier", "settle:tau_max", "--out", str(tmp_path / "g.json"),
                      "--plot", str(tmp_path / "f.png")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--frontier" in err[0] and "met" in err[0]
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- friction uncertainty that holds
def _study(gains, tmp_path, *extra):
    """The Monte Carlo study at +-20 % on Fs and Fc, 1,000 cases, exact simulator; the
    failure rate's exact (Clopper-Pearson) 95 % upper bound."""
    summary = tmp_path / "summary.json"
    rc = main(["study", str(gains), "--friction-spread", "0.2", "--samples", "1000", "--out",
               str(tmp_path / "mc.csv"), "--summary", str(summary), "--ci", "exact", "-q", *extra])
    assert rc == 0
    fr = json.loads(summary.read_text())["failure_rate"]
    return fr


@pytest.mark.slow  # continuous Indri with the clip at +-20 % friction: 26 scenarios, minutes of NLP (closing note, 2026-12-25)
def test_indri_tuned_for_20_percent_friction_passes_the_study_at_that_spread(tmp_path):
    rc, doc = _run(tmp_path, "g", "--scheme", "indri", "--friction-uncertainty", "20%", "--moves", "1")
    assert rc == 0, doc["reason"]  # one move: a study judges the gains file's one step
    fr = _study(tmp_path / "g.json", tmp_path)
    assert fr["cases"] == 1000 and fr["method"] == "exact" and fr["high"] < 0.02, fr


@pytest.mark.slow  # continuous Mallon with the drive's clip: the NLP runs for minutes (closing note, 2026-12-21)
def test_mallon_at_20_percent_friction_says_what_spec_holds_and_the_study_confirms_it(tmp_path):
    """Mallon's compensation uses the nominal friction: at +-20 % a plant with more friction
    is under-compensated and sticks short of the target (r is the lowest level, so none is
    over-compensated into a limit cycle). The tuner says which in-position window holds
    (one 1 rad move: a study judges the gains file's one step), and the Monte Carlo study of
    those gains at that spread confirms it, the window as its final error and band."""
    rc, doc = _run(tmp_path, "g", "--scheme", "mallon", "--friction-uncertainty", "20%", "--settle", "1.0",
                   "--moves", "1")
    assert rc == 3 and doc["r"] == pytest.approx(0.8)
    h = doc["frontier"]
    assert h["in_position"] > 0.02 and h["in_position"] >= h["final_error"] and h["final_error_gains"] == doc["gains"]
    assert "does not hold" in doc["reason"] and f"--in-position {h['in_position']:.3g}" in doc["reason"]
    fr = _study(tmp_path / "g.json", tmp_path, "--final-error", str(h["in_position"]), "--band",
                str(100 * h["in_position"]), "--settle", str(1.02 * h["settle_in_band"]))
    assert fr["cases"] == 1000 and fr["high"] < 0.02, fr


def test_a_failing_tune_answers_with_the_reference_when_it_passes(monkeypatch):
    """When the NLP's design fails its verification but the reference design (verified for
    the comparison anyway) passes every loop and the interval search, the reference is the
    answer, said in the note, and no frontier is traced. The NLP is made to fail here by
    handing back gains a hundred times too soft."""
    import dataclasses

    from frictune.model.friction import Friction
    from frictune.tune import tune
    from frictune.tune.strategies.refine import Tuner

    solve = Tuner.solve

    def soft(self, *a, **k):
        sol = solve(self, *a, **k)
        return dataclasses.replace(sol, gains={n: (g / 100 if n == "Kp" else g) for n, g in sol.gains.items()})

    monkeypatch.setattr(Tuner, "solve", soft)
    res = tune("indri", Friction.preset("table1"), "0.013:0.052:2", settle=1.0, moves=[1.0], saturation="avoid", max_rounds=1,
               dense=False)
    ref, label = res.problem.reference_gains()
    assert res.passed and res.gains == pytest.approx(ref), res.reason
    assert label in res.note and "is the answer" in res.note and res.frontier is None
    assert all(v.passed for v in [res.verification, *res.search])


def test_a_failed_re_solve_falls_back_to_the_linear_design_and_says_so():
    """A re-solve far from its answer (IPOPT failed, or ran out of its wall time) is solved
    again from the linear design (start None), and the message says so; a re-solve that
    succeeds is kept as it is. The budget of a rebuilt NLP is a multiple of the first solve."""
    from types import SimpleNamespace

    from frictune.model.friction import Friction
    from frictune.tune import TuneProblem
    from frictune.tune.strategies.refine import RESOLVE_FACTOR, RESOLVE_FLOOR, Tuner

    TABLE1 = Friction.preset("table1")
    said = []
    pr = TuneProblem("indri", TABLE1, [0.02, 0.03], moves=[1.0], directions=(1.0,))
    tuner = Tuner(pr, progress=said.append, dense=False, search=False, method=TuneMethod(intervals=20))
    failed = SimpleNamespace(success=False, status="Maximum_WallTime_Exceeded", met_band=False, gains={"Kp": 1.0})
    good = SimpleNamespace(success=True, status="Solve_Succeeded", met_band=True, gains={"Kp": 2.0})
    starts = []

    class FakeNLP:
        _state = {"w": None}

        def __init__(self, first):
            self.first = first

        def resolve(self, targets, progress=None):
            return self.first

        def solve(self, start=None, targets=None, progress=None):
            starts.append(start)
            return good

    for first, expect, fell in ((failed, good, True), (good, good, False)):
        said.clear(), starts.clear()
        tuner.nlp = FakeNLP(first)
        out = tuner.resolve_after(SimpleNamespace(gains=None, seconds=0.0), {"Kp": 5.0})
        assert out is expect and (starts == [None]) == fell
        assert any("solving again from the linear design" in m for m in said) == fell
    tuner.first_solve = 0.5
    assert tuner.build().max_seconds == max(RESOLVE_FLOOR, RESOLVE_FACTOR * 0.5)
    tuner.first_solve = 30.0
    assert tuner.build().max_seconds == 60.0


def test_a_design_a_round_changed_is_the_one_written():
    """A round that blends Mallon's compensation in a standstill band (chatter at standstill
    on the quantised drive) changes the design itself: the result's scheme, its GAINS.json
    and its task carry the band the verification passed with (they kept the request's 0,
    whose exact switching chatters)."""
    from frictune.model.friction import Friction
    from frictune.model.sampling import Sampling
    from frictune.tune import Spec, tune

    res = tune("mallon", Friction.preset("table1"), [0.013, 0.052], sampling=Sampling(1e-3, counts=65536),
               spec=Spec(settle=1.0, chatter=2.0), moves=[0.001, 1.0], method=TuneMethod(intervals=20),
               verify_horizon=5.0,
               dense=False, search=False, compare=False)
    assert res.rounds and any("standstill band" in r.tightened for r in res.rounds)
    assert res.passed and res.problem.standstill == "auto"
    band = res.scheme.standstill
    assert band > 0 and res.to_dict()["standstill"] == pytest.approx(band)
    assert res.final.table.chatter.max() <= 2.0  # the band it was verified with
