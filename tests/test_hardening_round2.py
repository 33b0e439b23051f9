"""Hardening, second round (issue 22): the classes of malformed input that still escaped.

Each class has its decision and at least three cases of its own, in the style of
tests/test_hardening_boundary.py: the CLI runs in-process in an empty working folder; a
refusal is exit 2 with one stderr line naming the file and key path, or the option, and
what to do, and the folder (inputs beside it too, for the store cases) byte for byte as
it was. Cases that would need a solve or a simulation are refused before it: the entry
points are replaced by a function that fails the test when reached.
"""

from __future__ import annotations

import gzip
import json
import sys
from pathlib import Path

import pytest

from frictune.cli import main
from frictune.errors import InputError
from frictune.model.friction import Friction
from frictune.validate import MAX_INTERVALS, MIN_INTERVALS, MIN_POSITIVE, option, real

from test_hardening_boundary import GAINS, TABLE1_CSV, TUNE, no_solve, refused, snapshot, work, write_json  # noqa: F401

LINUX = sys.platform.startswith("linux")
FRICTION = Friction.preset("table1").to_dict()
S16 = {"Ts": 1e-3, "counts": 65536, "resolution": None, "delay": 0, "velocity_filter": None, "observer": "exact"}
#: a sampled Indri design as tune writes it (the demo's gains, rounded)
SAMPLED = {"scheme": "indri", "gains": {"Kp": 76.176, "Kv": 14.436, "mu": 52.128}, "Jhat": 0.026,
           "friction": FRICTION,
           "task": {"inertias": [0.026], "step": 1.0, "directions": [1.0, -1.0], "verify_horizon": 1.0,
                    "spec": {"settle": 0.5, "final_error": 1e-3, "band": 0.02}, "sampling": dict(S16)}}
MALLON = {"scheme": "mallon", "gains": {"n1": 2.3445, "n2": 0.30565, "L": 585.11}, "Jhat": 0.026, "bhat": 0.0809,
          "friction": FRICTION, "task": SAMPLED["task"]}
LONG = "n" * 300


def changed(doc: dict, path: str, value) -> dict:
    d = json.loads(json.dumps(doc))
    cur = d
    keys = path.split(".")
    for k in keys[:-1]:
        cur = cur[k]
    cur[keys[-1]] = value
    return d


@pytest.fixture
def no_work(monkeypatch, no_solve):  # noqa: F811 - the fixture of test_hardening_boundary, extended
    """Neither a solve nor a study's runs nor an export's test runs may start (the names are
    replaced where they are called, in modules imported before)."""
    import frictune.codegen.export as exp
    import frictune.studies.study as study

    def boom(*a, **k):
        raise AssertionError("the work was reached: the check must come before it")

    monkeypatch.setattr(study, "run_study", boom)
    monkeypatch.setattr(exp, "test_vectors", boom)


# --------------------------------------------------------------------------- class A: exit 1 -> exit 2
#: an output name too long for the file system: refused when the command starts, not
#: "unexpected error: OSError: File name too long" after the work
@pytest.mark.parametrize("args, opt", [
    (["simulate", "--scheme", "indri", "--out", LONG + ".json"], "--out"),
    (["simulate", "--scheme", "indri", "--plot", LONG + ".png"], "--plot"),
    ([*TUNE, "--out", LONG + ".json"], "--out"),
    (["identify", "static", str(TABLE1_CSV), "--table", LONG + ".csv"], "--table"),
    (["demo", "-q", "--out", LONG], "--out"),
    (["export", "IN/g.json", "--out", LONG], "--out"),
    (["study", "IN/g.json", "--out", "r.csv", "--summary", LONG + ".json"], "--summary"),
], ids=["simulate-out", "simulate-plot", "tune-out", "static-table", "demo-out", "export-out", "study-summary"])
def test_classA_output_name_too_long_for_the_file_system(work, capsys, no_work, args, opt):
    run, inputs = work
    write_json(inputs / "g.json", SAMPLED)
    args = [a.replace("IN/", f"{inputs}/") for a in args]
    refused(capsys, run, args, opt, "bytes long", "this file system allows", "shorter name")


