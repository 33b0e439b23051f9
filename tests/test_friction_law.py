"""The friction law of :mod:`frictune.model.friction` checked by hand: an asymmetric model with
``beta != 1`` and viscous terms on both sides, each branch, the smooth NLP form, the exact law
on CasADi symbols, the steepest slope, copies and batches, and the JSON contract's one-line
errors (each naming its key path). Written against the survivors of a mutation run
(docs/performance.md, "mutation testing")."""

import json
import math
import sys

import casadi as ca
import numpy as np
import pytest

import frictune.model.friction as friction_module
from frictune import Friction, InputError, StribeckSide, load_friction
from frictune.model.friction import check_number, sliding_branch, stribeck_curve

# q' > 0: Fs 0.6, Fc 0.4, vs 0.1, beta 2 (Gaussian), B 0.05; q' < 0: Fs 0.5, Fc 0.3, vs 0.2, beta 1, B 0.02
POS = dict(Fs=0.6, Fc=0.4, vs=0.1, beta=2.0, B=0.05)
NEG = dict(Fs=0.5, Fc=0.3, vs=0.2, beta=1.0, B=0.02)
E1 = math.exp(-1.0)


def _model(offset=0.0):
    return Friction(StribeckSide(**POS), StribeckSide(**NEG), offset)


# ----------------------------------------------------------------------------- the law by hand
def test_sliding_friction_by_hand_on_both_sides_and_zero_at_rest():
    f = _model()
    # at v = vs of each side the Stribeck term is (Fs - Fc) e^-1 whatever beta
    plus = 0.4 + 0.2 * E1 + 0.05 * 0.1
    minus = -(0.3 + 0.2 * E1) + 0.02 * -0.2
    assert f.sliding(0.1) == pytest.approx(plus, rel=1e-15)
    assert f.sliding(-0.2) == pytest.approx(minus, rel=1e-15)
    got = f.sliding(np.array([0.1, 0.0, -0.2]))
    assert got == pytest.approx([plus, 0.0, minus], rel=1e-15)
    assert f.coulomb_stribeck(np.array([0.1, 0.0, -0.2])) == pytest.approx([0.4 + 0.2 * E1, 0.0, -(0.3 + 0.2 * E1)])
    # beta = 2 on the positive side: at v = 2 vs the term is (Fs - Fc) e^-4
    assert f.sliding(0.2) == pytest.approx(0.4 + 0.2 * math.exp(-4.0) + 0.05 * 0.2, rel=1e-15)


def test_a_held_branch_keeps_its_side_whatever_the_sign_of_v():
    f = _model()
    # the positive branch at v = -0.1: +g+(0.1) + B+ (-0.1); the negative one at v = +0.2
    assert f.sliding(-0.1, sign=1) == pytest.approx(0.4 + 0.2 * E1 - 0.005, rel=1e-15)
    assert f.sliding(0.2, sign=-1) == pytest.approx(-(0.3 + 0.2 * E1) + 0.004, rel=1e-15)
    assert isinstance(f.sliding(-0.1, sign=1), float)
    # the same held branches on arrays
    got = f.sliding(np.array([-0.1, 0.2]), sign=np.array([1.0, -1.0]))
    assert got == pytest.approx([0.4 + 0.2 * E1 - 0.005, -(0.3 + 0.2 * E1) + 0.004], rel=1e-15)
    assert f.sliding(np.array([-0.1]), sign=1) == pytest.approx([0.4 + 0.2 * E1 - 0.005], rel=1e-15)
    # one branch function: sign g(|v|) + B v
    assert sliding_branch(-0.1, 1.0, **POS) == pytest.approx(0.4 + 0.2 * E1 - 0.005, rel=1e-15)
    assert sliding_branch(0.2, -1.0, **NEG) == pytest.approx(-(0.3 + 0.2 * E1) + 0.004, rel=1e-15)


