"""Hardening at the boundary (issue 14), classes 1-5 and 7a: every bad input a one-line
answer naming the file, key or option, exit 2, and the output folder exactly as it was.

Every case runs the CLI in-process (``frictune.cli.main``) in an empty working folder and
asserts the exit code, a single stderr line with the words that name the culprit and the
remedy, and an unchanged folder (a snapshot of every file's bytes before and after). Tune
and identify cases fail in the validation layer before any solve: the solver entry points
are replaced by a function that fails the test if it is ever reached.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from frictune.cli import main
from frictune.model.friction import Friction
from frictune.outputs import OutputPlan
from frictune.validate import MAX_CONTROL_SAMPLES

REPO = Path(__file__).resolve().parent.parent
TABLE1_CSV = REPO / "data" / "table1_steady_state.csv"
EMPS = REPO / "data" / "emps" / "DATA_EMPS.mat"


# --------------------------------------------------------------------------- helpers
def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"<dir>")
            for p in sorted(folder.rglob("*"))}


def refused(capsys, folder: Path, args: list[str], *words: str, code: int = 2) -> str:
    """Run ``frictune args`` and check the contract; return the error line."""
    before = snapshot(folder)
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == code, (rc, err)
    assert len(lines) == 1, err
    assert "Traceback" not in err and "Warning" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert snapshot(folder) == before, "the output folder changed"
    return lines[0]


@pytest.fixture
def work(tmp_path, monkeypatch):
    """An empty working folder with a few input files next to it (not inside)."""
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    run = tmp_path / "run"
    run.mkdir()
    monkeypatch.chdir(run)
    return run, inputs


@pytest.fixture
def no_solve(monkeypatch):
    """Tuning and fitting must not start: the checks come first."""
    import frictune.identify.dynamic.solve as dyn
    import frictune.identify.static.cli as scli
    import frictune.tune as tune_pkg

    def boom(*a, **k):
        raise AssertionError("the solver was reached: the check must come before any work")

    monkeypatch.setattr(tune_pkg, "tune", boom)
    monkeypatch.setattr(dyn, "fit_dynamic", boom)
    monkeypatch.setattr(scli, "fit_static", boom)


def friction_doc(**changes) -> dict:
    d = Friction.preset("table1").to_dict()
    for path, val in changes.items():
        side, key = path.split("__")
        d[side][key] = val
    return d


def write_json(path: Path, doc) -> Path:
    path.write_text(json.dumps(doc))
    return path


GAINS = {"scheme": "indri", "gains": {"Kp": 900.0, "Kv": 60.0, "mu": 50.0}, "Jhat": 0.026}
SIM = ["simulate", "--scheme", "indri", "--horizon", "0.2"]
TUNE = ["tune", "--scheme", "indri", "--friction", "table1", "--inertia", "0.013:0.052:3", "-q", "--moves", "1"]


# --------------------------------------------------------------------------- class 1
def test_class1_identify_static_bad_plot_format_writes_nothing(work, capsys):
    run, _ = work
    refused(capsys, run, ["identify", "static", TABLE1_CSV, "--out", "F.json", "--plot", "P.xyz"],
            "--plot", "P.xyz", "xyz", "png")


def test_class1_simulate_bad_plot_format_writes_nothing(work, capsys):
    run, _ = work
    refused(capsys, run, [*SIM, "--out", "F.json", "--plot", "P.xyz"], "--plot", "P.xyz", "xyz")


def test_class1_simulate_out_and_plot_same_file(work, capsys):
    run, _ = work
    refused(capsys, run, [*SIM, "--out", "x.json", "--plot", "x.json"], "--plot", "x.json")


def test_class1_identify_failing_plot_leaves_neither_json_nor_csv(work, capsys, monkeypatch):
    from frictune.identify.static.result import StaticFit

    def broken(self, path=None, **kw):
        raise RuntimeError("the figure could not be drawn")

    monkeypatch.setattr(StaticFit, "plot", broken)
    run, _ = work
    refused(capsys, run, ["identify", "static", TABLE1_CSV, "-q", "--out", "f.json", "--table", "f.csv", "--plot",
                          "f.png"], "could not be drawn", code=1)


def test_class1_two_outputs_on_one_file_refused(tmp_path):
    """Clashes are found by the file, not the spelling (a symlink, './', '..')."""
    from frictune.errors import InputError

    (tmp_path / "sub").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "sub")
    plan = OutputPlan()
    plan.add("--out", tmp_path / "sub" / "r.json")
    with pytest.raises(InputError, match=r"--summary .* is also the --out file"):
        plan.add("--summary", tmp_path / "link" / ".." / "sub" / "r.json")


def test_class1_failing_writer_leaves_no_output(work, capsys, monkeypatch):
    """The plot fails while the outputs are written: the JSON written before it is gone too."""
    from frictune.simulation import results

    def broken(self, path=None):
        raise RuntimeError("the figure could not be drawn")

    monkeypatch.setattr(results.SimulationResult, "plot", broken)
    run, _ = work
    refused(capsys, run, [*SIM, "--out", "r.json", "--plot", "r.png"], "could not be drawn", code=1)


def test_class1_output_plan_commits_all_or_nothing(tmp_path):
    keep = tmp_path / "b.csv"
    keep.write_text("user's file")
    plan = OutputPlan(force=True)
    plan.add("--out", tmp_path / "a.json", suffixes=(".json",))
    plan.add("--table", keep, suffixes=(".csv",))
    plan.add("--plot", tmp_path / "c.png", figure=True)
    plan.put_json("--out", {"x": 1})
    plan.put_text("--table", "new")

    def fail(p):
        raise OSError(28, "No space left on device")

    plan.put("--plot", fail)
    with pytest.raises(OSError):
        plan.commit()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.csv"] and keep.read_text() == "user's file"
    plan.put("--plot", lambda p: p.write_bytes(b"png"))
    written = plan.commit()
    assert [p.name for p in written] == ["a.json", "b.csv", "c.png"] and keep.read_text() == "new"
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1}
    assert (tmp_path / "a.json").stat().st_mode & 0o644 == 0o644  # an ordinary file, not mkstemp's 0600


# --------------------------------------------------------------------------- class 2
def test_class2_tune_out_is_a_folder(work, capsys, no_solve):
    run, _ = work
    (run / "results").mkdir()
    refused(capsys, run, [*TUNE, "--out", "results"], "--out", "results", "is a folder")


def test_class2_tune_out_in_missing_folder(work, capsys, no_solve):
    run, _ = work
    refused(capsys, run, [*TUNE, "--table", "nowhere/v.csv"], "--table", "nowhere", "does not exist")


def test_class2_identify_out_under_a_file(work, capsys, no_solve):
    run, inputs = work
    (run / "notes.txt").write_text("a file, not a folder")
    refused(capsys, run, ["identify", "static", TABLE1_CSV, "--out", "notes.txt/fit.json"],
            "--out", "notes.txt", "not a folder")


@pytest.mark.skipif(sys.platform != "linux", reason="a folder no one may write: /proc on Linux")
def test_class2_unwritable_folder(work, capsys, no_solve):
    run, _ = work
    if os.geteuid() != 0:  # an ordinary user: a read-only folder of our own
        ro = run / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        target = "ro/g.json"
    else:  # root writes anywhere, except in /proc
        target = "/proc/frictune-test-gains.json"
    try:
        refused(capsys, run, [*TUNE, "--out", target], "--out", "cannot write in the folder")
    finally:
        if os.geteuid() != 0:
            (run / "ro").chmod(0o755)


def test_class2_existing_output_refused_before_the_work(work, capsys, no_solve):
    run, _ = work
    (run / "fit.json").write_text("precious")
    refused(capsys, run, ["identify", "static", TABLE1_CSV, "--out", "fit.json"], "--out", "fit.json", "--force")


def test_class2_output_over_an_input_refused_even_with_force(work, capsys, no_solve):
    run, _ = work
    (run / "t.csv").write_bytes(TABLE1_CSV.read_bytes())
    refused(capsys, run, ["identify", "static", "t.csv", "--table", "t.csv", "--force"], "--table", "input file")


def test_class2_verify_summary_in_missing_folder(work, capsys):
    run, inputs = work
    g = write_json(inputs / "g.json", {**GAINS, "task": {"inertias": [0.02, 0.03]}})
    refused(capsys, run, ["study", g, "--out", "r.csv", "--summary", "none/s.json"], "--summary", "does not exist")


# --------------------------------------------------------------------------- class 3
@pytest.mark.parametrize("key, value, words", [
    ("positive__Fs", True, ("positive.Fs", "true", "boolean")),
    ("positive__Fc", [0.5], ("positive.Fc", "[0.5]", "list")),
    ("negative__vs", "0.08", ("negative.vs", "'0.08'", "text")),
    ("negative__B", 1e300, ("negative.B", "1e+300", "beyond")),
    ("positive__beta", None, ("positive.beta", "null")),
], ids=["true", "list", "string", "1e300", "null"])
def test_class3_friction_json_values(work, capsys, key, value, words):
    run, inputs = work
    f = write_json(inputs / "f.json", friction_doc(**{key: value}))
    refused(capsys, run, [*SIM, "--friction", f, "--out", "r.json"], str(f), *words)


def test_class3_friction_json_unknown_key(work, capsys):
    run, inputs = work
    d = friction_doc()
    d["positive"]["Fss"] = 0.5
    f = write_json(inputs / "f.json", d)
    refused(capsys, run, [*SIM, "--friction", f], str(f), "unknown key 'Fss'")


@pytest.mark.parametrize("doc, words", [
    ({**GAINS, "scheme": ["indri"]}, ("scheme", '["indri"]', "not a scheme")),
    ({**GAINS, "gains": {"Kp": "900", "Kv": 60, "mu": 50}}, ("gains.Kp", "'900'", "text")),
    ({**GAINS, "gains": {"Kp": 1e300, "Kv": 60, "mu": 50}}, ("gains.Kp", "beyond")),
    ({**GAINS, "Jhat": True}, ("Jhat", "true")),
    ({**GAINS, "task": {"step": "one radian"}}, ("task.step", "text")),
    ({**GAINS, "friction": friction_doc(positive__Fs=[1])}, ("friction", "positive.Fs", "list")),
], ids=["scheme-list", "gain-text", "gain-1e300", "jhat-bool", "step-text", "friction-list"])
def test_class3_gains_json_values(work, capsys, doc, words):
    run, inputs = work
    g = write_json(inputs / "g.json", doc)
    refused(capsys, run, ["simulate", "--gains", g, "--horizon", "0.2", "--out", "r.json"], str(g), *words)


@pytest.mark.parametrize("args, words", [
    (["--gains", "Kp=1e300"], ("--gains Kp", "beyond")),
    (["--jhat", "1e300"], ("--jhat", "1e+300")),
    (["--step", "1e300"], ("--step", "1e+300")),
    (["--inertia", "nan"], ("--inertia", "nan")),
], ids=["gain", "jhat", "step", "inertia-nan"])
def test_class3_absurd_options(work, capsys, args, words):
    run, _ = work
    refused(capsys, run, [*SIM, *args, "--out", "r.json"], *words)


def test_class3_csv_value_beyond_any_drive(work, capsys, no_solve):
    run, inputs = work
    text = TABLE1_CSV.read_text().splitlines()
    text[3] = "0.016085,1e300"
    (inputs / "big.csv").write_text("\n".join(text) + "\n")
    refused(capsys, run, ["identify", "static", inputs / "big.csv", "--out", "f.json"],
            "big.csv", "column 'torque [N m]' data row 3", "beyond")


def _emps_like(path: Path, **changes) -> Path:
    d = {k: v for k, v in scipy.io.loadmat(str(EMPS)).items() if not k.startswith("__")}
    n = 300
    d = {k: (v[:n] if v.shape[0] > 1 else v) for k, v in d.items()}
    d.update(changes)
    scipy.io.savemat(str(path), d)
    return path


@pytest.mark.parametrize("changes, words", [
    ({"gtau": "thirty-five"}, ("gtau", "text")),
    ({"gtau": np.zeros((0, 0))}, ("gtau", "empty")),
    ({"qm": None}, ("'qm'", "complex")),
], ids=["text-gtau", "empty-gtau", "complex-qm"])
def test_class3_mat_files(work, capsys, no_solve, changes, words):
    run, inputs = work
    if changes.get("qm", 1) is None:
        qm = scipy.io.loadmat(str(EMPS))["qm"][:300]
        changes = {"qm": qm + 1e-3j}
    p = _emps_like(inputs / "rec.mat", **changes)
    refused(capsys, run, ["identify", "dynamic", p, "--out", "d.json"], "rec.mat", *words)


def test_class3_mat_readers_of_both_identifications(tmp_path):
    """The static plateau reader (read_emps) applies the same checks as the dynamic one."""
    from frictune.errors import InputError
    from frictune.identify import read_emps

    p = _emps_like(tmp_path / "rec.mat", gtau=np.array([[35.15 + 2j]]))
    with pytest.raises(InputError, match=r"rec.mat: variable 'gtau'.*complex"):
        read_emps(p)


# --------------------------------------------------------------------------- class 4
def test_class4_horizon_beyond_memory(work, capsys):
    run, _ = work
    refused(capsys, run, [*SIM, "--horizon", "1e9", "--out", "r.csv"], "--horizon", "memory", "--dt")


def test_class4_sample_time_too_fine(work, capsys):
    run, _ = work
    refused(capsys, run, [*SIM, "--horizon", "5", "--sample-time", "1e-9"], "--sample-time", "controller samples",
            "5,000,000,000", f"{MAX_CONTROL_SAMPLES:,}")
    refused(capsys, run, [*SIM, "--sample-time", "1e-9"], "--sample-time 1e-09", "memory", "raise --sample-time")


def test_class4_tune_sample_time_too_fine_for_its_verification(work, capsys, no_solve):
    """tune at 1 ns ran the NLP, then its sampled verification (3e10 samples a scenario
    over the 30 s horizon) until killed; the verification horizon is checked with the
    sampling before any work."""
    run, _ = work
    refused(capsys, run, [*TUNE, "--sample-time", "1e-9", "--out", "g.json"], "--verify-horizon 30 s",
            "--sample-time 1e-09", "30,000,000,000")
    refused(capsys, run, [*TUNE, "--sample-time", "40", "--out", "g.json"], "--sample-time 40", "longer than --verify-horizon")
    refused(capsys, run, [*TUNE, "--sample-time", "10", "--out", "g.json"], "--sample-time 10", "longer than --horizon")


def test_class4_sample_time_longer_than_horizon(work, capsys):
    run, _ = work
    refused(capsys, run, [*SIM, "--sample-time", "1"], "--sample-time 1", "longer than --horizon")


def test_class4_batch_steps(work, capsys):
    run, _ = work
    refused(capsys, run, [*SIM, "--simulator", "batch", "--dt", "1e-10"], "--dt", "fixed steps")


def test_class4_inertia_count_refused_before_allocating(work, capsys, no_solve):
    run, _ = work
    refused(capsys, run, [*TUNE, "--inertia", "0.01:0.05:1000000"], "0.01:0.05:1000000", "1,000,000", "1000")


def test_class4_tuning_nlp_too_large(work, capsys, no_solve):
    run, _ = work
    refused(capsys, run, [*TUNE, "--inertia", "0.01:0.05:400"], "tuning scenarios", "--intervals", "24,000")


def test_class4_verify_gain_grid_count(work, capsys):
    run, inputs = work
    g = write_json(inputs / "g.json", {**GAINS, "task": {"inertias": [0.02, 0.03]}})
    refused(capsys, run, ["study", g, "--out", "r.csv", "--gain-grid", "Kp=100:4000:100000000"],
            "--gain-grid", "100,000,000")


def test_class4_verify_chunk_memory(work, capsys):
    run, inputs = work
    g = write_json(inputs / "g.json", {**GAINS, "task": {"inertias": [0.02, 0.03]}})
    refused(capsys, run, ["study", g, "--out", "r.csv", "--samples", "1000000", "--chunk-size", "1000000",
                          "--horizon", "100", "--workers", "1"], "memory", "runs")


# --------------------------------------------------------------------------- class 5
@pytest.mark.parametrize("args, words", [
    (["--max-iter", "-5"], ("--max-iter -5", ">= 1", "IPOPT")),
    (["--max-iter", "0"], ("--max-iter 0", ">= 1")),
    (["--substeps", "-2"], ("--substeps -2", ">= 1")),
    (["--substeps", "0"], ("--substeps 0", "leave it out")),
    (["--decimate", "0"], ("--decimate 0",)),
    (["--eps", "-1"], ("--eps -1", "> 0")),
], ids=["max-iter-neg", "max-iter-0", "substeps-neg", "substeps-0", "decimate-0", "eps-neg"])
def test_class5_dynamic_solver_options(work, capsys, no_solve, args, words):
    run, _ = work
    refused(capsys, run, ["identify", "dynamic", "emps", "--out", "d.json", *args], *words)


def test_class5_verify_workers_zero(work, capsys):
    run, inputs = work
    g = write_json(inputs / "g.json", {**GAINS, "task": {"inertias": [0.02, 0.03]}})
    refused(capsys, run, ["study", g, "--out", "r.csv", "--workers", "0"], "--workers 0", ">= 1",
            "leave it out")


@pytest.mark.parametrize("args, words", [
    (["--bounds", "Kp=5"], ("--bounds item 'Kp=5'", "NAME=LO:HI")),
    (["--bounds", "Kp=0:1e300"], ("--bounds Kp", "beyond")),
    (["--intervals", "0"], ("--intervals 0", ">= 20")),
    (["--max-rounds", "0"], ("--max-rounds 0", ">= 1")),
    (["--rule-margin", "0.5"], ("--rule-margin 0.5", ">= 1")),
], ids=["bounds-form", "bounds-1e300", "intervals", "max-rounds", "rule-margin"])
def test_class5_tune_options(work, capsys, no_solve, args, words):
    run, _ = work
    refused(capsys, run, [*TUNE, "--out", "g.json", *args], *words)


# --------------------------------------------------------------------------- class 7a
def test_class7a_simulate_uses_the_friction_stored_in_the_gains_file(work, capsys):
    """Fails without the fix: simulate used the table1 preset whatever GAINS.json held."""
    run, inputs = work
    tuned = Friction.preset("table1").scaled(Fs=1.5, Fc=1.5)
    g = write_json(inputs / "g.json", {**GAINS, "friction": tuned.to_dict()})
    rc = main(["simulate", "--gains", str(g), "--horizon", "0.5", "--out", "r.json"])
    out = capsys.readouterr().out
    assert rc == 0 and f"friction: stored in {g}" in out
    used = Friction.from_dict(json.loads((run / "r.json").read_text())["plant"]["friction"])
    assert used.positive.to_dict() == tuned.positive.to_dict()
    assert used.negative.to_dict() == tuned.negative.to_dict()
    assert used.positive.Fs != Friction.preset("table1").positive.Fs
    # --friction still wins, and says so
    rc = main(["simulate", "--gains", str(g), "--friction", "table1", "--horizon", "0.5"])
    assert rc == 0 and "friction: preset table1" in capsys.readouterr().out


# --------------------------------------------------------------------------- warnings
def test_library_warnings_are_said_in_the_tools_words(work, capsys, monkeypatch):
    import warnings

    import frictune.simulation.simulate as sim

    real = sim.simulate

    def noisy(*a, **k):
        warnings.warn("overflow encountered in multiply", RuntimeWarning)
        warnings.warn("overflow encountered in multiply", RuntimeWarning)
        return real(*a, **k)

    monkeypatch.setattr(sim, "simulate", noisy)
    rc = main([*SIM])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 0
    assert err == [l for l in err if l.startswith("warning: a computation overflowed")] and len(err) == 1


# --------------------------------------------------------------------------- issue 20: moves, windows, Ms
@pytest.mark.parametrize("args,words", [
    (["--moves", "0"], ("--moves", "> 0")),
    (["--moves", "inf"], ("--moves", "finite")),
    (["--moves", "nan,1"], ("--moves", "finite")),
    (["--moves", "1:0.001:4"], ("--moves", "hi < lo")),
    (["--moves", "0.001:1:0"], ("--moves", "count n")),
    (["--in-position", "0"], ("--in-position",)),
    (["--in-position", "-1e-4"], ("--in-position",)),
    (["--in-position", "2counts"], ("--in-position", "encoder")),
    (["--max-sensitivity", "1"], ("--max-sensitivity",)),
    (["--max-sensitivity", "0.5"], ("--max-sensitivity",)),
], ids=["move-0", "move-inf", "move-nan", "lo>hi", "count-0", "window-0", "window-neg", "counts-no-encoder",
        "ms-1", "ms-below-1"])
def test_issue20_bad_moves_windows_and_ms_are_refused_naming_the_option(work, capsys, no_solve, args, words):
    """A move of 0 or not finite, lo > hi, a window of 0 or less, a window in counts
    without an encoder, --max-sensitivity at or below 1: one line naming the option,
    exit 2, nothing written, before any solve."""
    run, _ = work
    tune = [a for a in TUNE if a not in ("--moves", "1")] if "--moves" in args else TUNE
    refused(capsys, run, [*tune, *args, "--out", "g.json"], *words)
