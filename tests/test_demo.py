"""`frictune demo`: the README's first command runs the whole pipeline on shipped data."""

import json

import pytest

from frictune.cli import main
from frictune.model.friction import load_friction
from frictune.model.schemes import load_gains


@pytest.mark.slow  # ~1 min; CI's quick start runs `frictune demo` itself, which exits 0 only when every design verifies
def test_demo_pipeline_writes_verified_outputs(tmp_path, capsys):
    out = tmp_path / "demo"
    code = main(["demo", "--out", str(out)])
    text, err = capsys.readouterr()
    assert code == 0, text[-2000:]
    # issue 16: one progress line per step on stderr (plain: not a terminal), a summary of at
    # most ~25 lines naming the full reports; the tables only in report-<scheme>.txt (and -v)
    steps = err.strip().splitlines()
    assert len(steps) == 3 and all(s.startswith(f"[{i + 1}/3]") for i, s in enumerate(steps)), err
    lines = text.strip().splitlines()
    assert len(lines) <= 25 and lines[-1] == f"wrote 12 files to {out}/", text
    for scheme in ("mallon", "indri"):
        report = out / f"report-{scheme}.txt"
        assert any(ln.startswith(f"{scheme}: PASSED") for ln in lines) and str(report) in text
        assert "continuous vs sampled, per scenario:" in report.read_text()
    assert "continuous vs sampled, per scenario:" not in text
    names = {p.name for p in out.iterdir()}
    for scheme in ("mallon", "indri"):
        assert {f"gains_{scheme}.json", f"verification_{scheme}.csv", f"responses_{scheme}.png"} <= names
        sch, doc = load_gains(str(out / f"gains_{scheme}.json"))
        assert sch.name == scheme and doc["passed"] is True
        # tuned for the 1 kHz, 16-bit drive: verified in the sampled loop and in continuous time
        assert doc["verification"]["loop"] == "sampled" and doc["verification"]["passed"] is True
        assert doc["continuous_verification"]["passed"] is True
    _mallon_rests_without_chatter(out / "gains_mallon.json")
    f = load_friction(str(out / "friction.json"))
    # identified from data generated from Table 1: close to it (the fit's own intervals are
    # tested in test_identify_static; here only that the demo used the fit)
    assert abs(f.positive.Fs - 0.5738) < 0.03 and abs(f.negative.Fc - 0.3880) < 0.02
    assert "Verdict" in (out / "report.md").read_text()
    # a second run keeps the first run's files
    before = (out / "friction.json").read_text()
    assert main(["demo", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and (out / "friction.json").read_text() == before
    json.loads(before)


def _mallon_rests_without_chatter(path):
    """Issue 17: the demo's Mallon design carries the standstill band; on every scenario of
    its sampled verification the torque changes sign at most once a second after settling
    (the demo's chatter spec) and the axis ends inside its in-position window. The same
    gains with the exact law (no band) chatter over ten times a second on every scenario."""
    import numpy as np

    from frictune.studies.demo import DEMO_INERTIAS, DEMO_SAMPLING
    from frictune.model.friction import TABLE1_J, Friction
    from frictune.tune import Spec, TuneProblem
    from frictune.tune.verify import verify

    sch, doc = load_gains(str(path))
    assert sch.standstill > 0
    rows = doc["verification"]["scenarios"]
    assert len(rows) >= 20 and all(r["chatter"] <= 1.0 for r in rows)
    assert all(abs(r["final_error"]) <= r["window"] for r in rows)
    pr = TuneProblem("mallon", Friction.from_dict(doc["friction"]), list(DEMO_INERTIAS), Jhat=TABLE1_J,
                     spec=Spec(settle=doc["task"]["spec"]["settle"], chatter=1.0), sampling=DEMO_SAMPLING)
    exact = verify(pr, sch.gains(), dense=False, sampling=DEMO_SAMPLING).table
    assert np.all(exact.chatter > 10) and not exact.passed.any()