def test_smooth_law_closed_form_and_its_floor_at_rest():
    """Symmetric: ``tanh(v/eps) g(v tanh(v/eps)) + B v``; far from 0 the exact law."""
    f = Friction.symmetric(0.6, 0.4, 0.1, 1.0, 0.05)
    eps, v = 0.01, 0.01
    s = math.tanh(1.0)
    expect = s * (0.4 + 0.2 * math.exp(-(v * s + 1e-12) / 0.1)) + 0.05 * v
    assert f.smooth(v, eps) == pytest.approx(expect, rel=1e-12)
    a = _model()
    w = np.array([-1.0, -0.5, 0.5, 1.0])
    assert a.smooth(w, 1e-4) == pytest.approx(a.sliding(w), rel=1e-12)
    # a fractional exponent at rest: the floor keeps (s/vs)^beta real
    frac = Friction.symmetric(0.6, 0.4, 0.1, 1.5, 0.05)
    assert frac.smooth(0.0, 0.01) == 0.0
    assert np.isfinite(frac.smooth(np.array([0.0, 1e-9]), 0.01)).all()


def test_the_exact_law_on_symbols_matches_the_numbers():
    """The C export writes the exact (set-valued at 0) law from symbols: sign and fabs."""
    f = _model()
    x = ca.SX.sym("v")
    fun = ca.Function("F", [x], [f.sliding(x)])
    for v in (-0.3, -0.2, 0.0, 0.1, 0.25):
        assert float(fun(v)) == pytest.approx(float(f.sliding(v)), rel=1e-14, abs=1e-15)
    smooth = ca.Function("S", [x], [f.smooth(x, 0.01)])
    assert float(smooth(0.1)) == pytest.approx(float(f.smooth(0.1, 0.01)), rel=1e-14)


def test_symbols_are_recognised_once_casadi_is_imported(monkeypatch):
    """Before casadi is imported nothing can be a symbol (and casadi is not imported for it);
    after, its SX and MX are."""
    monkeypatch.setattr(friction_module, "_SYMBOLS", ())
    monkeypatch.delitem(sys.modules, "casadi")
    assert friction_module._is_symbolic(1.0) is False
    assert friction_module._SYMBOLS == () and "casadi" not in sys.modules
    monkeypatch.setitem(sys.modules, "casadi", ca)
    assert friction_module._is_symbolic(2.0, ca.SX.sym("a")) is True
    assert friction_module._SYMBOLS == (ca.SX, ca.MX)
    assert friction_module._is_symbolic(ca.MX.sym("b")) and not friction_module._is_symbolic(np.ones(2), 3.0)


def test_a_side_with_symbolic_parameters_is_left_to_the_nlp():
    fs, fc, b = ca.SX.sym("Fs"), ca.SX.sym("Fc"), ca.SX.sym("B")
    for kw in (dict(Fs=fs, Fc=0.3), dict(Fs=0.6, Fc=fc), dict(Fs=0.6, Fc=0.3, B=b)):
        side = StribeckSide(vs=0.1, **kw)
        g = ca.Function("g", [fs, fc, b], [side.curve(0.1) + 0 * fs + 0 * fc + 0 * b])
        vals = {"Fs": 0.6, "Fc": 0.3}
        assert float(g(vals["Fs"], vals["Fc"], 0.0)) == pytest.approx(0.3 + 0.3 * E1, rel=1e-14)
    # a symbolic Fs with a numeric speed still builds the curve's expression
    assert isinstance(stribeck_curve(0.05, fs, 0.3, 0.1, 1.0), ca.SX)


# ----------------------------------------------------------------------------- slope, copies, batches
def test_steepest_slope_closed_forms():
    # beta = 1: (Fs - Fc)/vs at rest; Fs - Fc = 1 exactly still has a slope
    assert StribeckSide(1.5, 0.5, 0.25).max_slope() == 4.0
    assert StribeckSide(0.5, 0.5, 0.25).max_slope() == 0.0
    # beta = 2: at (s/vs)^2 = 1/2, |g'| = 2 dF/vs sqrt(1/2) e^-1/2
    f = _model()
    pos = 2 * 0.2 / 0.1 * math.sqrt(0.5) * math.exp(-0.5)
    assert f.positive.max_slope() == pytest.approx(pos, rel=1e-14)
    assert f.max_slope() == pytest.approx(max(pos, 0.2 / 0.2), rel=1e-14)
    flat_pos = Friction(StribeckSide(0.4, 0.4, 0.1), StribeckSide(**NEG))
    assert flat_pos.max_slope() == pytest.approx(1.0)


