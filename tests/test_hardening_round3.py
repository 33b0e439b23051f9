"""Hardening, third round (issue 22): what a wide audit of malformed input still found.

Same contract as tests/test_hardening_round2.py: exit 2, one stderr line naming the option,
file or key, no traceback, nothing written, every file the user had byte for byte as it was
(inputs inside the working folder here, so the snapshot covers them). Each case failed
before its fix (the audit's log has the exit and message of each).
"""

from __future__ import annotations

import json
import os

import pytest

from frictune.cli import main

from test_hardening_boundary import TABLE1_CSV, TUNE, no_solve, refused, snapshot, work, write_json  # noqa: F401
from test_hardening_round2 import SAMPLED, MALLON, changed, no_work  # noqa: F401

DEEP = "d" * 300  # a folder name no file system takes


@pytest.mark.parametrize("args", [
    ["simulate", "--scheme", "indri", "--out", f"{DEEP}/a.json"],
    [*TUNE, "--out", f"{DEEP}/g.json"],
    ["study", "g.json", "--out", f"{DEEP}/r.csv"],
    ["export", "g.json", "--out", f"{DEEP}/ctrl"],
    ["identify", "static", str(TABLE1_CSV), "--out", f"{DEEP}/f.json"],
], ids=["simulate", "tune", "study", "export", "identify"])
def test_a_folder_name_too_long_is_refused_not_a_crash(work, capsys, no_work, args):
    """Was exit 1: Path.exists() raised "File name too long" before the check of the parts."""
    run, _ = work
    write_json(run / "g.json", SAMPLED)
    refused(capsys, run, args, "--out", "bytes long", "shorter name")


@pytest.mark.parametrize("inside", ["frictune_ctrl.c", "README.md"])
def test_export_never_replaces_its_input(work, capsys, no_work, inside):
    """Was exit 0 with --force: the gains file inside the output folder was replaced."""
    run, _ = work
    (run / "ed").mkdir()
    write_json(run / "ed" / inside, SAMPLED)
    refused(capsys, run, ["export", f"ed/{inside}", "--out", "ed", "--force"], "--out ed", "holds the input",
            "never overwritten")


def test_export_under_a_file_says_so(work, capsys, no_work):
    run, _ = work
    write_json(run / "g.json", SAMPLED)
    (run / "afile").write_text("x")
    refused(capsys, run, ["export", "g.json", "--out", "afile/x"], "--out afile/x", "is a file, not a folder")


@pytest.mark.parametrize("moves, words", [
    (["x"], ("task.moves[0]", "text")), ("abc", ("task.moves", "not a list")), (5, ("task.moves", "not a list")),
    ([1e300], ("task.moves[0]", "beyond")), ([-1.0], ("task.moves[0]", "> 0")), ([0.0], ("task.moves[0]", "> 0")),
], ids=["text", "string", "number", "huge", "negative", "zero"])
def test_the_moves_of_a_gains_file_are_checked_where_it_is_read(work, capsys, no_work, moves, words):
    """Was exit 1 (ValueError, TypeError) in study and --standstill auto, or silently accepted."""
    run, _ = work
    write_json(run / "g.json", changed(SAMPLED, "task.moves", moves))
    refused(capsys, run, ["study", "g.json", "--out", "s.csv", "--samples", "2"], "g.json", *words)
    refused(capsys, run, ["simulate", "--gains", "g.json"], "g.json", *words)


def test_a_window_floor_that_is_text_is_refused(work, capsys, no_work):
    run, _ = work
    write_json(run / "g.json", changed(SAMPLED, "task.window_floor", "x"))
    refused(capsys, run, ["export", "g.json", "--out", "e", "--standstill", "auto"], "task.window_floor", "text")