@pytest.mark.skipif(not LINUX, reason="/proc: a folder that exists and takes no new file")
@pytest.mark.parametrize("args, opt", [
    (["simulate", "--scheme", "indri", "--out", "/proc/x.json"], "--out"),
    ([*TUNE, "--out", "/proc/frictune-g.json"], "--out"),
    (["export", "IN/g.json", "--out", "/proc/frictune-ctrl"], "--out"),
    (["study", "IN/g.json", "--out", "r.csv", "--summary", "/proc/frictune-s.json"], "--summary"),
    (["demo", "-q", "--out", "/proc/frictune-demo"], "--out"),
], ids=["simulate", "tune", "export", "study", "demo"])
def test_classA_unwritable_output_folder_found_before_the_work_in_its_own_words(work, capsys, no_work, args, opt):
    """Fails without the fix: export wrote its test vectors, then ended with exit 1; the
    others said "No such file or directory" of a folder that exists."""
    run, inputs = work
    write_json(inputs / "g.json", SAMPLED)
    line = refused(capsys, run, [a.replace("IN/", f"{inputs}/") for a in args], opt, "cannot write in the folder /proc",
                   "accepts no new files")
    assert "No such file or directory" not in line


@pytest.mark.parametrize("doc, words", [
    (changed(SAMPLED, "task.sampling.counts", "65536"), ("task.sampling.counts", "'65536'", "text")),
    (changed(SAMPLED, "task.sampling.delay", "1"), ("task.sampling.delay", "text", "whole number")),
    (changed(SAMPLED, "task.sampling.resolution", "1e-4"), ("task.sampling.resolution", "text")),
    (changed(SAMPLED, "task.sampling.velocity_filter", "200"), ("task.sampling.velocity_filter", "text")),
    (changed(SAMPLED, "task.spec.settle", "0.5"), ("task.spec.settle", "text")),
    (changed(SAMPLED, "task.directions", ["up"]), ("task.directions[0]", "text")),
], ids=["counts", "delay", "resolution", "filter", "settle", "direction"])
def test_classA_text_where_a_number_belongs_in_a_gains_file(work, capsys, no_work, doc, words):
    """Fails without the fix: TypeError/ValueError, exit 1 (export, study), or accepted (simulate)."""
    run, inputs = work
    g = write_json(inputs / "g.json", doc)
    for args in (["export", g, "--out", "ctrl"], ["study", g, "--out", "r.csv"],
                 ["simulate", "--gains", g, "--horizon", "0.1"]):
        refused(capsys, run, args, "g.json", *words)


@pytest.mark.parametrize("value, words", [("abc", ("J", "'abc'", "text")), (True, ("J", "true", "boolean")),
                                          ([0.02], ("J", "list")), (-0.5, ("J", "-0.5", "> 0"))])
def test_classA_text_or_true_where_an_inertia_belongs_in_a_friction_file(work, capsys, no_work, value, words):
    """Fails without the fix: identify dynamic --init ended "ValueError: could not convert string
    to float" (exit 1) or fitted from J = true = 1.0; tune accepted it."""
    run, inputs = work
    f = write_json(inputs / "f.json", {**FRICTION, "J": value})
    for args in (["identify", "dynamic", "emps", "--init", f], [*TUNE[:4], f, *TUNE[5:]],
                 ["simulate", "--scheme", "indri", "--friction", f, "--horizon", "0.1"]):
        refused(capsys, run, args, "f.json", *words)


# --------------------------------------------------------------------------- class B: a store not the tool's
def _study_args(g: Path, out: str) -> list:
    return ["study", g, "--inertia", "0.02,0.03", "--samples", "6", "--chunk-size", "3", "--horizon", "0.2",
            "--simulator", "batch", "--backend", "inprocess", "-q", "--out", out]


@pytest.fixture
def finished_store(work, capsys):
    """A finished study store r.csv (+ r.csv.study.json) and the arguments that made it."""
    run, inputs = work
    g = write_json(inputs / "g.json", GAINS)
    assert main([str(a) for a in _study_args(g, "r.csv")]) == 0
    capsys.readouterr()
    return run, g


FOREIGN = {
    "foreign-csv-no-newline": lambda csv, meta: csv.write_bytes(b"a,b\n1,2"),
    "foreign-csv-same-name": lambda csv, meta: csv.write_bytes(b"case,chunk,x\n0,0,1\n1,0,2\n"),
    "gzip": lambda csv, meta: csv.write_bytes(gzip.compress(csv.read_bytes())),
    "utf16": lambda csv, meta: csv.write_bytes(csv.read_text().encode("utf-16")),
    "damaged-meta": lambda csv, meta: meta.write_bytes(meta.read_bytes()[:40]),
    "meta-not-a-study": lambda csv, meta: meta.write_text('{"note": "mine"}'),
    "duplicated-row": lambda csv, meta: csv.write_bytes(csv.read_bytes() + csv.read_bytes().splitlines(True)[1]),
    "row-of-another-chunk": lambda csv, meta: csv.write_bytes(csv.read_bytes().replace(b"\n4,1,", b"\n4,0,", 1)),
    "short-row": lambda csv, meta: csv.write_bytes(csv.read_bytes() + b"6,2,0.1\n"),
}


