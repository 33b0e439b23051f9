"""One command line (issue 16): every option has help with its default, the same concept
has the same spelling in every command (the spellings of the early drafts are refused),
one KEY=VALUE parser, and a quiet demo."""

import json
import re
from pathlib import Path

import click
import numpy as np
import pytest

from frictune.cli import COMMANDS, app, main
from frictune.errors import InputError, VerificationError
from frictune.validate import parse_beta, parse_pairs


def _commands():
    """Every leaf command, by its path (``identify static``)."""
    ctx = click.Context(app)
    out = {}
    for name in COMMANDS:
        cmd = app.get_command(ctx, name)
        if isinstance(cmd, click.Group):
            out.update({f"{name} {sub}": c for sub, c in cmd.commands.items()})
        else:
            out[name] = cmd
    return out


COMMANDS_BY_PATH = _commands()
ROOT = Path(__file__).resolve().parents[1]


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- help and spelling
@pytest.mark.parametrize("path", sorted(COMMANDS_BY_PATH))
def test_every_option_has_help(path):
    for p in COMMANDS_BY_PATH[path].params:
        if isinstance(p, click.Option) and not p.hidden:
            assert p.help and len(p.help) > 10, f"frictune {path} {p.opts[0]} has no help text"


def test_one_spelling_per_concept():
    """An output file is -o/--out everywhere; old spellings are gone from every command."""
    old = {"--J0", "--csv", "--max-settling-time", "--max-final-error", "--max-overshoot", "--progress",
           "--no-progress", "--time", "--position", "--torque", "--velocity"}
    for path, cmd in COMMANDS_BY_PATH.items():
        for p in cmd.params:
            if not isinstance(p, click.Option):
                continue
            names = set(p.opts) | set(p.secondary_opts)
            assert not names & old, f"frictune {path}: {names & old}"
            if "--out" in names:
                assert "-o" in names, f"frictune {path} --out has no -o"
            if "--quiet" in names:
                assert "-q" in names
            if "--verbose" in names:
                assert "-v" in names


def test_shared_options_read_the_same_in_every_command():
    """The same concept has the same help (hence unit) where one definition serves all."""
    helps = {}
    for path, cmd in COMMANDS_BY_PATH.items():
        for p in cmd.params:
            if isinstance(p, click.Option) and p.opts[0] in ("--sample-time", "--encoder-counts", "--standstill"):
                helps.setdefault(p.opts[0], set()).add(p.help)
    assert helps.get("--encoder-counts") and all(len(h) == 1 for k, h in helps.items() if k != "--sample-time")


@pytest.mark.parametrize("old, args", [
    ("--csv", ["identify", "static", "data/table1_steady_state.csv", "--csv", "t.csv"]),
    ("--J0", ["identify", "dynamic", "emps", "--J0", "1"]),
    ("--start", ["identify", "dynamic", "emps", "--start", "free"]),
    ("--no-progress", ["study", "g.json", "--no-progress", "-o", "r.csv"]),
    ("'event'", ["simulate", "--scheme", "indri", "--simulator", "event"]),
])
def test_no_old_spelling_is_accepted(old, args, capsys):
    """0.1.0 was never released under the spellings of the early drafts: each is a usage
    error (one line naming it, exit 2), not a silent rename."""
    code, _, err = run(capsys, *args)
    assert code == 2 and err.count("\n") == 1 and old in err, err


def test_bad_input_is_one_line(capsys):
    code, _, err = run(capsys, "identify", "dynamic", "emps", "--jhat", "-1")
    assert code == 2 and err.strip().splitlines() == ["error: --jhat -1: must be a number > 0 (starting inertia)"]


# --------------------------------------------------------------------------- study
def test_study_is_listed_and_verify_is_no_command(tmp_path, capsys):
    code, out, _ = run(capsys, "--help")
    listed = [ln.split()[0] for ln in out.split("Commands:")[1].strip().splitlines()]
    assert code == 0 and listed == sorted(COMMANDS)
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps({"scheme": "indri", "gains": {"Kp": 900, "Kv": 60, "mu": 50}, "Jhat": 0.026}))
    args = [gains, "--inertia", "0.02,0.03", "--samples", "4", "--chunk-size", "4", "--horizon", "0.5",
            "--backend", "inprocess"]
    code, out, err = run(capsys, "study", *args, "-q", "-o", tmp_path / "a.csv")
    assert code == 0 and out.startswith("study: 4 cases") and "note" not in err
    code, _, err = run(capsys, "verify", *args, "-q", "-o", tmp_path / "b.csv")
    assert code == 2 and "No such command 'verify'" in err and not (tmp_path / "b.csv").exists()


# --------------------------------------------------------------------------- one parser
def test_parse_pairs_forms_and_errors():
    assert parse_pairs("Kp=900, Kv=60", "--gains", ("Kp", "Kv", "mu")) == {"Kp": 900.0, "Kv": 60.0}
    assert parse_pairs(("mu=1", "Kp=2"), "--fix") == {"mu": 1.0, "Kp": 2.0}
    assert parse_pairs(None, "--x") == {} and parse_pairs("", "--x") == {}
    cases = {"Kp": "--gains item 'Kp' is not KEY=VALUE (e.g. Kp=1)",
             "Kq=1": "--gains: 'Kq' is not a valid name (use Kp, Kv)",
             "Kp=1,Kp=2": "--gains: 'Kp' is given twice",
             "Kp=abc": "--gains Kp: 'abc' is text, not a number",
             "Kp=inf": "--gains Kp: inf is not a finite number"}
    for text, msg in cases.items():
        with pytest.raises(InputError, match="^" + msg.replace("(", r"\(").replace(")", r"\)")):
            parse_pairs(text, "--gains", ("Kp", "Kv"))


