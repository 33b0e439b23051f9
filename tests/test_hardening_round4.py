"""Hardening, fourth round (issue 22): what a fresh audit of 807 malformed inputs found.

Same contract as tests/test_hardening_round2.py: exit 2, one stderr line naming the option,
file or key path, no traceback, nothing written, every file the user had byte for byte as
it was. Each class has at least three cases; each case failed before its fix (the audit's
log has the exit and message of each).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from frictune.cli import main
from frictune.errors import InputError

from test_hardening_boundary import EMPS, TABLE1_CSV, TUNE, no_solve, refused, snapshot, work, write_json  # noqa: F401
from test_hardening_round2 import SAMPLED, changed, no_work  # noqa: F401

STUDY = ["--samples", "2", "--chunk-size", "2", "--backend", "inprocess", "--horizon", "0.2", "-q"]


def _with_gains(work, capsys, args, *words, doc=SAMPLED):
    """Refused with g.json (a sampled Indri design) in the working folder."""
    run, _ = work
    write_json(run / "g.json", doc)
    return refused(capsys, run, args, *words)


def _store(run, capsys):
    """A finished study store of g.json (s.csv and its description)."""
    write_json(run / "g.json", SAMPLED)
    assert main(["study", "g.json", "--out", "s.csv", *STUDY]) == 0
    capsys.readouterr()


# --------------------------------------------------------------------------- A: a crash
@pytest.mark.parametrize("args", [
    ["study", "g.json", "--out", ""], ["study", "g.json", "--out", "s.csv", "--summary", ""],
    ["study", "g.json", "--out", " "],
], ids=["out", "summary", "blank"])
def test_an_empty_output_name_is_refused_not_a_crash(work, capsys, no_work, args):
    """Was exit 1 (ValueError: PosixPath('.') has an empty name): the description's name was
    made before the empty name was refused."""
    _with_gains(work, capsys, args, "the file name is empty")


# --------------------------------------------------------------------------- B: data lost
@pytest.mark.parametrize("extra", [["--force"], [], ["--force", "--samples", "4"]],
                         ids=["force", "resume", "force-other-study"])
def test_a_backend_that_cannot_start_leaves_the_store_as_it_was(work, capsys, monkeypatch, extra):
    """Was: with --force the results and their description were deleted, then the
    unreachable scheduler refused the run. Every check now comes before any change."""
    import frictune.backends as backends

    run, _ = work
    _store(run, capsys)

    def unreachable(*a, **k):
        raise InputError("--scheduler tcp://127.0.0.1:9: cannot connect (connection refused)")

    monkeypatch.setattr(backends, "get_backend", unreachable)
    args = ["study", "g.json", "--out", "s.csv", *STUDY, "--backend", "dask", "--scheduler", "tcp://127.0.0.1:9"]
    refused(capsys, run, [*args, *extra], "--scheduler", "cannot connect")


@pytest.fixture
def fit_checks_only(monkeypatch):
    """The dynamic fit's own record checks run; its start and its solve must not be reached."""
    import frictune.identify.dynamic.solve as dyn

    def boom(*a, **k):
        raise AssertionError("the fit was reached: the check must come before it")

    monkeypatch.setattr(dyn, "_solve", boom)
    monkeypatch.setattr(dyn, "initial_guess", boom)


# --------------------------------------------------------------------------- C: nonsense accepted
@pytest.mark.parametrize("args, words", [
    (["simulate", "--scheme", "indri", "--step", "1e-300"], ("--step", "no move")),
    (["simulate", "--scheme", "indri", "--step", "-1e-13"], ("--step", "no move")),
    (["study", "g.json", "--out", "s.csv", "--step", "1e-300"], ("--step", "no move")),
    (["study", "g.json", "--out", "s.csv", "--step", "0.001,1e-20"], ("--step", "no move")),
], ids=["simulate", "simulate-negative", "study", "study-list"])
def test_a_move_below_the_smallest_quantity_is_refused(work, capsys, no_work, args, words):
    """Was exit 0: 'stuck 1e-300 rad from the target, outside its 2e-302 rad window'."""
    _with_gains(work, capsys, args, *words)


@pytest.mark.parametrize("args", [
    ["simulate", "--scheme", "indri", "--band", "1e-20"], [*TUNE, "--band", "1e-20"],
    ["study", "g.json", "--out", "s.csv", "--band", "1e-20"],
], ids=["simulate", "tune", "study"])
def test_a_band_below_the_smallest_quantity_is_refused(work, capsys, no_work, args):
    _with_gains(work, capsys, args, "--band", "at least 1e-12")


@pytest.mark.parametrize("key, value", [("standstill", 0.01), ("bhat", 0.5), ("r", 0.5)])
def test_an_indri_gains_file_with_mallon_keys_is_refused(work, capsys, no_work, key, value):
    """Was exit 0, the value ignored (the options of the same names are refused)."""
    run, _ = work
    write_json(run / "g.json", {**SAMPLED, key: value})
    refused(capsys, run, ["simulate", "--gains", "g.json"], f"g.json: {key}", "Mallon's", "remove the key")
    write_json(run / "g.json", {**SAMPLED, key: None})  # a null is no value: the file is Indri's as written
    assert main(["simulate", "--gains", "g.json", "--horizon", "0.05"]) == 0
    capsys.readouterr()