def test_a_study_never_replaces_an_input_by_its_description(work, capsys, no_work):
    """Was: with --force, the gains file named like the store's description was deleted
    and replaced; --summary on the description was refused only after the study ran."""
    run, _ = work
    write_json(run / "s.csv.study.json", SAMPLED)
    refused(capsys, run, ["study", "s.csv.study.json", "--out", "s.csv", "--force"], "--out s.csv", "description",
            "never overwritten")
    write_json(run / "g.json", SAMPLED)
    refused(capsys, run, ["study", "g.json", "--out", "t.csv", "--summary", "t.csv.study.json"], "--summary",
            "description")


def test_a_dangling_link_as_the_store_is_refused(work, capsys, no_work):
    run, _ = work
    write_json(run / "g.json", SAMPLED)
    os.symlink(run / "nowhere" / "x.csv", run / "s.csv")
    refused(capsys, run, ["study", "g.json", "--out", "s.csv", "--samples", "2"], "--out s.csv", "does not exist")


def test_an_edited_last_line_of_a_store_is_not_cut(work, capsys):
    """Was exit 0, the user's last line truncated: only the start of a row is a cut line."""
    run, _ = work
    write_json(run / "g.json", SAMPLED)
    args = ["study", "g.json", "--out", "st.csv", "--samples", "4", "--chunk-size", "2", "--backend", "inprocess",
            "--horizon", "0.2", "-q"]
    assert main(args) == 0
    capsys.readouterr()
    header = (run / "st.csv").read_text().splitlines()[0]
    (run / "st.csv").write_text(header + "\nzzzzz not a row")
    before = snapshot(run)
    assert main(args) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]
    assert len(err) == 1 and "st.csv" in err[0] and "last line" in err[0], err
    assert snapshot(run) == before  # the user's line is still there
    (run / "st.csv").write_text(header + "\n0,0,0.0")  # the start of a row: resumed
    assert main(args) == 0


@pytest.mark.parametrize("args, option", [
    (["simulate", "--gains", "g.json", "--bhat", "0.1"], "--bhat"),
    (["simulate", "--gains", "g.json", "--r", "0.5"], "--r"),
    ([*TUNE, "--r", "0.5"], "--r"),
    (["simulate", "--gains", "m.json", "--velocity-filter", "100", "--sample-time", "0.001"], "--velocity-filter"),
    (["export", "m.json", "--out", "e", "--velocity-filter", "100"], "--velocity-filter"),
    (["study", "m.json", "--out", "s.csv", "--velocity-filter", "100", "--sample-time", "0.001"],
     "--velocity-filter"),
], ids=["simulate-bhat", "simulate-r", "tune-r", "simulate-filter", "export-filter", "study-filter"])
def test_an_option_of_the_other_scheme_is_refused(work, capsys, no_work, args, option):
    """Was exit 0, the option ignored (export even described a filter it did not apply)."""
    run, _ = work
    write_json(run / "g.json", SAMPLED)
    write_json(run / "m.json", MALLON)
    refused(capsys, run, args, option, "leave it out")


@pytest.mark.parametrize("args", [
    ["simulate", "--gains", "g.json", "--in-position", "5"],
    [*TUNE, "--in-position", "0.6"],
    ["study", "g.json", "--out", "s.csv", "--in-position", "5"],
], ids=["simulate", "tune", "study"])
def test_a_window_larger_than_half_the_move_is_refused(work, capsys, no_work, args):
    """Was: every run "in position for good from 0 s"."""
    run, _ = work
    write_json(run / "g.json", SAMPLED)
    refused(capsys, run, args, "--in-position", "more than half")


@pytest.mark.parametrize("args, words", [
    ([*TUNE, "--resonance", "1e300Hz"], ("--resonance", "above")),
    ([*TUNE, "--resonance", "1e-9Hz"], ("--resonance", "below")),
    ([*TUNE, "--max-sensitivity", "1e300"], ("--max-sensitivity", "at most")),
    ([*TUNE, "--verify-horizon", "1e9"], ("--verify-horizon", "memory")),
    (["identify", "static", str(TABLE1_CSV), "--delimiter", ""], ("--delimiter", "one character")),
], ids=["resonance-huge", "resonance-tiny", "ms-huge", "verify-horizon", "delimiter-empty"])
def test_numbers_out_of_any_sense_are_refused_before_the_work(work, capsys, no_work, args, words):
    run, _ = work
    refused(capsys, run, args, *words)