def test_every_key_value_option_names_itself(capsys):
    """--start used to report its errors as --gains: the one parser names the option."""
    code, _, err = run(capsys, "tune", "--scheme", "indri", "--inertia", "0.02", "--start", "Kp=-1")
    assert code == 2 and err.startswith("error: --start Kp: -1 must be > 0")


@pytest.mark.parametrize("cmd", [["identify", "static", "data/table1_steady_state.csv"], ["identify", "dynamic", "emps"]])
@pytest.mark.parametrize("beta", ["0", "11", "nan", "x"])
def test_one_beta_rule_for_both_identifications(cmd, beta, capsys):
    code, _, err = run(capsys, *cmd, "--beta", beta, "-o", "never.json")
    assert code == 2 and f"--beta {beta}" in err and "(0, 10]" in err


def test_parse_beta():
    assert parse_beta("free") is None and parse_beta(" FREE ") is None and parse_beta("2") == 2.0


# --------------------------------------------------------------------------- quiet demo
def test_demo_quiet_and_verbose_flags_reach_the_pipeline(tmp_path, capsys, monkeypatch):
    """-q: no progress line; -v: the full reports before the summary (the pipeline runs in
    tests/test_demo.py, which counts its summary; here a stand-in sees what the command
    passes)."""
    import frictune.studies.demo as demo

    def fake(out_dir, force, echo, progress, verbose, **kw):
        progress.step("[1/1] a step")
        echo("full tables" if verbose else "summary")
        return 0

    monkeypatch.setattr(demo, "run_demo", fake)
    assert run(capsys, "demo", "-o", tmp_path / "d")[1:] == ("summary\n", "[1/1] a step\n")
    assert run(capsys, "demo", "-o", tmp_path / "d", "-q", "-v")[1:] == ("full tables\n", "")


def _doc_reference() -> dict[str, dict[str, str]]:
    """docs/cli.md's reference tables: command path -> option name -> its default cell."""
    text = (ROOT / "docs" / "cli.md").read_text()
    tables = {}
    for part in text.split("\n### ")[1:]:
        head, _, body = part.partition("\n")
        rows = {}
        for line in body.splitlines():
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            if cells and cells[0].startswith("`-"):
                rows.update({name: cells[-1] for name in re.findall(r"`(-[-\w]+)`", cells[0])})
        tables[head.split("`")[1].removeprefix("frictune ")] = rows
    return tables


def _code_default(p: click.Option, ctx: click.Context) -> str:
    """The default cell an option must have, from the click parameter itself: what its help
    says after ``[default: ...]`` (a default the command computes), else the value click
    passes when the option is not given."""
    said = re.search(r"\[default: (.*)\]\.?\s*$", p.help or "")
    value = p.get_default(ctx)
    if said:
        return said.group(1)
    if p.required:
        return "required"
    if p.is_flag and not p.secondary_opts:
        return "on" if value else "off"
    if value is None or value == "" or value == () or "UNSET" in repr(value):  # click >= 8.3: UNSET, passed as None
        return "none"
    if p.secondary_opts:
        return f"`{p.opts[0] if value else p.secondary_opts[0]}`"
    return f"`{value}`"


@pytest.mark.parametrize("path", sorted(COMMANDS_BY_PATH))
def test_docs_cli_gives_every_option_with_its_default(path):
    """docs/cli.md's reference has a row for every option of every command (each of its
    spellings), with the default the code has: a new option without documentation, or a
    default changed in the code and not in the doc, fails here."""
    rows = _doc_reference().get(path)
    assert rows is not None, f"docs/cli.md has no section for frictune {path}"
    cmd = COMMANDS_BY_PATH[path]
    ctx = click.Context(cmd)
    wrong = []
    for p in cmd.params:
        if not isinstance(p, click.Option) or p.hidden:
            continue
        missing = [o for o in [*p.opts, *p.secondary_opts] if o not in rows]
        if missing:
            wrong.append(f"{missing}: no row")
        elif rows[p.opts[0]] != _code_default(p, ctx):
            wrong.append(f"{p.opts[0]}: the doc says {rows[p.opts[0]]!r}, the code {_code_default(p, ctx)!r}")
    assert not wrong, f"docs/cli.md, frictune {path}: " + "; ".join(wrong)


def test_identify_dynamic_defaults_are_what_the_command_fits(tmp_path, monkeypatch, capsys):
    """The defaults of --model, --symmetric, --offset and --closed-loop are resolved by the
    command, not by click: what reaches the fit must be what docs/cli.md says."""
    import frictune.identify.dynamic.solve as solve

    seen = []

    def fit(records, spec, **kw):
        seen.append((spec, kw["closed_loop"]))
        raise VerificationError("stop: the arguments are recorded")

    monkeypatch.setattr(solve, "fit_dynamic", fit)
    csv = tmp_path / "open.csv"
    t = np.arange(0.0, 2.0, 1e-3)
    np.savetxt(csv, np.c_[t, np.sin(3 * t), np.cos(7 * t)], delimiter=",", header="t,q,tau", comments="")
    for args in (["emps"], [csv], ["emps", "--asymmetric"]):
        assert run(capsys, "identify", "dynamic", *args)[0] == 3
    (emps, closed), (plain, open_), (asym, _) = seen
    rows = _doc_reference()["identify dynamic"]
    assert rows["--model"] == emps.kind == "coulomb-viscous"
    assert rows["--symmetric"] == ("--symmetric" if emps.symmetric else "--asymmetric") == "--symmetric"
    assert emps.offset and not asym.symmetric and not asym.offset
    assert rows["--offset"] == "--offset with --symmetric, else --no-offset"
    assert closed and not open_
    assert rows["--closed-loop"] == "--closed-loop when every record carries its loop (EMPS), else --open-loop"
