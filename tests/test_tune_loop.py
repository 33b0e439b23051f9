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
from frictune.friction import TABLE1_J

J5 = f"{0.5 * TABLE1_J}:{2 * TABLE1_J}:5"
BASE = ["tune", "--friction", "table1", "--inertia", J5, "-q", "--no-compare"]


def _run(tmp_path, name, *extra):
    out = tmp_path / f"{name}.json"
    rc = main(BASE + list(extra) + ["--out", str(out)])
    return rc, (json.loads(out.read_text()) if out.exists() else None)


# ---------------------------------------------------------------- impossible requests: the frontier
@pytest.fixture(scope="module")
def mallon_2nm(tmp_path_factory):
    """Mallon with |tau| <= 2 N m and settle <= 1 s over [0.013, 0.052]: not reachable."""
    d = tmp_path_factory.mktemp("mallon2")
    return _run(d, "gains", "--scheme", "mallon", "--tau-max", "2", "--settle", "1.0"), d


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
    rc2, doc2 = _run(d, "rerun", "--scheme", "mallon", "--tau-max", "2", "--settle", f"{settle:.4g}")
    assert rc2 == 0, doc2["reason"]
    assert doc2["verification"]["passed"] and max(
        s["settling_time"] for s in doc2["verification"]["scenarios"]) <= settle


def test_rerun_at_the_printed_torque_limit_passes(mallon_2nm):
    (rc, doc), d = mallon_2nm
    tau = doc["frontier"]["tau_max"]
    rc2, doc2 = _run(d, "rerun_tau", "--scheme", "mallon", "--tau-max", f"{1.02 * tau:.4g}", "--settle", "1.0")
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