@pytest.mark.parametrize("args, option", [
    (["--gain-grid", "Kp=100,,200"], "Kp"), (["--gain-grid", "Kp=100,200,"], "Kp"),
    (["--fail-on", "stuck,,diverged"], "--fail-on"),
], ids=["grid-middle", "grid-end", "fail-on"])
def test_an_empty_item_of_a_study_list_is_refused(work, capsys, no_work, args, option):
    """Was exit 0: the empty item dropped (every other list refuses it)."""
    _with_gains(work, capsys, ["study", "g.json", "--out", "s.csv", *args], option, "is empty")


@pytest.mark.parametrize("args, words", [
    ([*TUNE[:6], "0.01:0.05:1", *TUNE[7:]], ("--inertia", "n = 1 keeps lo and drops hi")),
    ([*TUNE[:6], "0.02:0.02:3", *TUNE[7:]], ("--inertia", "lo = hi gives 3 equal values")),
    (["study", "g.json", "--out", "s.csv", "--gain-grid", "Kp=100:4000:1"], ("Kp", "from 2")),
    (["study", "g.json", "--out", "s.csv", "--gain-grid", "Kp=100:100:4"], ("Kp", "lo = hi")),
], ids=["inertia-n1", "inertia-equal", "grid-n1", "grid-equal"])
def test_a_range_that_is_not_a_range_is_refused(work, capsys, no_work, args, words):
    """Was exit 0: 'tuning over J in [0.01, 0.01]', the hi end dropped without a word."""
    _with_gains(work, capsys, args, *words)


@pytest.mark.parametrize("text, key", [
    ('{"scheme": "indri", "gains": {"Kp": -5, "Kp": 76.2, "Kv": 14.4, "mu": 52.1}}', "Kp"),
    ('{"scheme": "indri", "scheme": "mallon", "gains": {"Kp": 76.2, "Kv": 14.4, "mu": 52.1}}', "scheme"),
    ('{"scheme": "indri", "gains": {"Kp": 76.2, "Kv": 14.4, "mu": 52.1}, "Jhat": 1, "Jhat": 0.026}', "Jhat"),
], ids=["gain", "scheme", "model"])
def test_a_key_given_twice_in_a_json_file_is_refused(work, capsys, no_work, text, key):
    """Was exit 0: the last value won and the first was never checked."""
    run, _ = work
    (run / "g.json").write_text(text)
    refused(capsys, run, ["simulate", "--gains", "g.json"], "g.json", f"'{key}' is given twice")


@pytest.mark.parametrize("args, words", [
    (["--interval", "99999999"], ("--interval 99999999", "longer than the record", "'single'")),
    (["--interval", "24841"], ("--interval 24841", "at most 24840")),
    (["--interval", "2000", "--segment", "0:1"], ("--interval 2000", "after --segment")),
], ids=["huge", "one-over", "segment"])
def test_a_shooting_interval_longer_than_the_record_is_refused(work, capsys, fit_checks_only, args, words):
    """Was: accepted and silently run as single shooting (still fitting after 60 s)."""
    run, _ = work
    refused(capsys, run, ["identify", "dynamic", str(EMPS), "--out", "d.json", *args], *words)


def _record(path, header="t,q,tau", rows=600, nan_at=None):
    t = np.arange(rows) * 1e-3
    q = 0.1 * np.sin(2 * np.pi * 2 * t)
    tau = np.cos(2 * np.pi * 2 * t)
    lines = [header] + [f"{a:.6f},{b:.9f},{c:.9f}" for a, b, c in zip(t, q, tau)]
    if nan_at is not None:
        lines[nan_at] = f"{t[nan_at - 1]:.6f},nan,0.0"
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("header", ["t,q,tau", "t [s],q [rad],tau [N m]", "t,q [rad],tau"],
                         ids=["no-units", "other-units", "some-units"])
def test_a_validation_record_whose_units_cannot_be_matched_is_refused(work, capsys, no_solve, header):
    """Was exit 0 with 'relative error 183 %': EMPS (m, N) validated by a record in other
    or unstated units."""
    run, _ = work
    _record(run / "v.csv", header)
    refused(capsys, run, ["identify", "dynamic", str(EMPS), "--out", "d.json", "--validate", "v.csv"], "v.csv",
            "column", "same columns and units" if "[" not in header or header == "t,q [rad],tau" else "convert")