@pytest.mark.parametrize("path", ["gains.Kp", "task.sampling.delay"])
def test_a_huge_json_integer_is_a_number_out_of_range(work, capsys, no_work, path):
    """Was exit 1 (OverflowError), or a message with the integer's 400 digits."""
    run, _ = work
    text = json.dumps(changed(SAMPLED, path, 271828182)).replace("271828182", "1" + "0" * 400)
    (run / "g.json").write_text(text)
    line = refused(capsys, run, ["simulate", "--gains", "g.json"], "g.json", path.split(".")[-1])
    assert "an integer of 401 digits" in line, line


@pytest.mark.parametrize("args, words", [
    ([*TUNE, "--eps", "0.05,,0.01"], ("--eps", "item 2 is empty")),
    ([*TUNE, "--eps", "0.01,0.05"], ("--eps", "largest first")),
    ([*TUNE[:6], "0.01,,0.02", *TUNE[7:]], ("--inertia", "item 2 is empty")),
    ([*TUNE, "--friction-uncertainty", "0.9,,1.1"], ("--friction-uncertainty", "item 2 is empty")),
    ([*TUNE, "--friction-uncertainty", "10%%"], ("--friction-uncertainty", "not a number")),
    ([*TUNE, "--resonance", "100Hz,"], ("--resonance", "item 2 is empty")),
    ([*TUNE, "--bounds", "Kp=1:10,,Kv=1:5"], ("--bounds", "item 2 is empty")),
], ids=["eps-empty", "eps-order", "inertia-empty", "uncertainty-empty", "percent-twice", "resonance-comma",
        "pairs-empty"])
def test_a_list_with_a_missing_item_is_refused(work, capsys, no_work, args, words):
    """Was: the empty item dropped (or 10%% read as 10 %) and the tune started."""
    run, _ = work
    refused(capsys, run, args, *words)


def test_a_batch_step_too_long_is_not_called_an_unstable_loop(work, capsys):
    """Was: "diverges (unstable loop)" and nothing else for a 1 s step of the batch simulator;
    the exact simulator settles the same gains."""
    run, _ = work
    args = ["simulate", "--scheme", "indri", "--gains", "Kp=900,Kv=60,mu=50", "--horizon", "30"]
    assert main([*args, "--simulator", "batch", "--dt", "1"]) == 0
    std = capsys.readouterr()
    assert "diverges" in std.out and "the batch step --dt 1 s is long for this loop" in std.err
    assert main(args) == 0
    assert "in position for good" in capsys.readouterr().out


@pytest.mark.parametrize("args, words", [
    ([*TUNE, "--start", "Kp=1e6,Kv=60,mu=50", "--bounds", "Kp=1:500"], ("--start", "outside its bounds")),
    ([*TUNE, "--drive-rate", "1e-9"], ("--drive-rate", "check the unit")),
    (["study", "g.json", "--out", "s.csv", "--metric", "foo"], ("--metric foo", "use one of")),
], ids=["start-outside-bounds", "drive-rate", "metric-without-plot"])
def test_a_value_that_would_be_ignored_or_clipped_is_refused(work, capsys, no_work, args, words):
    """Was: the tune started (and ended with exit 3), or the study ran without a word."""
    run, _ = work
    write_json(run / "g.json", SAMPLED)
    refused(capsys, run, args, *words)


@pytest.mark.parametrize("args, words", [
    (["identify", "static", str(TABLE1_CSV), "--nominal-torque", "0.01"], ("--nominal-torque", "not in %")),
    (["identify", "dynamic", "emps", "--eps", "0.01"], ("--eps", "--law smooth")),
], ids=["nominal-torque-on-n-m", "eps-with-the-exact-law"])
def test_an_identification_option_that_would_do_nothing_is_refused(work, capsys, no_work, args, words):
    run, _ = work
    refused(capsys, run, args, *words)
