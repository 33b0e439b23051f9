"""Robust tuning (issue 5): Table 1 plant, inertia set [0.5, 2] x 0.026, both schemes.

Everything is judged by the exact event-driven simulator, never by the NLP itself.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from frictune.cli import main
from frictune.errors import InputError
from frictune.model.friction import TABLE1_J, Friction
from frictune.model.schemes import DEFAULT_GAINS, Mallon, load_gains
from frictune.model.sampling import Sampling
from frictune.tune import Spec, TuneProblem, parse_inertia_set, tune, verify

TABLE1 = Friction.preset("table1")
J_SET = f"{0.5 * TABLE1_J}:{2 * TABLE1_J}:3"
SPEC = {"indri": 0.5, "mallon": 1.0}  # settling specs [s] (2 % band), |final error| <= 1e-3 rad


@pytest.fixture(scope="module")
def mallon_result():
    # one move, the design below the limit (the old model): the subject is the seed comparison; the
    # continuous Mallon NLP with the clip is slow (closing note, 2026-12-21)
    return tune("mallon", TABLE1, J_SET, settle=SPEC["mallon"], moves=[1.0], saturation="avoid")


@pytest.fixture(scope="module")
def indri_cli(tmp_path_factory):
    d = tmp_path_factory.mktemp("indri")
    out, plot, table = d / "GAINS.json", d / "tune.png", d / "table.csv"
    rc = main(["tune", "--scheme", "indri", "--friction", "table1", "--inertia", J_SET, "--settle",
               str(SPEC["indri"]), "--out", str(out), "--plot", str(plot), "--table", str(table), "-q"])
    return rc, out, plot, table


# ---------------------------------------------------------------- input parsing / errors
def test_parse_inertia_set_forms(tmp_path):
    assert parse_inertia_set("0.013:0.052:3") == pytest.approx([0.013, 0.026, 0.052])
    assert parse_inertia_set("0.03,0.02") == pytest.approx([0.02, 0.03])
    f = tmp_path / "J.txt"
    f.write_text("# inertias\n0.02\n0.04 # heavy\n")
    assert parse_inertia_set(str(f)) == pytest.approx([0.02, 0.04])
    for bad in ("", "0.05:0.01:3", "-0.01,0.02", "0.01:0.02:0", "a,b"):
        with pytest.raises(InputError):
            parse_inertia_set(bad)


def test_pre_solve_input_errors_exit_2(capsys):
    base = ["tune", "--scheme", "indri", "--friction", "table1", "-q"]
    cases = {
        "static friction": ["--inertia", J_SET, "--tau-max", "0.5"],  # below Fs = 0.5738
        "empty": ["--inertia", ""],
        "step of zero": ["--inertia", J_SET, "--step", "0"],
        "must be > 0": ["--inertia", "-0.01,0.02"],
    }
    for words, extra in cases.items():
        assert main(base + extra) == 2
        err = capsys.readouterr().err
        assert err.startswith("error:") and words in err and "Traceback" not in err


def test_impossible_inertia_range_exit_3(capsys):
    # J up to 20 x 0.026: even full torque cannot cover the step within the settling spec
    rc = main(["tune", "--scheme", "indri", "--friction", "table1", "--inertia", "0.013,0.52", "-q"])
    err = capsys.readouterr().err
    assert rc == 3
    assert "no gains can settle" in err and "J=0.52" in err


def test_mallon_observer_rule_vs_bound_is_input_error():
    with pytest.raises(InputError, match="observer rule"):
        TuneProblem("mallon", TABLE1, J_SET, bounds={"L": (1.0, 50.0)})


# ---------------------------------------------------------------- Indri, through the CLI
def test_indri_cli_passes_and_writes_readable_gains(indri_cli):
    rc, out, plot, table = indri_cli
    assert rc == 0
    assert plot.stat().st_size > 10_000 and table.read_text().count("\n") >= 1 + 6 * 4
    doc = json.loads(out.read_text())
    scheme, doc2 = load_gains(str(out))
    assert scheme.name == "indri" and doc2["verification"]["passed"] is True
    assert set(doc["gains"]) == {"Kp", "Kv", "mu"}
    rows = doc["verification"]["scenarios"]
    tuning = [r for r in rows if r["grid"] == "tuning"]
    moves = doc["task"]["moves"]
    # the largest move at every inertia, the others at the two ends; both directions
    assert len(tuning) == 2 * (3 + 2 * (len(moves) - 1)) and len(rows) == 2 * len(moves) * len({r["J"] for r in rows})
    Js = {r["J"] for r in rows}
    assert min(Js) == pytest.approx(0.5 * TABLE1_J) and max(Js) == pytest.approx(2 * TABLE1_J)
    for r in rows:  # each verified scenario meets the spec in the exact simulation
        assert r["settling_time"] is not None and r["settling_time"] <= SPEC["indri"]
        assert abs(r["final_error"]) <= 1e-3
        assert not r["limit_cycle"]
        assert r["max_torque"] <= doc["task"]["tau_max"] * 1.02
    # tuned beats the hand design on the same grid (worst case over every verified scenario)
    comp = {r["design"]: r for r in doc["comparison"]["table"]}
    assert comp["tuned"]["worst_cost"] < min(r["worst_cost"] for k, r in comp.items() if k != "tuned")
    assert doc["verification"]["worst_cost"] == pytest.approx(comp["tuned"]["worst_cost"])
    # the NLP's predicted cost matches the exact simulation within the stated tolerance
    tol = doc["task"]["spec"]["gap_tol"]
    assert max(r["cost_gap"] for r in tuning if r["move"] == max(moves)) <= tol


def test_indri_gains_simulate_cli(indri_cli, capsys):
    _, out, _, _ = indri_cli
    assert main(["simulate", "--gains", str(out), "--friction", "table1"]) == 0


def test_indri_hand_set_of_the_lead_violates_tau_max():
    """Why the Indri comparison of a design that must stay below the limit uses the hand
    rule at the torque-limited bandwidth; on a drive that clips, the hand set itself."""
    pr = TuneProblem("indri", TABLE1, J_SET, saturation="avoid").resolve()
    ref, label = pr.reference_gains()
    assert pr.Jhat * DEFAULT_GAINS["indri"]["Kp"] * pr.step > pr.tau_max
    assert "hand rule" in label and pr.Jhat * ref["Kp"] * pr.step == pytest.approx(pr.tau_max)
    ref, label = TuneProblem("indri", TABLE1, J_SET).reference_gains()
    assert ref == DEFAULT_GAINS["indri"] and "hand rule" not in label


# ---------------------------------------------------------------- Mallon, through the API
def test_mallon_tuned_verifies(mallon_result):
    res = mallon_result
    assert res.nlp.success, res.nlp.status
    t = res.verification.table
    assert res.passed, res.reason
    assert (t.grid == "dense").sum() >= 4 * 3 * 2 - 6 and len(t) >= 4 * (t.grid == "tuning").sum()
    assert (t.settling_time <= SPEC["mallon"]).all()
    assert (t.final_error.abs() <= 1e-3).all() and not t.stuck.any() and not t.limit_cycle.any()
    assert (t.max_torque <= res.problem.tau_max * 1.02).all()
    s = str(res)
    assert "VERDICT: PASSED" in s and "seed" in s


def test_mallon_beats_seed_and_seed_fails(mallon_result):
    comp = mallon_result.comparison
    tuned, seed = comp.table.iloc[0], comp.table.iloc[1]
    assert (seed.n1, seed.n2, seed.L) == (0.4, 0.02, 80.0)
    assert tuned.worst_cost < seed.worst_cost
    assert not comp.reference.passed  # at J = 0.026 (L = 80 below the rule) the seed does not stay in position
    t = comp.reference.table
    seed = t[np.isclose(t.J, TABLE1_J, rtol=1e-9) & (t.grid == "tuning")]  # geomspace: 0.026 to rounding
    # over 30 s the error the observer rule predicts shows: it leaves its window again or sticks outside it
    assert len(seed) == 2 and not seed.passed.any() and seed.reason.str.contains("window").all()


def test_mallon_L_satisfies_observer_rule(mallon_result):
    L = mallon_result.gains["L"]
    pr = mallon_result.problem
    rule = Mallon(1, 1, 1, Jhat=pr.Jhat, bhat=pr.bhat).observer_gain_rule(TABLE1, pr.Jhat)
    assert rule == pytest.approx((TABLE1.max_slope() - pr.bhat) / pr.Jhat)
    assert pr.Jhat * L + pr.bhat > TABLE1.max_slope()
    assert L >= pr.rule_margin * rule * (1 - 1e-9)
    assert L <= pr.bounds["L"][1] * (1 + 1e-9) <= 1000.0 * (1 + 1e-9)


def test_mallon_nlp_prediction_matches_simulation(mallon_result):
    t = mallon_result.verification.table.query("grid == 'tuning'")
    tol = mallon_result.problem.spec.gap_tol
    assert t.cost_gap.notna().all() and (t.cost_gap <= tol).all()
    assert (t.q_gap < 0.02 * mallon_result.problem.step).all()


def test_nlp_gap_beyond_tolerance_is_a_failure(mallon_result):
    res = mallon_result
    wrong = dataclasses.replace(res.nlp, cost=res.nlp.cost * 1.5)  # a prediction 50 % off
    ver = verify(res.problem, res.gains, wrong, dense=False)
    assert not ver.passed
    assert all("NLP cost" in f for f in ver.failures)


def test_result_dict_is_gains_json(mallon_result):
    doc = json.loads(json.dumps(mallon_result.to_dict(), default=float))
    scheme, _ = load_gains(doc)
    assert scheme.gains() == pytest.approx(mallon_result.gains)
    assert doc["verification"]["passed"] and len(doc["verification"]["scenarios"]) == len(mallon_result.verification.table)


# ---------------------------------------------------------------- failing verification: exit 3
def test_verification_failure_exit_3_writes_report(tmp_path, capsys):
    out = tmp_path / "g.json"
    # a final-error spec that a design kept below the torque limit does not meet at rest (it
    # sticks a few 1e-4 off; the drive's clip lets the gains rise until it does)
    rc = main(["tune", "--scheme", "indri", "--friction", "table1", "--inertia", J_SET, "--final-error", "1e-6",
               "--saturation", "avoid", "--moves", "1", "--no-compare", "--out", str(out), "-q"])
    text = capsys.readouterr().out
    assert rc == 3
    assert "VERDICT: FAILED" in text and "stuck" in text
    doc = json.loads(out.read_text())
    assert doc["passed"] is False and doc["verification"]["passed"] is False


def test_existing_output_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "g.json"
    out.write_text("{}")
    assert main(["tune", "--scheme", "indri", "--friction", "table1", "--inertia", J_SET, "--out", str(out), "-q"]) == 2
    assert out.read_text() == "{}" and "exists" in capsys.readouterr().err


# ---------------------------------------------------------------- slow
@pytest.mark.slow
def test_indri_five_inertias_with_friction_uncertainty():
    res = tune("indri", TABLE1, f"{0.5 * TABLE1_J}:{2 * TABLE1_J}:5", settle=SPEC["indri"], friction_uncertainty="10%")
    assert res.passed, res.reason
    tuned, ref = res.comparison.table.iloc[0], res.comparison.table.iloc[1]
    # a lower cost counts only for a design that passes: the hand rule's cost is the lower one,
    # but it fails most scenarios (docs/performance.md, "figures behind the tests")
    assert tuned.passed and (not ref.passed or tuned.worst_cost < ref.worst_cost)


@pytest.mark.slow  # 4-8 min on one core: the NLP runs into its wall-time limits
def test_mallon_friction_uncertainty_fails_and_says_why():
    """Mallon's compensation uses a fixed friction model: over-compensation (r above the
    plant's level) hunts, under-compensation (below) leaves a stuck band (docs/design.md, r).
    Under +-10 % uncertainty r defaults to the lowest level (0.9), so no plant is
    over-compensated, and the 1.1x level sticks short of the target (1e-2 rad and more on the
    large moves): no gains meet |final error| <= 1e-3 rad. The tuning must not pass and must say
    which scenarios fail, how, and what to change. No spec holds: the default moves reach down
    to 1e-3 rad, which the 1.1x level leaves stuck by half of it or more, and a window of half
    the smallest move is no positioning spec (the rule:
    test_the_spec_that_holds_is_no_window_half_the_smallest_move). The NLP stops at its
    wall-time limits, so the design varies with the machine's load; a soft one also hunts at
    the exactly compensated 0.9x level (which rules out a spec that holds as well), so hunting
    is neither asserted nor ruled out here."""
    from frictune.tune.strategies.frontier import spec_that_holds

    res = tune("mallon", TABLE1, f"{0.5 * TABLE1_J}:{2 * TABLE1_J}:5", settle=SPEC["mallon"],
               friction_uncertainty="10%", compare=False)
    assert not res.passed
    assert res.problem.r == pytest.approx(0.9)
    v = res.verification
    t = v.table
    bad = t[~t.passed]
    why = f"{res.gains}: {res.reason}"
    assert bad[bad.scale == 1.1].stuck.any(), why
    smallest = t.move.abs().min()
    small = t[(t.scale == 1.1) & (t.move.abs() == smallest)]
    assert small.stuck.any() and small.final_error.abs().max() >= 0.5 * smallest, why
    assert spec_that_holds(res.problem, res.gains, [v]) is None and res.frontier is None, why
    failures = f"{len(bad)} of {len(t)} scenarios fail the spec in the continuous loop (first: {v.failures[0]})"
    assert failures in res.reason
    assert "under-compensated (a stuck band); narrow --friction-uncertainty or relax --final-error" in res.reason


@pytest.mark.slow  # ~30 s
def test_mallon_settle_05_is_met_and_verified():
    """Settle 0.5 s over [0.013, 0.052] with every default move and the drive's clip is met,
    and it is the exact verification that says so: every scenario in its window for good
    within 0.5 s, the interval search between the grid points too (the tuned design settles
    in about 0.31 s). A request out of reach: the next test."""
    res = tune("mallon", TABLE1, J_SET, settle=0.5, compare=False)
    assert res.passed, res.reason
    assert res.search, "the interval search runs once the grid passes"
    for v in [res.verification, *res.search]:
        t = v.table
        assert v.passed and t.passed.all() and t.settling_time.max() <= 0.5, v.failures
    assert res.frontier is None and res.reason == ""


@pytest.mark.slow  # ~2.5 min: the settle and torque frontiers
def test_mallon_settle_022_is_not_reachable_and_says_what_is():
    """0.22 s lies above the physical bound (0.203 s: full torque over the 1 rad move at
    J=0.052, so the request reaches the NLP rather than being refused before it) and below
    every design verified so far (0.251 s and slower): the tuning must not pass, its own design
    must fail by settling, and the answer is the settle frontier's design, its worst settling
    time as the exact verification measured it."""
    settle = 0.22
    res = tune("mallon", TABLE1, J_SET, settle=settle, compare=False)
    assert res.problem.settle_bound() < settle
    assert not res.passed
    t = res.verification.table
    assert (~(t.settling_time <= settle)).any() and t.reason.str.contains("settles in|never in its").any()
    s = res.frontier.settle
    assert s.passes_rest and s.value == s.measured()["settle"] > settle, res.reason
    assert f"settling <= {settle:g} s over J in [0.013, 0.052]" in res.reason and "is not reachable" in res.reason
    assert f"the best verified design settles in {s.value:.3g} s" in res.reason


def test_with_re_derives_the_defaults_from_the_changed_specification():
    """Issue 14, defect 7b: the problem is a frozen specification; with_() changes the
    specification and resolves again, so derived defaults follow (before: with_(horizon=6)
    raised because the old verify_horizon 5 s < 6 s stayed, and a new inertia set kept the
    old Jhat)."""
    pr = TuneProblem("indri", TABLE1, "0.013:0.052:3").resolve()
    assert pr.verify_horizon == 30.0 and pr.Jhat == pytest.approx(0.026)  # max(30 s, 2.5 x the 2 s horizon)
    longer = pr.with_(horizon=20.0)
    assert longer.verify_horizon == pytest.approx(50.0)
    heavier = pr.with_(inertias="0.02:0.08:3")
    assert heavier.Jhat == pytest.approx(0.04) and heavier.inertias[-1] == pytest.approx(0.08)
    explicit = TuneProblem("indri", TABLE1, "0.013:0.052:3", Jhat=0.03).with_(inertias="0.02:0.08:3")
    assert explicit.Jhat == 0.03  # a value the user gave is kept
    with pytest.raises(dataclasses.FrozenInstanceError):
        pr.horizon = 3.0


def test_the_in_position_window_and_its_floor():
    """max(band x |move|, floor): 2 counts on a 16-bit drive; without an encoder a tenth of
    the smallest move, but one move alone keeps its 2 % window; --in-position wins."""
    smp = Sampling(1e-3, counts=65536)
    drive = TuneProblem("indri", TABLE1, J_SET, sampling=smp)
    assert drive.window(1.0) == pytest.approx(0.02) and drive.window(1e-3) == pytest.approx(2 * smp.step)
    free = TuneProblem("indri", TABLE1, J_SET)
    assert free.window(1e-3) == pytest.approx(1e-4) and free.window(0.1) == pytest.approx(2e-3)
    one = TuneProblem("indri", TABLE1, J_SET, moves=[1.0])
    assert one.window(1.0) == pytest.approx(0.02)
    given = TuneProblem("indri", TABLE1, J_SET, sampling=smp, spec=Spec(in_position=5e-4))
    assert given.window(1e-3) == 5e-4 and given.window(1.0) == pytest.approx(0.02)


def test_the_spec_that_holds_is_no_window_half_the_smallest_move():
    """A window that holds every final error is an answer only while it is a positioning
    spec: from half the smallest move on (a design stopping 0.875 rad short of a 1 rad move
    was once answered with '--in-position 0.919'), there is none."""
    from types import SimpleNamespace

    import pandas as pd

    from frictune.simulation.results import SimulationResult
    from frictune.tune.strategies.frontier import spec_that_holds

    def case(move, err):
        t = np.linspace(0.0, 5.0, 501)
        q = np.minimum(t, 1.0) * (move + err)
        return SimulationResult(t, q, np.where(t < 1.0, move + err, 0.0), np.zeros_like(t), np.zeros((t.size, 1)),
                                move, 0.0)

    pr = SimpleNamespace(window_floor=1.92e-4, spec=SimpleNamespace(band=0.02))

    def ver(errs):
        moves = [1.0, 1e-3]
        table = pd.DataFrame({"diverged": False, "limit_cycle": False, "final_error": errs, "move": moves})
        return SimpleNamespace(table=table, results=[case(m, e) for m, e in zip(moves, errs)])

    held = spec_that_holds(pr, {}, [ver([4e-4, 1e-5])])  # 1.05 x 4e-4 = 4.2e-4 < half of 1 mrad
    assert held is not None and held["in_position"] == pytest.approx(4.2e-4) and held["move"] == 1.0
    assert held["settle_in_band"] == pytest.approx(0.98, abs=0.011)  # the 1 rad move into its 2 % window
    assert spec_that_holds(pr, {}, [ver([4.9e-4, 1e-5])]) is None  # 5.15e-4: over half the 1 mrad move
    assert spec_that_holds(pr, {}, [ver([0.875, 1e-5])]) is None


@pytest.mark.parametrize("frontier_settles, expected", [(None, 2.83), (1.2, 1.2), (3.5, 2.83)])
def test_settle_frontier_answers_with_the_start_when_its_solve_ends_worse(frontier_settles, expected):
    """The settle frontier keeps the fastest verified design among its own and the one it
    started from (with --delay 2 its NLP once failed while the start, 25 small-move
    failures of a 0.5 s spec, settled everything in 2.83 s: 'no design was found')."""
    from types import SimpleNamespace

    import pandas as pd

    from frictune.tune.strategies.frontier import settle_frontier
    from frictune.verification.verdict import Criteria

    @dataclasses.dataclass(frozen=True)
    class Targets:
        objective: str = "cost"

    def table(settle, diverged=False):
        return pd.DataFrame({"passed": [False], "diverged": [diverged], "limit_cycle": [False],
                             "final_error": [0.0 if not diverged else np.inf], "window": [1e-4],
                             "settling_time": [np.nan if settle is None else settle], "max_torque": [1.0]})

    start = {"Kp": 1.0}
    started = [SimpleNamespace(table=table(2.83), passed=False, sampling=None)]
    own = SimpleNamespace(gains={"Kp": 2.0})
    tuner = SimpleNamespace(
        targets=Targets(), say=lambda *a: None, act=lambda *a, **k: None,
        problem=SimpleNamespace(spec=SimpleNamespace(final_error=None, settle=0.5, tau_tol=0.0), tau_max=2.0,
                                criteria=lambda sampled=True: Criteria(max_settling_time=0.5)),
        solve=lambda start=None, targets=None: own,
        verify=lambda gains, sol, label=None: [SimpleNamespace(table=table(frontier_settles,
                                                                           diverged=frontier_settles is None),
                                                               sampling=None)])
    p = settle_frontier(tuner, start=start, candidates=[(start, started, "sol0")])
    assert p.passes_rest and p.value == pytest.approx(expected)
    assert p.gains == (start if expected == 2.83 else own.gains)
    assert p.solution == ("sol0" if expected == 2.83 else own)
    alone = settle_frontier(tuner, start=start)  # without the start's verification: the solve alone
    assert alone.passes_rest == (frontier_settles is not None)


@pytest.mark.parametrize("success, met_band, resolves", [(False, False, 1), (True, False, 3), (False, True, 3)])
def test_frontier_rounds_end_when_the_re_solve_meets_the_band_from_no_start(success, met_band, resolves):
    """A frontier round whose re-solve (from the current gains, then from the linear design)
    neither succeeds nor meets the band leaves no design to act on: its verification is the
    last (the 100 Hz resonance with delay 2 spent two more rounds of about 2 min each per
    frontier there). A re-solve that succeeds, or meets the band, lets the rounds go on."""
    from types import SimpleNamespace

    import pandas as pd

    from frictune.tune.strategies import frontier
    from frictune.verification.verdict import Criteria

    @dataclasses.dataclass(frozen=True)
    class Targets:
        objective: str = "cost"

    calls = {"verify": 0, "resolve": 0}
    failing = SimpleNamespace(passed=False, sampling=None, table=pd.DataFrame(
        {"passed": [False], "diverged": [False], "limit_cycle": [False], "final_error": [0.0], "window": [1e-4],
         "settling_time": [0.9], "max_torque": [1.0]}))

    def verify(gains, sol, label=None):
        calls["verify"] += 1
        return [failing]

    def resolve_after(rnd, gains):
        calls["resolve"] += 1
        return SimpleNamespace(gains={"Kp": 1.0}, success=success, met_band=met_band)

    tuner = SimpleNamespace(targets=Targets(), say=lambda *a: None, verify=verify, resolve_after=resolve_after,
                            solve=lambda start=None, targets=None: SimpleNamespace(gains={"Kp": 2.0}),
                            act=lambda bad, index, ignore=(): SimpleNamespace(index=index),
                            problem=SimpleNamespace(criteria=lambda sampled=True: Criteria(max_settling_time=0.5)))
    p = frontier._refined(tuner, "settle", ("settle",), 3, None)
    assert calls == {"verify": resolves + 1, "resolve": resolves} and len(p.rounds) == resolves


@pytest.mark.parametrize("settle, horizon, rerun", [(0.45, 2.0, "rerun with --settle 0.459)"),
                                                     (2.83, 2.0, "rerun with --settle 2.89 --horizon 3.4)")])
def test_frontier_rerun_names_the_horizon_a_longer_settle_needs(settle, horizon, rerun):
    """The printed rerun is one the problem accepts: a settling spec of 0.9 x the tuning
    horizon or more is refused (exit 2), so the advice carries the --horizon it needs."""
    from types import SimpleNamespace

    from frictune.tune.strategies.frontier import Frontier, FrontierPoint

    pr = SimpleNamespace(scheme="indri", moves=[1.0], horizon=horizon, tau_max=2.0,
                         spec=SimpleNamespace(settle=0.4))
    point = FrontierPoint(value=settle, gains={"Kp": 1.0}, verification=[], solution=None, rounds=[],
                          passes_rest=True, seconds=0.0)
    msg = Frontier(settle=point).message(pr, "settling <= 0.4 s")
    assert msg.endswith(rerun), msg
    words = msg.split("rerun with ")[1].rstrip(")").split()
    args = dict(zip(words[::2], map(float, words[1::2])))
    assert args["--settle"] >= settle and args["--settle"] < 0.9 * args.get("--horizon", horizon)