# --------------------------------------------------------------------------- D: the wrong name
@pytest.mark.parametrize("path, value, key", [
    ("task.window_floor", 5.0, "task.window_floor"), ("task.spec.in_position", 5.0, "task.spec.in_position"),
    ("task.verify_horizon", 1e7, "task.verify_horizon"),
], ids=["window-floor", "in-position", "verify-horizon"])
def test_a_study_names_the_gains_file_key_not_an_option_nobody_gave(work, capsys, no_work, path, value, key):
    """Was: '--in-position 5 rad is more than half ...', '--horizon 1e+07 s at --dt ...'."""
    run, _ = work
    doc = changed(SAMPLED, "task.moves", [0.001, 1.0])
    doc = changed(doc, path, value)
    write_json(run / "g.json", doc)
    line = refused(capsys, run, ["study", "g.json", "--out", "s.csv", "--samples", "2"], f"g.json: {key}")
    assert "--in-position" not in line.split(":")[0] and not line.startswith("error: --horizon")


@pytest.mark.parametrize("args, option", [
    (["--velocity-unit", "rmp"], "--velocity-unit rmp"), (["--torque-unit", "Nm2"], "--torque-unit Nm2"),
    (["--velocity-unit", "rad/hour"], "--velocity-unit rad/hour"),
], ids=["velocity", "torque", "velocity-2"])
def test_a_unit_option_typo_names_the_option_not_the_column(work, capsys, no_solve, args, option):
    run, _ = work
    line = refused(capsys, run, ["identify", "static", str(TABLE1_CSV), "--out", "f.json", *args], option,
                   "unknown")
    assert "column" not in line


@pytest.mark.parametrize("name", ["ddir", "ddir.csv", "ddir.mat"])
def test_a_folder_given_as_a_record_says_so(work, capsys, no_solve, name):
    """Was 'ddir: file not found' for a folder that exists."""
    run, _ = work
    (run / name).mkdir()
    refused(capsys, run, ["identify", "dynamic", name, "--out", "d.json"], name, "is a folder, not a record")


@pytest.mark.parametrize("segment", ["5:1", "2:2", "-1:-3"])
def test_a_reversed_segment_names_the_option_before_the_records_are_read(work, capsys, no_solve, monkeypatch,
                                                                          segment):
    """Was: 'EMPS/DATA_EMPS.mat: segment start 5.0 must be before its end 1.0', after the read."""
    import frictune.identify.dynamic.cli as dcli

    run, _ = work
    monkeypatch.setattr(dcli, "_read", lambda *a, **k: (_ for _ in ()).throw(AssertionError("records read")))
    refused(capsys, run, ["identify", "dynamic", str(EMPS), "--out", "d.json", "--segment", segment],
            f"--segment {segment}", "start must be before the end")


def test_a_record_with_a_byte_order_mark_is_read(work, capsys):
    """Was: "no column 't' (columns: \\ufefft, q, tau)"; the static reader and JSON read it."""
    from frictune.identify.readers.timeseries import read_timeseries

    run, _ = work
    _record(run / "d.csv")
    plain = read_timeseries(run / "d.csv")
    (run / "b.csv").write_bytes(b"\xef\xbb\xbf" + (run / "d.csv").read_bytes())
    bom = read_timeseries(run / "b.csv")
    assert np.array_equal(bom.t, plain.t) and np.array_equal(bom.q, plain.q) and np.array_equal(bom.tau, plain.tau)
    _record(run / "h.csv", header="t [s],q [rad],tau [N m]")
    (run / "hb.csv").write_bytes(b"\xef\xbb\xbf" + (run / "h.csv").read_bytes())
    assert read_timeseries(run / "hb.csv").units == {"t": "s", "q": "rad", "tau": "N m"}


@pytest.mark.parametrize("line", [1, 10, 500])
def test_a_nan_is_reported_at_its_data_row_counted_from_one(work, capsys, fit_checks_only, line):
    """Was one row too early (counted from 0; the static reader counts data rows from 1)."""
    run, _ = work
    _record(run / "d.csv", nan_at=line)  # file line line + 1, data row line
    refused(capsys, run, ["identify", "dynamic", "d.csv", "--out", "d.json", "--open-loop"], "d.csv",
            f"first at data row {line})")


# --------------------------------------------------------------------------- E: one line
@pytest.mark.parametrize("case", ["foreign", "other-study", "damaged-description"])
def test_a_refused_store_is_one_line_with_no_note_before_it(work, capsys, case):
    """Was three lines: the study's two notes, then the store's refusal."""
    run, _ = work
    _store(run, capsys)
    args = ["study", "g.json", "--out", "s.csv", *STUDY]
    if case == "foreign":
        (run / "s.csv.study.json").unlink()
        (run / "s.csv").write_text("a,b\n1,2\n")
    elif case == "other-study":
        args = ["study", "g.json", "--out", "s.csv", *STUDY, "--seed", "7"]
    else:
        (run / "s.csv.study.json").write_text("{not json")
    before = snapshot(run)
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "s.csv" in err[0], err
    assert snapshot(run) == before


def test_the_notes_of_a_study_come_once_its_checks_passed(work, capsys):
    """A run that passes its checks says the notes (the spec it is judged by) and runs."""
    run, _ = work
    write_json(run / "g.json", SAMPLED)
    assert main(["study", "g.json", "--out", "s.csv", *STUDY]) == 0
    err = capsys.readouterr().err
    assert "judged by the spec of g.json" in err and "error:" not in err
    assert json.loads((run / "s.csv.study.json").read_text())["samples"] == 2
