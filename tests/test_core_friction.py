"""Friction model: validation, presets, JSON, and the two evaluations of one definition."""

import casadi as ca
import numpy as np
import pytest

from frictune import Friction, InputError, StribeckSide, load_friction
from frictune.model.friction import check_number, stribeck_curve
from frictune.validate import number


def test_table1_preset_values():
    f = Friction.preset("table1")
    assert (f.positive.Fs, f.positive.Fc, f.positive.vs, f.positive.B) == (0.5738, 0.3919, 0.0667, 0.0820)
    assert (f.negative.Fs, f.negative.Fc, f.negative.vs, f.negative.B) == (0.5121, 0.3880, 0.0815, 0.0793)
    assert f.meta["J"] == 0.026
    s = Friction.preset("table1-symmetric")
    assert s.is_symmetric and s.positive.Fs == 0.5431


def test_sliding_matches_hand_formula():
    f = Friction.preset("table1")
    v = 0.1
    expect = 0.3919 + (0.5738 - 0.3919) * np.exp(-v / 0.0667) + 0.0820 * v
    assert f.sliding(v) == pytest.approx(expect, rel=1e-15)
    expect_n = -(0.3880 + (0.5121 - 0.3880) * np.exp(-v / 0.0815)) - 0.0793 * v
    assert f.sliding(-v) == pytest.approx(expect_n, rel=1e-15)
    assert f.sliding(0.0) == 0.0


def test_smooth_tends_to_exact_and_symbolic_agrees():
    f = Friction.preset("table1")
    v = np.array([-2.0, -0.5, -0.2, 0.2, 0.5, 2.0])
    assert np.allclose(f.smooth(v, 1e-4), f.sliding(v), rtol=1e-9, atol=1e-12)
    x = ca.SX.sym("v")
    fun = ca.Function("F", [x], [f.smooth(x, 0.01)])
    num = np.array([float(fun(vi)) for vi in v])
    assert np.allclose(num, f.smooth(v, 0.01), rtol=1e-13)
    assert float(fun(0.0)) == pytest.approx(0.0, abs=1e-12)  # odd at the origin


def test_lugre_constructor():
    f = Friction.from_lugre(a0=0.3, a1=0.2, v0=0.05, sigma2=0.01)
    p = f.positive
    assert (p.Fs, p.Fc, p.vs, p.beta, p.B) == (0.5, 0.3, 0.05, 2.0, 0.01)
    v = 0.03
    assert f.sliding(v) == pytest.approx((0.3 + 0.2 * np.exp(-(v / 0.05) ** 2)) + 0.01 * v)


def test_max_slope_against_numeric_derivative():
    for beta in (1.0, 2.0, 3.5):
        s = StribeckSide(Fs=0.6, Fc=0.4, vs=0.07, beta=beta, B=0.0)
        grid = np.linspace(0, 1.0, 200001)
        slope = np.max(np.abs(np.gradient(stribeck_curve(grid, 0.6, 0.4, 0.07, beta), grid)))
        assert s.max_slope() == pytest.approx(slope, rel=1e-3)


@pytest.mark.parametrize(
    "kw, word",
    [
        (dict(Fs=0.3, Fc=0.4, vs=0.1), "Fs"),
        (dict(Fs=0.5, Fc=0.4, vs=0.0), "vs"),
        (dict(Fs=0.5, Fc=0.4, vs=-1.0), "vs"),
        (dict(Fs=float("nan"), Fc=0.4, vs=0.1), "NaN"),
        (dict(Fs=0.5, Fc=0.4, vs=0.1, B=-1), "B"),
        (dict(Fs=0.5, Fc=0.4, vs=0.1, beta=0), "beta"),
    ],
)
def test_invalid_parameters_raise(kw, word):
    with pytest.raises(InputError, match=word):
        StribeckSide(**kw)


def test_none_and_symbols_pass_the_model_check_not_the_number_check():
    """As their docstrings say: ``validate.number`` refuses None and CasADi symbols; the
    model's ``check_number`` lets them through (an NLP's bounds handle them)."""
    x = ca.SX.sym("x")
    for value in (None, x):
        with pytest.raises(InputError, match="^gain Kp="):
            number("gain Kp", value)
        assert check_number("gain Kp", value) is value
    assert number("gain Kp", 2) == 2.0 and check_number("gain Kp", 2) == 2.0


def test_json_round_trip(tmp_path):
    f = Friction.preset("table1")
    path = tmp_path / "f.json"
    f.to_json(path)
    g = load_friction(str(path))
    assert g == f and g.meta["J"] == 0.026
    d = f.to_dict()
    assert set(d) >= {"positive", "negative", "offset"}
    d["negative"]["Fs"] = 0.1  # < Fc
    with pytest.raises(InputError, match="negative.Fs"):
        Friction.from_dict(d)


def test_bad_json_and_presets(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_friction(str(p))
    with pytest.raises(InputError, match="not found"):
        load_friction(str(tmp_path / "missing.json"))
    p.write_text('{"positive": {"Fs": 1, "Fc": 0.5}}')
    with pytest.raises(InputError, match="lacks"):
        load_friction(str(p))
