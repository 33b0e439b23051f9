"""The two-mass axis (first resonance) and the robustness card (issue 23)."""

import math

import numpy as np
import pytest

from frictune.errors import InputError
from frictune.model import frequency as fq
from frictune.model.friction import Friction
from frictune.model.resonance import Resonance
from frictune.model.sampling import Sampling
from frictune.model.schemes import Plant, make_scheme
from frictune.verification.robustness import robustness_card

TABLE1 = Friction.preset("table1")
TS = 1e-3
DEMO = {"Kp": 74.5, "Kv": 14.3, "mu": 52.2}  # the demo's Indri design of issue 23's table
FAST = {"Kp": 4900.0, "Kv": 140.0, "mu": 70.0}  # the hand-picked fast Indri of issue 20


@pytest.mark.parametrize("ratio", [0.25, 1.0, 4.0])
def test_resonance_and_antiresonance_are_the_closed_forms(ratio):
    """Undamped (zeta -> 0), no viscous friction: the poles of the motor-side axis are 0, 0
    and +-j w_r; its zeros +-j w_r / sqrt(1 + r); on the load side no zeros."""
    from scipy.signal import ss2tf

    w_r = 2 * math.pi * 150.0
    res = Resonance(w_r, damping=1e-9, ratio=ratio)
    A, b, c = res.state_space(0.026, 0.0)
    poles = np.sort_complex(np.linalg.eigvals(A))
    assert np.allclose(np.abs(poles.imag).max(), w_r, rtol=1e-9)
    num, _ = ss2tf(A, b[:, None], c[None, :], np.zeros((1, 1)))
    num = num[0][np.argmax(np.abs(num[0]) > 1e-12 * np.abs(num[0]).max()):]  # ss2tf's rounding in front
    zeros = np.roots(num)
    assert zeros.size == 2 and np.allclose(np.abs(zeros.imag), w_r / math.sqrt(1 + ratio), rtol=1e-6)
    assert res.antiresonance(0.026) == pytest.approx(w_r / math.sqrt(1 + ratio), rel=1e-12)
    A, b, c = Resonance(w_r, 1e-9, ratio, encoder="load").state_space(0.026, 0.0)
    num = ss2tf(A, b[:, None], c[None, :], np.zeros((1, 1)))[0][0]
    assert np.all(np.abs(num[:-2]) < 1e-9 * abs(num[-1]))  # c s + k: no s^2 term


@pytest.mark.parametrize("sampling", [None, Sampling(TS)], ids=["continuous", "sampled"])
def test_far_below_the_antiresonance_the_axis_is_rigid(sampling):
    """Well below w_a the two-mass axis is the rigid J s^2 + B s (its closed form, and the
    hold's exact closed form for a drive)."""
    J, B = 0.026, 0.3
    w = np.geomspace(0.5, 20.0, 30)
    x = 1j * w if sampling is None else np.exp(1j * w * TS)
    rigid = fq.axis_response(J, B, x, sampling)
    two = fq.axis_response(J, B, x, sampling, Resonance(2 * math.pi * 300.0))
    assert np.allclose(two, rigid, rtol=2e-3)
    # and it is not rigid near the resonance
    x = 1j * 2 * math.pi * 300.0 if sampling is None else np.exp(1j * 2 * math.pi * 300.0 * TS)
    assert abs(fq.axis_response(J, B, x, sampling, Resonance(2 * math.pi * 300.0))) > \
        3 * abs(fq.axis_response(J, B, x, sampling))


def test_issue_table_reproduced_by_the_two_mass_loop():
    """Issue 23's table (an independent sweep: continuous controller, hold and delay as
    exp(-1.5 s Ts), ratio 1, zeta 0.05) up to 200 Hz, within 10 %."""
    table = {(0, 0.013): [1.20, 1.75, 3.23, 1.74, 1.48, 1.45], (0, 0.052): [1.05, 1.13, 1.25, 1.17, 1.12, 1.10],
             (1, 0.013): [1.94, 5.87, 1.81, 75.7, 9.07, 7.59], (1, 0.052): [1.29, 1.53, 2.48, 1.68, 1.44, 1.51]}
    w = np.geomspace(0.1, math.pi / TS, 40000)
    for (k, J), row in table.items():
        sch = make_scheme("indri", (DEMO, FAST)[k], Jhat=0.026)
        for hz, want in zip((None, 400, 200, 100, 50, 30), row):
            if hz is not None and hz > 200:
                continue
            res = None if hz is None else Resonance(2 * math.pi * hz)
            L = fq.loop_response(sch, Plant(J, TABLE1), w, None, res) * np.exp(-1.5j * w * TS)
            if want > 50:  # on the edge of instability: only that it is far above the spec
                assert np.abs(1 / (1 + L)).max() > 20
                continue
            assert np.abs(1 / (1 + L)).max() == pytest.approx(want, rel=0.10), (k, J, hz)