def test_scaled_multiplies_the_named_parameters_on_both_sides():
    f = Friction(StribeckSide(**POS), StribeckSide(**NEG), 0.1, {"source": "x"})
    g = f.scaled(Fs=2.0, Fc=1.5, vs=0.5, B=3.0, offset=2.0, bogus=7.0)
    assert g.positive.to_dict() == pytest.approx(dict(Fs=1.2, Fc=0.6, vs=0.05, beta=2.0, B=0.15))
    assert g.negative.to_dict() == pytest.approx(dict(Fs=1.0, Fc=0.45, vs=0.1, beta=1.0, B=0.06))
    assert g.offset == pytest.approx(0.2) and g.meta == {"source": "x"}
    assert f.scaled(Fs=1.0).offset == 0.1 and f.scaled().positive == f.positive


def test_stack_gives_one_batch_model_that_evaluates_like_each():
    a, b = _model(0.1), Friction.symmetric(0.7, 0.5, 0.05, 1.0, 0.01, offset=-0.2)
    s = Friction.stack([a, b])
    assert s.positive.Fs.tolist() == [0.6, 0.7] and s.negative.vs.tolist() == [0.2, 0.05]
    assert s.positive.beta.tolist() == [2.0, 1.0] and s.negative.B.tolist() == [0.02, 0.01]
    assert s.offset.tolist() == [0.1, -0.2]
    v = np.array([0.1, -0.1])
    assert s.sliding(v) == pytest.approx([a.sliding(0.1), b.sliding(-0.1)], rel=1e-15)
    with pytest.raises(InputError, match="cannot stack an empty list of friction models"):
        Friction.stack([])


def test_the_model_prints_as_a_table():
    f = Friction(StribeckSide(**POS), StribeckSide(**NEG), 0.25)
    assert str(f).splitlines() == [
        "              Fs        Fc        vs      beta         B",
        "q'>0         0.6       0.4       0.1         2      0.05",
        "q'<0         0.5       0.3       0.2         1      0.02",
        "offset 0.25 N m"]


# ----------------------------------------------------------------------------- constructors and presets
def test_symmetric_and_lugre_constructors():
    s = Friction.symmetric(0.6, 0.4, 0.1, J=0.5)
    assert s.positive.to_dict() == dict(Fs=0.6, Fc=0.4, vs=0.1, beta=1.0, B=0.0) and s.offset == 0.0
    assert s.is_symmetric and s.meta == {"J": 0.5}
    lu = Friction.from_lugre(0.3, 0.2, 0.05)  # Fs = a0 + a1, Fc = a0, vs = v0, beta = 2, B = sigma2
    assert lu.positive.to_dict() == pytest.approx(dict(Fs=0.5, Fc=0.3, vs=0.05, beta=2.0, B=0.0))
    assert lu.offset == 0.0 and lu.meta == {"source": "LuGre static map"}
    lu2 = Friction.from_lugre(0.3, 0.2, 0.05, sigma2=0.01, offset=0.1)
    assert lu2.negative.B == 0.01 and lu2.offset == 0.1


def test_presets_and_load_friction():
    s = Friction.preset("table1-symmetric")
    assert s.positive.to_dict() == dict(Fs=0.5431, Fc=0.3939, vs=0.0758, beta=1.0, B=0.0801)
    assert s.meta == {"source": "Table 1, 'mean value' column (symmetric fit)", "J": 0.026}
    assert load_friction("table1") == Friction.preset("table1")
    assert load_friction(s) is s
    assert load_friction(s.to_dict()) == s
    with pytest.raises(InputError) as exc:
        Friction.preset("table9")
    assert str(exc.value) == "unknown friction preset 'table9': use a JSON file or one of table1, table1-symmetric"


