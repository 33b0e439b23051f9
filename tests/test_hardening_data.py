"""Degenerate data get a decision (issue 14, class 6): a refusal with exit 2 where the data
cannot determine the model, a warning with exit 3 where the fit exists but is implausible.

The data are made from the seed's Table 1 friction (``data/make_table1_data.py``) with
one defect each; the shipped real data (Table 1, the three screw drives, the EMPS
plateaus) are the controls: they must keep exiting 0 and fitting as before.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from frictune.cli import main
from frictune.data import make_table1_data as t1
from frictune.errors import InputError
from frictune.model.friction import Friction
from frictune.identify import fit_static, read_emps
from frictune.identify.static.fit import distinct_speeds

REPO = Path(__file__).resolve().parent.parent
TABLE1 = Friction.preset("table1")


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def table(path: Path, v, tau, head="velocity [rad/s],torque [N m]") -> Path:
    path.write_text(head + "\n" + "\n".join(f"{a:.9g},{b:.9g}" for a, b in zip(v, tau)) + "\n")
    return path


def run(capsys, folder, *args):
    before = snapshot(folder)
    rc = main(["identify", "static", *map(str, args)])
    out, err = capsys.readouterr()
    return rc, out, err.strip().splitlines(), before != snapshot(folder)


V, TAU = t1.make()  # 25 speeds per direction, 0.01 ... 3 rad/s, noise 0.004 N m


# --------------------------------------------------------------------------- refusals (exit 2)
REFUSALS = {
    "constant torque": (V, np.full_like(TAU, 0.4), [], ("at every speed", "--torque-col")),
    "torque sign flipped": (V, -TAU, [], ("opposes the wrong way", "--flip-torque")),
    "two speeds per direction": (np.repeat([0.1, 1.0, -0.1, -1.0], 6), np.repeat([0.55, 0.5, -0.5, -0.45], 6), [],
                                 ("2 distinct speed(s)", "4 parameters", "--model coulomb-viscous")),
    "one side pushed by a load": (V, TAU + 0.6, [], ("q'<0", "--offset")),
    "one direction, flipped": (V[V > 0], -TAU[V > 0], ["--symmetric"], ("opposes the wrong way", "--flip-torque")),
    "three speeds, beta free": (np.repeat([0.05, 0.2, 1.0, -0.05, -0.2, -1.0], 4),
                                np.repeat([0.5, 0.45, 0.47, -0.5, -0.45, -0.47], 4), ["--beta", "free"],
                                ("3 distinct speed(s)", "5 parameters")),
}


@pytest.mark.parametrize("case", list(REFUSALS))
def test_degenerate_data_refused(case, tmp_path, capsys):
    v, tau, extra, words = REFUSALS[case]
    data = table(tmp_path / "d.csv", v, tau)
    rc, _, err, changed = run(capsys, tmp_path, data, "--out", tmp_path / "f.json", *extra)
    assert rc == 2 and len(err) == 1 and "d.csv" in err[0], err
    for w in words:
        assert w in err[0], (w, err[0])
    assert not changed


def test_flip_torque_recovers_the_friction_the_data_were_made_with(tmp_path, capsys):
    """The suggested remedy works: the flipped table fitted with --flip-torque is Table 1."""
    data = table(tmp_path / "d.csv", V, -TAU)
    rc = main(["identify", "static", str(data), "--flip-torque", "-q", "--out", str(tmp_path / "f.json")])
    assert rc == 0, capsys.readouterr().err
    fit = Friction.from_dict(json.loads((tmp_path / "f.json").read_text()))
    assert fit.positive.Fc == pytest.approx(TABLE1.positive.Fc, rel=0.02)
    assert fit.negative.Fc == pytest.approx(TABLE1.negative.Fc, rel=0.02)


def test_two_speeds_would_have_put_fc_off():
    """Why two speeds are refused: with 4 parameters per side, curves through the same two
    points exist for very different Coulomb levels (the model is not determined); here two
    exact, physically valid ones (every parameter >= 0) with Fc 2x apart."""
    s = np.array([0.1, 1.0])
    y = TABLE1.positive.curve(s) + TABLE1.positive.B * s  # the two measured points
    fits = []
    for fc, vs in ((0.2, 0.5), (0.4, 0.05)):
        dF, B = np.linalg.solve(np.c_[np.exp(-s / vs), s], y - fc)  # y = Fc + dF e^(-s/vs) + B s
        side = Friction.symmetric(fc + dF, fc, vs, 1.0, B).positive
        assert side.curve(s) + side.B * s == pytest.approx(y, abs=1e-12)
        fits.append(side)
    assert fits[1].Fc / fits[0].Fc == pytest.approx(2.0)


def test_emps_plateaus_have_three_speeds_for_a_four_parameter_side():
    data = read_emps()
    assert distinct_speeds(data.velocity[data.velocity > 0]).size == 3
    with pytest.raises(InputError, match="3 distinct speed"):
        fit_static(data)  # Stribeck per side: 4 parameters
    fit_static(data, model="coulomb-viscous", offset=True)  # 2 per side: determined


# --------------------------------------------------------------------------- implausible (exit 3)
def _stribeck(vs, speeds):
    f = Friction.symmetric(0.6, 0.4, vs, 1.0, 0.05)
    v = np.r_[speeds, -speeds]
    return v, f.sliding(v) + np.random.default_rng(1).normal(0, 0.002, v.size)


IMPLAUSIBLE = {
    "vs beyond the fastest speed": (*_stribeck(2.0, np.geomspace(0.01, 1.0, 20)), [],
                                    ("vs =", "beyond the fastest measured speed", "Fc is extrapolated")),
    "rpm set-points under rad/s": (np.r_[np.geomspace(20, 1000, 12).round(), -np.geomspace(20, 1000, 12).round()],
                                   None, [], ("whole-number set-points", "--velocity-unit rpm")),
    "speeds beyond any motor": (V * 1000, TAU, [], ("28,648 rpm", "look like rpm", "--velocity-unit rpm")),
}


@pytest.mark.parametrize("case", list(IMPLAUSIBLE))
def test_implausible_fit_exit_3_with_the_reason(case, tmp_path, capsys):
    v, tau, extra, words = IMPLAUSIBLE[case]
    if tau is None:  # Table 1 friction at the speeds in rad/s the rpm numbers stand for
        tau = TABLE1.sliding(v * 2 * np.pi / 60)
    data = table(tmp_path / "d.csv", v, tau)
    out = tmp_path / "f.json"
    rc, _, err, _ = run(capsys, tmp_path, data, "--out", out, "-q", *extra)
    assert rc == 3 and len(err) == 1 and err[0].startswith("error: the fit is implausible"), err
    for w in words:
        assert w in err[0], (w, err[0])
    doc = json.loads(out.read_text())  # the fit exists: it is written, with the reason kept in it
    assert any(words[0] in w for w in doc["warnings"])


def test_rpm_confirmed_or_converted(tmp_path, capsys):
    rpm = np.r_[np.geomspace(20, 1000, 12).round(), -np.geomspace(20, 1000, 12).round()]
    data = table(tmp_path / "d.csv", rpm, TABLE1.sliding(rpm * 2 * np.pi / 60))
    for unit in ("rpm", "rad/s"):  # converted, or confirmed as it stands: both exit 0
        rc = main(["identify", "static", str(data), "-q", "--velocity-unit", unit, "--out",
                   str(tmp_path / f"{unit.replace('/', '')}.json")])
        assert rc == 0, capsys.readouterr().err
    fit = Friction.from_dict(json.loads((tmp_path / "rpm.json").read_text()))
    assert fit.positive.Fc == pytest.approx(TABLE1.positive.Fc, rel=1e-3)


@pytest.mark.parametrize("source, kw", [
    ("table1_steady_state.csv", {}),
    ("screw_drives/driveNo1", {"nominal_torque": 9.84e-3}),
    ("screw_drives/driveNo2", {"nominal_torque": 9.84e-3}),
    ("screw_drives/driveNo3", {"nominal_torque": 9.84e-3}),
])
def test_shipped_data_stay_plausible(source, kw, tmp_path, capsys):
    args = ["identify", "static", str(REPO / "data" / source), "-q", "--out", str(tmp_path / "f.json")]
    if kw:
        args += ["--nominal-torque", str(kw["nominal_torque"])]
    assert main(args) == 0, capsys.readouterr().err


def test_distinct_speeds_bins_not_chains():
    # repeats of one set-point within 1 % are one speed; a dense noisy cloud is many
    assert distinct_speeds(np.array([0.1, 0.1004, 0.0998, 1.0, 1.003, -0.1002])).size == 2
    assert distinct_speeds(np.geomspace(0.01, 3, 25)).size == 25  # Table 1: every speed
    cloud = np.random.default_rng(0).uniform(0.1, 20, 5000)
    assert 300 < distinct_speeds(cloud).size <= np.log(200) / np.log(1.01) + 1  # 1 % groups over 0.1-20