@pytest.mark.parametrize("kind", list(FOREIGN))
def test_classB_a_store_the_tool_did_not_write_is_never_modified(finished_store, capsys, kind):
    """Fails without the fix: resuming truncated "a,b\\n1,2" to "a,b\\n" (data loss), rewrote
    the gzip file's last line away, or ended exit 1 (KeyError 'chunk', JSONDecodeError)."""
    run, g = finished_store
    FOREIGN[kind](run / "r.csv", run / "r.csv.study.json")
    line = refused(capsys, run, _study_args(g, "r.csv"), "r.csv", "choose another --out")
    assert ("not the results file" in line or "not the description" in line or "damaged" in line
            or "different study" in line), line


def test_classB_the_stores_own_leftovers_are_resumed(finished_store, capsys):
    """What a kill leaves (a cut last line, a temporary file of a rewrite) is the store's own:
    resumed to the same bytes, the temporary file removed."""
    run, g = finished_store
    csv = run / "r.csv"
    done = csv.read_bytes()
    csv.write_bytes(done[:-7])  # killed inside the last row
    (run / ".r.csv.abcd1234.csv").write_text("half a rewrite")
    assert main([str(a) for a in _study_args(g, "r.csv")]) == 0
    capsys.readouterr()
    assert csv.read_bytes() == done and not (run / ".r.csv.abcd1234.csv").exists()


# --------------------------------------------------------------------------- class C: bad values accepted
@pytest.mark.parametrize("name, words", [("ctrl\n", ("--name", "C identifier")), ("ctrlé", ("--name", "ASCII")),
                                         ("9ctrl", ("--name", "digit")), (LONG, ("--name", "shorter"))],
                         ids=["newline", "unicode", "digit", "long"])
def test_classC_export_name_is_a_c_identifier(work, capsys, no_work, name, words):
    """Fails without the fix: 'ctrl\\n' passed the check ($ matches before a newline) and the
    export wrote ctrl\\n.h; the long name ended in OSError."""
    run, inputs = work
    g = write_json(inputs / "g.json", SAMPLED)
    refused(capsys, run, ["export", g, "--out", "ctrl", "--name", name], *words)


@pytest.mark.parametrize("args, doc, words", [
    (["--velocity-filter", "600"], SAMPLED, ("--velocity-filter 600 Hz", "Nyquist", "task.sampling.Ts")),
    ([], changed(SAMPLED, "task.sampling.velocity_filter", 500.0), ("task.sampling.velocity_filter 500 Hz", "Nyquist")),
    (["--sample-time", "0.004"], changed(SAMPLED, "task.sampling.velocity_filter", 200.0),
     ("task.sampling.velocity_filter 200 Hz", "Nyquist", "--sample-time 0.004")),
], ids=["option", "file", "file-filter-option-ts"])
def test_classC_export_velocity_filter_above_nyquist(work, capsys, no_work, args, doc, words):
    """Fails without the fix: tune and simulate refused it, export wrote the C code."""
    run, inputs = work
    g = write_json(inputs / "g.json", doc)
    refused(capsys, run, ["export", g, "--out", "ctrl", *args], *words)


@pytest.mark.parametrize("args, words", [
    (["identify", "dynamic", "emps", "--fix", "J=-1"], ("--fix J=-1", "inertia must be > 0")),
    (["identify", "dynamic", "emps", "--fix", "J=0"], ("--fix J=0", "> 0")),
    (["identify", "dynamic", "emps", "--fix", "symmetric.Fc=-0.5"], ("--fix symmetric.Fc=-0.5", "range")),
    (["identify", "dynamic", "emps", "--fix", "symmetric.B=-1"], ("--fix symmetric.B=-1", "range")),
], ids=["J-negative", "J-zero", "Fc-negative", "B-negative"])
def test_classC_a_fixed_parameter_outside_its_range_is_refused(work, capsys, no_work, args, words):
    """Fails without the fix: the fit ran with J = -1 (a nonsense model) and ended exit 3."""
    run, _ = work
    refused(capsys, run, args, *words)