def test_check_number_refuses_only_what_is_asked():
    assert check_number("gain Kp", -1.0) == -1.0  # a sign is allowed by default
    assert check_number("gain Kp", 0.0, nonnegative=True) == 0.0
    with pytest.raises(InputError):
        check_number("gain Kp", -1.0, nonnegative=True)
    with pytest.raises(InputError):
        check_number("gain Kp", 0.0, positive=True)
    with pytest.raises(InputError) as exc:
        StribeckSide(float("nan"), 0.3, 0.1)
    assert str(exc.value).startswith("friction parameter Fs=nan ")
    with pytest.raises(InputError) as exc:
        StribeckSide(0.5, -0.3, 0.1)
    assert str(exc.value) == "friction parameter Fc=-0.3 must be >= 0"


# ----------------------------------------------------------------------------- JSON contract
SIDE = {"Fs": 0.5, "Fc": 0.4, "vs": 0.1}


@pytest.mark.parametrize("doc, message", [
    ({"positive": SIDE, "negative": {**SIDE, "beta": 11}},
     "negative.beta: 11 is out of range (give a number in - > 0 and <= 10)"),
    ({"positive": SIDE, "negative": {**SIDE, "beta": 10}}, None),
    ({"positive": {**SIDE, "Fs": -0.5}, "negative": SIDE}, "positive.Fs: -0.5 must be >= 0 (give a number in N m >= 0)"),
    ({"positive": SIDE, "negative": {**SIDE, "Fc": -0.4}},
     "negative.Fc: -0.4 must be >= 0 (give a number in N m >= 0)"),
    ({"positive": {**SIDE, "B": -1}, "negative": SIDE},
     "positive.B: -1 must be >= 0 (give a number in N m s/rad >= 0)"),
    ({"positive": {**SIDE, "Fs": 0.0, "Fc": 0.0}, "negative": SIDE}, None),
    ({"positive": SIDE, "negative": {**SIDE, "vs": 0}}, "negative.vs: 0 must be > 0 (give a number in rad/s > 0)"),
    ({"positive": SIDE, "negative": {**SIDE, "beta": 0}},
     "negative.beta: 0 must be > 0 (give a number in - > 0 and <= 10)"),
    ({"positive": SIDE, "negative": SIDE, "offset": "x"}, "offset: 'x' is text, not a number (give a number in N m)"),
    ({"positive": SIDE, "negative": SIDE, "J": 0}, "J: 0 must be > 0 (give a number in kg m^2 > 0)"),
    ({"positive": {"Fs": 0.5, "Fc": 0.4}, "negative": SIDE}, "positive lacks vs (needs Fs, Fc, vs; beta and B optional)"),
    ({"positive": {**SIDE, "x": 1, "y": 2}, "negative": SIDE},
     "positive: unknown key 'x' (the keys of a side are Fs, Fc, vs, beta, B)"),
    ({"positive": [1], "negative": SIDE},
     'positive: [1] is not an object; give {"Fs": ..., "Fc": ..., "vs": ...} (beta and B optional)'),
    ({"positive": SIDE, "negative": {**SIDE, "Fs": 0.3}},
     "friction parameters negative.Fs=0.3 < Fc=0.4: static friction must be >= Coulomb friction"),
    ([1, 2], "friction JSON must be an object with 'positive' and 'negative', not [1, 2]"),
    ({"positive": SIDE}, "friction JSON lacks 'negative' (needs positive, negative and optional offset)"),
])
def test_each_bad_friction_document_names_its_key(doc, message):
    if message is None:
        Friction.from_dict(doc)
        return
    with pytest.raises(InputError) as exc:
        Friction.from_dict(doc)
    assert str(exc.value) == message


def test_a_document_keeps_its_extra_keys_its_offset_and_its_inertia():
    doc = {"positive": {**SIDE, "beta": 2.0, "B": 0.01}, "negative": SIDE, "offset": 0.05, "J": 0.5, "note": "lab"}
    f = Friction.from_dict(doc)
    assert f.offset == 0.05 and f.meta == {"J": 0.5, "note": "lab"}
    assert f.positive.to_dict() == {"Fs": 0.5, "Fc": 0.4, "vs": 0.1, "beta": 2.0, "B": 0.01}
    assert f.negative.to_dict() == {"Fs": 0.5, "Fc": 0.4, "vs": 0.1, "beta": 1.0, "B": 0.0}
    assert Friction.from_dict({"positive": SIDE, "negative": SIDE}).offset == 0.0
    out = f.to_dict()
    assert out["units"] == {"Fs": "N m", "Fc": "N m", "vs": "rad/s", "beta": "-", "B": "N m s/rad", "offset": "N m"}
    assert out["note"] == "lab" and out["offset"] == 0.05
    assert Friction.from_dict({**doc, "units": {"Fs": "kN m"}}).to_dict()["units"] == {"Fs": "kN m"}


