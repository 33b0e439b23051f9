"""CLI contract of the core commands: exit codes, one-line errors, JSON keys, no partial files."""

import json

import pytest

from frictune.cli import main


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_simulate_writes_contract_json_and_plot(tmp_path, capsys):
    out, fig = tmp_path / "r.json", tmp_path / "r.png"
    code, text, _ = run(capsys, "simulate", "--scheme", "mallon", "--gains", "n1=0.4,n2=0.02,L=80",
                        "--friction", "table1", "--inertia", "0.026", "--horizon", "6", "--out", str(out), "--plot", str(fig))
    assert code == 0 and "settling time" in text
    doc = json.loads(out.read_text())
    m = doc["metrics"]
    for key in ("final_error", "settling_time", "overshoot", "max_torque", "stuck", "limit_cycle"):
        assert key in m
    assert m["stuck"] is True and doc["scheme"] == "mallon" and doc["gains"]["L"] == 80
    assert fig.stat().st_size > 10000


def test_simulate_reads_gains_file_and_csv_out(tmp_path, capsys):
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps({"scheme": "indri", "gains": {"Kp": 900, "Kv": 60, "mu": 50}, "Jhat": 0.026}))
    csv = tmp_path / "t.csv"
    code, text, _ = run(capsys, "simulate", "--gains", str(gains), "--inertia", "0.03", "--horizon", "1", "--out", str(csv))
    assert code == 0 and "Jhat=0.026" in text
    assert csv.read_text().splitlines()[0].startswith("t,q,v,tau")


@pytest.mark.parametrize(
    "args, word",
    [
        (["--scheme", "indri", "--gains", "Kp=-1"], "Kp"),
        (["--scheme", "indri", "--gains", "Kp=nan"], "NaN"),
        (["--scheme", "mallon", "--gains", "L=abc"], "not a number"),
        (["--scheme", "mallon", "--gains", "Kp=3"], "not a gain"),
        (["--scheme", "indri", "--inertia", "0"], "inertia"),
        (["--scheme", "indri", "--inertia", "-2"], "inertia"),
        (["--scheme", "indri", "--horizon", "0"], "horizon"),
        (["--scheme", "indri", "--step", "0"], "step"),
        (["--scheme", "indri", "--friction", "missing.json"], "not found"),
        (["--scheme", "indri", "--friction", "tablex"], "not found"),
        (["--scheme", "mallon", "--r", "-1"], "--r"),
        (["--scheme", "pid"], "pid"),
        (["--gains", "Kp=1"], "--scheme"),
        (["--scheme", "indri", "--out", "x.txt"], ".json or .csv"),
    ],
)
def test_simulate_bad_input_one_line_exit_2(args, word, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, "simulate", *args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err and word in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_invalid_friction_file_is_exit_2(tmp_path, capsys):
    f = tmp_path / "f.json"
    f.write_text(json.dumps({"positive": {"Fs": 0.3, "Fc": 0.4, "vs": 0.1}, "negative": {"Fs": 0.5, "Fc": 0.4, "vs": 0.1}}))
    code, _, err = run(capsys, "simulate", "--scheme", "indri", "--friction", str(f))
    assert code == 2 and "Fs" in err and str(f) in err


def test_existing_output_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "r.json"
    out.write_text("precious")
    code, _, err = run(capsys, "simulate", "--scheme", "indri", "--horizon", "0.5", "--out", str(out))
    assert code == 2 and "--force" in err and out.read_text() == "precious"
    code, _, _ = run(capsys, "simulate", "--scheme", "indri", "--horizon", "0.5", "--out", str(out), "--force")
    assert code == 0 and json.loads(out.read_text())["scheme"] == "indri"


def test_usage_errors_are_exit_2(capsys):
    assert run(capsys, "nonsense")[0] == 2
    assert run(capsys, "simulate", "--horizon", "abc")[0] == 2
    assert run(capsys, "--help")[0] == 0