@pytest.mark.parametrize("sampling, encoder", [(None, "load"), (Sampling(TS, delay=1), "motor")],
                         ids=["continuous", "sampled"])
def test_two_mass_ms_against_python_control(sampling, encoder):
    """The peak of |S| on the two-mass loop against python-control's frequency response of
    feedback(1, K P), K and P built by python-control from the state space. (Continuous
    and collocated, without a delay, this PID keeps Ms near 1: the encoder on the load.)"""
    import control

    sch = make_scheme("indri", DEMO, Jhat=0.026)
    res = Resonance(2 * math.pi * (120.0 if sampling else 400.0), damping=0.05, ratio=1.0, encoder=encoder)
    plant = Plant(0.013, TABLE1)
    ms, w_ms = fq.peak_sensitivity(sch, plant, sampling, resonance=res)
    K, P = fq.transfer_functions(sch, plant, sampling, res)
    S = control.feedback(1, K * P)
    w = np.linspace(0.8 * w_ms, 1.2 * w_ms, 20001)
    ref = np.abs(control.frequency_response(S, w).magnitude).max()
    assert ms == pytest.approx(ref, rel=1e-4)
    assert ms > 1.3  # the resonance is seen: the rigid loop's peak is lower
    assert ms > fq.peak_sensitivity(sch, plant, sampling)[0] + 0.2


def test_card_range_ends_are_at_the_spec():
    """Each resonance range's ends have Ms at the spec (to 1 %, by the full sweep of
    peak_sensitivity, a second method) and 5 % inside the range Ms exceeds it."""
    S = Sampling(TS, counts=65536, delay=1)
    sch = make_scheme("indri", DEMO, Jhat=0.026)
    plant = Plant(0.013, TABLE1)
    card = robustness_card(sch, [plant], S, spec=2.0)
    ranges = card.inertias[0].ranges
    assert ranges, str(card)
    for lo, hi in ranges:
        for hz in (lo, hi):
            ms = fq.peak_sensitivity(sch, plant, S, resonance=Resonance(2 * math.pi * hz))[0]
            assert ms == pytest.approx(2.0, rel=0.01), (lo, hi, hz)
        for hz in (lo * 1.05, hi / 1.05):
            assert fq.peak_sensitivity(sch, plant, S, resonance=Resonance(2 * math.pi * hz))[0] > 2.0
    assert "J=0.013" in str(card) and len(str(card).splitlines()) == 2


def test_card_summary_is_the_union_of_the_ranges_over_the_inertias():
    from frictune.verification.robustness import InertiaCard, RobustnessCard

    rigid = {"delay_margin": 1e-3}
    cards = [InertiaCard(0.013, rigid, [[103.0, 500.0]], 6.99, 500.0, 3, 0),
             InertiaCard(0.018, rigid, [[173.0, 386.0], [487.0, 500.0]], 2.56, 500.0, 4, 1),
             InertiaCard(0.026, rigid, [], 1.8, 266.0, 6, 2),
             InertiaCard(0.052, rigid, [[7.24, 10.2]], 2.18, 7.9, 9, 4)]
    card = RobustnessCard(2.0, 0.05, 1.0, "motor", (7.24, 500.0), Sampling(1e-3), cards)
    line = card.summary()
    assert "7.24-10.2 Hz or 103-500 Hz: a resonance there raises Ms above 2 (J 0.013, 0.018, 0.052; worst 6.99 " \
           "at 500 Hz, J 0.013); 0 more samples of delay keep Ms within 2" in line, line
    clean = RobustnessCard(2.0, 0.05, 1.0, "motor", (7.24, 500.0), None, [cards[2]])
    assert "no resonance from 7.24 to 500 Hz raises Ms above 2; delay margin 1 ms" in clean.summary()


def test_card_delay_counts_against_the_loop_with_that_delay():
    """The extra delay the card says the loop tolerates: the drive modelled with that much
    more computation delay is stable (and within the spec), one sample more is not."""
    S = Sampling(TS, counts=65536, delay=0)
    sch = make_scheme("indri", FAST, Jhat=0.026)
    plant = Plant(0.013, TABLE1)
    c = robustness_card(sch, [plant], S, spec=2.0).inertias[0]
    assert 0 <= c.extra_delay_within_spec <= c.extra_delay_stable < 3
    from dataclasses import replace

    ms = [fq.peak_sensitivity(sch, plant, replace(S, delay=d))[0] for d in range(4)]
    assert math.isfinite(ms[c.extra_delay_stable]) and not math.isfinite(ms[c.extra_delay_stable + 1])
    k = c.extra_delay_within_spec
    assert ms[k] <= 2.0 and ms[k + 1] > 2.0


