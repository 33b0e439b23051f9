"""One command line (issue 16): every option has help with its default, the same concept
has the same spelling in every command (the spellings of the early drafts are refused),
one KEY=VALUE parser, and a quiet demo."""

import json

import click
import pytest

from frictune.cli import COMMANDS, app, main
from frictune.errors import InputError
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


def test_docs_cli_lists_every_option_of_every_command():
    """docs/cli.md's reference (``python -m frictune.cli.options``) names every option in its
    command's section: a new option without documentation fails here."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "cli.md").read_text()
    sections = {}
    for part in text.split("\n### ")[1:]:
        head, _, body = part.partition("\n")
        sections[head.split("`")[1].removeprefix("frictune ")] = body
    for path, cmd in COMMANDS_BY_PATH.items():
        assert path in sections, f"docs/cli.md has no section for frictune {path}"
        for p in cmd.params:
            if isinstance(p, click.Option) and not p.hidden:
                assert f"`{max(p.opts, key=len)}`" in sections[path], f"docs/cli.md: frictune {path} {p.opts}"