@pytest.mark.parametrize("args, doc, words", [
    (["simulate", "--scheme", "mallon", "--standstill", "1e300"], None, ("--standstill 1e300", "magnitude")),
    (["tune", "--scheme", "mallon", "--inertia", "0.02", "--standstill", "1e300"], None, ("--standstill", "1e+12")),
    (["export", "IN/g.json", "--out", "ctrl", "--standstill", "1e300"], MALLON, ("--standstill",)),
    (["simulate", "--gains", "IN/g.json"], changed(MALLON, "standstill", 1e300), ("g.json: standstill", "1e+300")),
    (["simulate", "--gains", "IN/g.json"], changed(MALLON, "standstill", True), ("g.json: standstill", "true")),
], ids=["simulate", "tune", "export", "file", "file-true"])
def test_classC_standstill_band_beyond_any_drive(work, capsys, no_work, args, doc, words):
    """Fails without the fix: 1e300 rad/s was simulated, tuned and exported."""
    run, inputs = work
    if doc is not None:
        write_json(inputs / "g.json", doc)
    refused(capsys, run, [a.replace("IN/", f"{inputs}/") for a in args], *words)


@pytest.mark.parametrize("path, value, words", [
    ("task.J", True, ("task.J", "true")), ("task.inertias", [0.02, True], ("task.inertias[1]", "true")),
    ("Jhat", True, ("Jhat", "true")), ("task.spec.band", True, ("task.spec.band", "true")),
], ids=["task-J", "inertias", "Jhat", "spec-band"])
def test_classC_json_true_where_a_number_belongs(work, capsys, no_work, path, value, words):
    run, inputs = work
    g = write_json(inputs / "g.json", changed(SAMPLED, path, value))
    refused(capsys, run, ["simulate", "--gains", g, "--horizon", "0.1"], "g.json", *words)
    refused(capsys, run, ["study", g, "--out", "r.csv"], "g.json", *words)


# --------------------------------------------------------------------------- class D: messages naming the wrong thing
@pytest.mark.parametrize("text, words", [("0.9,abc", ("factor", "'abc'")), ("0.9,-1", ("factors", "> 0")),
                                         ("200%", ("between 0 and 100 %",)), ("1e300", ("1e+12",))])
def test_classD_a_factor_list_names_its_option(work, capsys, no_work, text, words):
    run, _ = work
    refused(capsys, run, [*TUNE, "--friction-uncertainty", text], f"--friction-uncertainty {text}", *words)


@pytest.mark.parametrize("key, value, words", [("delay", 5, ("delay", "5", "0 and <= 3")),
                                               ("counts", 1.5, ("counts", "whole number")),
                                               ("observer", "rk4", ("observer", "'rk4'", "exact or euler")),
                                               ("resolution", -1e-4, ("resolution", "> 0"))])
def test_classD_a_value_inside_a_gains_file_is_named_by_its_file_and_key(work, capsys, no_work, key, value, words):
    """Fails without the fix: "--delay must be 0 or 1 sample, got 5" for a delay the user never typed."""
    run, inputs = work
    doc = changed(SAMPLED, f"task.sampling.{key}", value)
    if key == "resolution":
        doc["task"]["sampling"]["counts"] = None
    g = write_json(inputs / "g.json", doc)
    line = refused(capsys, run, ["export", g, "--out", "ctrl"], f"g.json: task.sampling.{key}", *words)
    assert f"--{key}" not in line and "--encoder" not in line


def test_classD_an_initial_inertia_is_named_with_its_file(work, capsys, no_work):
    run, inputs = work
    for value in (-1, 0, "heavy"):
        f = write_json(inputs / "f.json", {**FRICTION, "J": value})
        refused(capsys, run, ["identify", "dynamic", "emps", "--init", f], f"{f}: J")


@pytest.mark.parametrize("args, words", [
    (["simulate", "--gains", "gainz.json"], ("gainz.json", "gains file not found")),
    (["simulate", "--gains", "gainz"], ("gainz", "gains file not found")),
    (["simulate", "--scheme", "indri", "--gains", "my-gains.json"], ("my-gains.json", "not found")),
    (["study", "gainz.json", "--out", "r.csv"], ("gainz.json", "not found")),
], ids=["json", "no-suffix", "with-scheme", "study"])
def test_classD_a_mistyped_gains_file_is_reported_as_missing(work, capsys, no_work, args, words):
    """Fails without the fix: --gains gainz said "give --scheme indri|mallon"."""
    run, _ = work
    line = refused(capsys, run, args, *words)
    assert "give --scheme" not in line