@pytest.mark.parametrize("text, where", [
    ("0Hz", "positive"), ("-5Hz", "positive"), ("100", "unit"), ("100kHz", "unit"), ("100Hz,zeta=0", "zeta"),
    ("100Hz,zeta=1", "zeta"), ("100Hz,ratio=0", "ratio"), ("100Hz,encoder=arm", "encoder"), ("100Hz,k=3", "zeta="),
    ("abcHz", "unit"), ("100Hz,zeta=x", "not a number"),
])
def test_bad_resonance_is_one_line_naming_the_option(text, where):
    with pytest.raises(InputError) as e:
        Resonance.parse(text)
    msg = str(e.value)
    assert msg.startswith("--resonance") and where in msg and "\n" not in msg


def test_resonance_spellings():
    r = Resonance.parse("100Hz,zeta=0.1,ratio=2,encoder=load")
    assert r.frequency == pytest.approx(2 * math.pi * 100) and (r.damping, r.ratio, r.encoder) == (0.1, 2.0, "load")
    assert Resonance.parse("628.3rad/s").frequency == pytest.approx(628.3)


@pytest.mark.parametrize("value", ["0Hz", "100", "100Hz,zeta=2", "100Hz,ratio=-1"])
def test_tune_refuses_a_bad_resonance_before_any_work(tmp_path, capsys, value):
    from frictune.cli import main

    rc = main(["tune", "--scheme", "indri", "--inertia", "0.013:0.052:3", "-q", "--resonance", value,
               "--out", str(tmp_path / "g.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--resonance" in err[0] and "Traceback" not in err[0]
    assert list(tmp_path.iterdir()) == []


def test_card_in_gains_json_is_the_design_s(tmp_path):
    """The robustness card a tune writes is the card of the gains in the same file (read
    back through load_gains), with one entry per inertia of the interval."""
    import json

    from frictune.model.schemes import load_gains
    from frictune.tune import tune

    res = tune("indri", TABLE1, "0.013:0.052:2", settle=0.5, moves=[1.0], saturation="avoid", compare=False,
               search=False, dense=False, max_rounds=1)
    out = tmp_path / "g.json"
    out.write_text(json.dumps(res.to_dict(), default=float))
    scheme, doc = load_gains(str(out))
    card = doc["robustness"]
    assert [c["J"] for c in card["inertias"]] == pytest.approx(res.problem.inertias.tolist())
    again = robustness_card(scheme, [Plant(J, TABLE1) for J in res.problem.inertias], None, spec=2.0)
    for a, b in zip(card["inertias"], again.inertias):
        assert a["rigid"]["ms"] == pytest.approx(b.rigid["ms"], rel=1e-9)
        assert len(a["resonance_ranges_hz"]) == len(b.ranges)
    assert res.card.summary() in str(res)


def test_plot_margins_draws_the_loops_it_names():
    """The margins plot's solid curves peak at the card's rigid Ms, its dashed ones at the Ms
    of the two-mass loop of the problem's resonance, and the spec line sits at the spec."""
    from frictune.model.frequency import peak_sensitivity
    from frictune.tune import tune

    res100 = Resonance.parse("100Hz")
    res = tune("indri", TABLE1, "0.013:0.052:2", settle=0.5, moves=[1.0], saturation="avoid", compare=False,
               search=False, dense=False, max_rounds=1, resonance=res100)
    fig = res.plot_margins()
    lines = fig.axes[0].get_lines()
    solid = [ln for ln in lines if ln.get_linestyle() == "-"]
    dashed = [ln for ln in lines if ln.get_linestyle() == "--"]
    assert len(solid) == len(dashed) == res.problem.inertias.size == 2
    for J, s_, d_, c in zip(res.problem.inertias, solid, dashed, res.card.inertias):
        assert 10 ** (max(s_.get_ydata()) / 20) == pytest.approx(c.rigid["ms"], rel=2e-3)
        plant = Plant(float(J), TABLE1)
        ms, _ = peak_sensitivity(res.scheme, plant, None, resonance=res100)
        assert 10 ** (max(d_.get_ydata()) / 20) == pytest.approx(ms, rel=2e-3)
        w = 2 * np.pi * np.asarray(d_.get_xdata())
        two_mass = 20 * np.log10(np.abs(fq.sensitivity(res.scheme, plant, w, None, res100)))
        np.testing.assert_allclose(d_.get_ydata(), two_mass, atol=1e-9)
        assert np.max(np.abs(np.asarray(d_.get_ydata()) - s_.get_ydata())) > 3.0  # the dip at the antiresonance
    spec = [ln for ln in lines if ln.get_linestyle() == ":"]
    assert 10 ** (spec[0].get_ydata()[0] / 20) == pytest.approx(2.0)