def test_models_from_dicts_of_sides_and_their_errors():
    f = Friction(dict(SIDE), dict(SIDE, Fs=0.6))
    assert isinstance(f.positive, StribeckSide) and f.negative.Fs == 0.6
    with pytest.raises(InputError, match=r"^negative\.vs: 0 must be > 0"):
        Friction(dict(SIDE), dict(SIDE, vs=0))
    with pytest.raises(InputError, match=r"^positive\.Fc: -1 must be >= 0"):
        Friction(dict(SIDE, Fc=-1), dict(SIDE))
    with pytest.raises(InputError, match=r"^friction parameter offset=nan"):
        Friction(dict(SIDE), dict(SIDE), float("nan"))


def test_json_text_files_and_their_errors(tmp_path):
    f = _model(0.1)
    text = f.to_json()
    assert text.startswith('{\n  "positive": {\n    "Fs": 0.6')  # two-space indentation
    assert Friction.from_json("  \n" + text) == f  # leading blanks: still a JSON text, not a path
    path = tmp_path / "f.json"
    f.to_json(path)
    assert Friction.from_json(path) == f and Friction.from_json(str(path)) == f
    with pytest.raises(InputError) as exc:
        Friction.from_json(tmp_path / "none.json")
    assert str(exc.value) == (f"{tmp_path / 'none.json'}: friction file not found "
                              "(give a JSON file or a preset: table1, table1-symmetric)")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"positive": SIDE, "negative": {**SIDE, "vs": -1}}))
    with pytest.raises(InputError) as exc:
        Friction.from_json(bad)
    assert str(exc.value) == f"{bad}: negative.vs: -1 must be > 0 (give a number in rad/s > 0)"
    with pytest.raises(InputError) as exc:
        Friction.from_json("{bad")
    assert str(exc.value) == "friction JSON is not valid (Expecting property name enclosed in double quotes)"


def test_the_smooth_law_blends_the_viscous_terms_of_the_two_sides():
    """Near rest the NLP's viscous coefficient is ``(1 + tanh)/2 B+ + (1 - tanh)/2 B-``."""
    f = _model()
    eps = 0.01
    s = math.tanh(1.0)
    viscous = ((1 + s) / 2 * 0.05 + (1 - s) / 2 * 0.02) * eps
    assert f.smooth(eps, eps) - f.coulomb_stribeck(eps, eps) == pytest.approx(viscous, rel=1e-12)


def test_table1_preset_has_no_offset_and_names_its_source():
    f = Friction.preset("table1")
    assert f.offset == 0.0 and f.positive.beta == 1.0 and f.negative.beta == 1.0
    assert f.meta == {"source": "Table 1 of the one-link-robot study (Mallon et al. 2006 set-up)", "J": 0.026}


def test_an_offset_is_stored_as_a_number_or_a_batch_array():
    assert isinstance(Friction.symmetric(0.5, 0.4, 0.1, offset=1).offset, float)
    batch = Friction.symmetric(0.5, 0.4, 0.1, offset=[0.1, 0.2]).offset
    assert isinstance(batch, np.ndarray) and batch.tolist() == [0.1, 0.2]


def test_messages_list_every_missing_key_and_an_empty_stack_is_refused():
    with pytest.raises(InputError) as exc:
        Friction.from_dict({"positive": {"Fs": 0.5}, "negative": SIDE})
    assert str(exc.value) == "positive lacks Fc, vs (needs Fs, Fc, vs; beta and B optional)"
    with pytest.raises(InputError) as exc:
        Friction.stack([])
    assert str(exc.value) == "cannot stack an empty list of friction models"