@pytest.mark.parametrize("args, words", [
    ([*TUNE[:6], "inertias.txt", *TUNE[7:]], ("--inertia inertias.txt", "no such inertia file")),
    ([*TUNE[:6], "0.01:0.02:x", *TUNE[7:]], ("--inertia", "'x'")),
    (["study", "IN/g.json", "--out", "r.csv", "--inertia", "0.02", "--gain-grid", "Zz=1,2"], ("--gain-grid", "'Zz'")),
    (["study", "IN/g.json", "--out", "r.csv", "--inertia", "0.02", "--fail-on", "wobbly"], ("--fail-on", "wobbly")),
    ([*TUNE, "--verify-horizon", "1"], ("--verify-horizon", "--horizon")),
    ([*TUNE, "--eps", "0.05,0"], ("--eps 0.05,0",)),
], ids=["inertia-file", "inertia-count", "gain-grid", "fail-on", "verify-horizon", "eps"])
def test_classD_option_values_are_named_by_their_option(work, capsys, no_work, args, words):
    run, inputs = work
    write_json(inputs / "g.json", GAINS)
    refused(capsys, run, [a.replace("IN/", f"{inputs}/") for a in args], *words)


# --------------------------------------------------------------------------- class E: exit 3 says why
@pytest.mark.parametrize("args", [["--sample-time", "0.5"],
                                  # the same path on a long NLP and verification (25 s together): slow
                                  pytest.param(["--jhat", "1e-11"], marks=pytest.mark.slow),
                                  pytest.param(["--drive-rate", "1e-6"], marks=pytest.mark.slow)],
                         ids=["sample-time", "jhat", "drive-rate"])
def test_classE_exit_3_gives_its_reason_on_stderr(work, capsys, args):
    """Fails without the fix: exit 3 and an empty stderr (the verdict only in the report on
    stdout). The outputs are still written."""
    run, _ = work
    rc = main([*TUNE, "--no-compare", "--no-search", "--max-rounds", "1", "--intervals", "20", "--verify-horizon", "5",
               "--out", "g.json", *args])  # a short NLP and verification: the subject is what stderr says
    out, err = capsys.readouterr()
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith(("note: ", "warning: "))]
    assert rc == 3, err
    assert len(lines) == 1 and lines[0].startswith("error: the tuned gains do not pass verification: "), err
    assert len(lines[0]) > len("error: the tuned gains do not pass verification: ") + 20
    assert (run / "g.json").exists()


# --------------------------------------------------------------------------- class F: one definition of each limit
@pytest.mark.parametrize("n", [10, MIN_INTERVALS - 1, MIN_INTERVALS, MAX_INTERVALS, MAX_INTERVALS + 1])
def test_classF_intervals_the_option_and_the_problem_agree(work, capsys, no_work, n):
    """Fails without the fix: the option accepted 10, the NLP's method refused anything under 20."""
    from frictune.shooting.method import TuneMethod

    run, _ = work
    try:
        TuneMethod(intervals=n)
        library_ok = True
    except InputError:
        library_ok = False
    if library_ok:  # the option check lets it through to the (replaced) solver
        assert main([*TUNE, "--intervals", str(n)]) == 1
        assert "the solver was reached" in capsys.readouterr().err
    else:
        refused(capsys, run, [*TUNE, "--intervals", str(n)], f"--intervals {n}", f">= {MIN_INTERVALS}",
                f"<= {MAX_INTERVALS}")
    assert library_ok == (MIN_INTERVALS <= n <= MAX_INTERVALS)


@pytest.mark.parametrize("band", ["0", "100", "-1", "150"])
def test_classF_the_settling_band_has_one_range_in_every_command(work, capsys, no_work, band):
    """Fails without the fix: study took --band -1 and 1e300."""
    run, inputs = work
    g = write_json(inputs / "g.json", GAINS)
    for args in (["simulate", "--scheme", "indri"], TUNE, ["study", g, "--out", "r.csv"]):
        refused(capsys, run, [*args, "--band", band], "--band", "(0, 100)")


@pytest.mark.parametrize("value", [1e-13, 1e-300, 5e-324])
def test_classF_the_smallest_positive_value_is_the_same_for_options_and_files(work, capsys, no_work, value):
    """Fails without the fix: --inertia 1e-300 was simulated; the same number in a file was refused."""
    run, inputs = work
    with pytest.raises(InputError, match=f"at least {MIN_POSITIVE:g}"):
        option("--inertia", value, positive=True)
    with pytest.raises(InputError, match=f"at least {MIN_POSITIVE:g}"):
        real(value, "f.json: J", positive=True)
    refused(capsys, run, ["simulate", "--scheme", "indri", "--inertia", repr(value)], "--inertia", "at least")
    g = write_json(inputs / "g.json", changed(SAMPLED, "task.J", value))
    refused(capsys, run, ["simulate", "--gains", g], "task.J", "at least")
