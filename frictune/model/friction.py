"""Asymmetric Stribeck + Coulomb + viscous friction: one definition, two evaluations.

Per direction d in {+, -} (docs/design.md, "Plant and friction")::

    g_d(s)  = Fc_d + (Fs_d - Fc_d) * exp(-(s / vs_d) ** beta_d)      s = |v| >= 0
    F_f(v)  = +g_+(v) + B_+ v                 v > 0
            = -g_-(-v) + B_- v                v < 0
    F_f(0) in [-Fs_-, +Fs_+]                  (set-valued: sticks while the load is inside)

The plant is ``J q'' = tau - F_f(q') - offset``: the optional ``offset`` is a constant
load torque (gravity, cable) that acts in sliding and in sticking alike.

:func:`stribeck_curve` is the single place where ``g`` is written. It works on floats,
numpy arrays and CasADi symbols, so the exact (set-valued) simulators, the smooth NLP
model and the identification fits all evaluate the same expression.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..validate import describe, number, real

__all__ = [
    "StribeckSide",
    "Friction",
    "stribeck_curve",
    "smooth_sign",
    "smooth_abs",
    "PRESETS",
    "TABLE1_J",
    "load_friction",
]

#: Inertia of the seed's one-link robot [kg m^2/rad] (Table 1).
TABLE1_J = 0.026
#: Viscous coefficient the seed's simulation uses in the observer model [N m s/rad].
TABLE1_B_OBSERVER = 0.0809

SIDE_KEYS = ("Fs", "Fc", "vs", "beta", "B")
UNITS = {"Fs": "N m", "Fc": "N m", "vs": "rad/s", "beta": "-", "B": "N m s/rad", "offset": "N m"}


#: CasADi's symbol types, once casadi is imported (no value can be a symbol before that,
#: so a command that never builds an NLP does not pay casadi's import)
_SYMBOLS: tuple = ()


def _is_symbolic(*xs: Any) -> bool:
    global _SYMBOLS
    if not _SYMBOLS:
        ca = sys.modules.get("casadi")
        if ca is None:
            return False
        _SYMBOLS = (ca.SX, ca.MX)
    for x in xs:  # a plain loop: this sits in the batch simulator's inner loop
        if isinstance(x, _SYMBOLS):
            return True
    return False


def _ops(*xs: Any):
    """The math module that fits the arguments: casadi for symbols, numpy otherwise."""
    return sys.modules["casadi"] if _is_symbolic(*xs) else np


def _exp(x, *like):
    """``exp(x)`` by the math module of ``x`` and ``like`` (the compiled engine maps it to
    numpy's, so :func:`stribeck_curve` compiles as it stands)."""
    return _ops(x, *like).exp(x)


def stribeck_curve(speed, Fs, Fc, vs, beta):
    """Stribeck curve ``g(s) = Fc + (Fs - Fc) exp(-(s/vs)^beta)`` for a speed ``s >= 0``.

    Parameters
    ----------
    speed : float, ndarray or casadi.SX/MX
        Speed magnitude ``|v|`` (non-negative).
    Fs, Fc, vs, beta : float, ndarray or casadi.SX/MX
        Static and Coulomb friction, Stribeck velocity and exponent of one direction.

    Returns
    -------
    Same type as the inputs: the friction magnitude.
    """
    return Fc + (Fs - Fc) * _exp(-((speed / vs) ** beta), Fs, Fc)


def sliding_branch(v, sign, Fs, Fc, vs, beta, B):
    """Friction torque of one sliding branch, ``sign g(|v|) + B v``, held on ``sign`` (+-1)
    whatever the sign of ``v`` (numbers; compiled as it stands by :mod:`frictune.simulation.engine`)."""
    return sign * stribeck_curve(abs(v), Fs, Fc, vs, beta) + B * v


def smooth_sign(v, eps):
    """``tanh(v/eps)``: the smooth stand-in for ``sgn(v)`` used in every NLP."""
    return _ops(v, eps).tanh(v / eps)


def smooth_abs(v, eps):
    """``v tanh(v/eps)``: a smooth, non-negative stand-in for ``|v|`` (exact for |v| >> eps)."""
    return v * smooth_sign(v, eps)


def check_number(label: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> Any:
    """Validate a number (or array of numbers): finite, and > 0 or >= 0 if asked.

    Symbols and ``None`` pass unchanged (an NLP's bounds handle them). ``label`` names
    the quantity in the one-line error, e.g. ``"gain Kp"``.
    """
    if value is None or _is_symbolic(value):
        return value
    return number(label, value, positive=positive, nonnegative=nonnegative)


def _check_number(name: str, value: Any, *, positive: bool = False, where: str = "") -> Any:
    return check_number(f"friction parameter {where}{name}", value, positive=positive)


@dataclass(frozen=True)
class StribeckSide:
    """Friction parameters of one direction of motion.

    Parameters
    ----------
    Fs : float
        Static (breakaway) friction [N m], ``Fs >= Fc``.
    Fc : float
        Coulomb friction [N m], ``Fc >= 0``.
    vs : float
        Stribeck velocity [rad/s], ``> 0``.
    beta : float
        Stribeck exponent [-], ``> 0`` (1: exponential, 2: Gaussian as in LuGre).
    B : float
        Viscous coefficient [N m s/rad], ``>= 0``.

    Fields may also be numpy arrays (a batch of scenarios) or CasADi symbols (an NLP);
    numeric fields are validated, symbolic ones are left to the NLP's bounds.
    """

    Fs: Any
    Fc: Any
    vs: Any
    beta: Any = 1.0
    B: Any = 0.0

    def __post_init__(self) -> None:
        where = getattr(self, "_where", "")
        for name in SIDE_KEYS:
            positive = name in ("vs", "beta")
            object.__setattr__(self, name, _check_number(name, getattr(self, name), positive=positive, where=where))
        if not _is_symbolic(self.Fs, self.Fc, self.B):
            if np.any(np.asarray(self.Fc) < 0):
                raise InputError(f"friction parameter {where}Fc={self.Fc} must be >= 0")
            if np.any(np.asarray(self.B) < 0):
                raise InputError(f"friction parameter {where}B={self.B} must be >= 0")
            if np.any(np.asarray(self.Fs) < np.asarray(self.Fc)):
                raise InputError(
                    f"friction parameters {where}Fs={self.Fs} < Fc={self.Fc}: static friction must be >= Coulomb friction"
                )

    def curve(self, speed):
        """Stribeck curve ``g(|v|)`` of this side, without the viscous term."""
        return stribeck_curve(speed, self.Fs, self.Fc, self.vs, self.beta)

    def max_slope(self) -> float:
        """``max_s |g'(s)|`` over ``s >= 0`` [N m s/rad]; ``inf`` for ``beta < 1``.

        For ``beta = 1`` it is ``(Fs - Fc)/vs`` at ``s = 0``; for ``beta > 1`` the maximum
        is at ``(s/vs)^beta = (beta - 1)/beta``.
        """
        dF = float(self.Fs) - float(self.Fc)
        b = float(self.beta)
        if dF == 0.0:
            return 0.0
        if b < 1.0:
            return math.inf
        if b == 1.0:
            return dF / float(self.vs)
        x = (b - 1.0) / b
        return dF * b / float(self.vs) * x ** ((b - 1.0) / b) * math.exp(-x)

    def to_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in SIDE_KEYS}


def _side(d: Any, where: str) -> StribeckSide:
    if isinstance(d, StribeckSide):
        return d
    if not isinstance(d, dict):
        raise InputError(f"{where}: {describe(d)} is not an object; give {{\"Fs\": ..., \"Fc\": ..., \"vs\": ...}} "
                         "(beta and B optional)")
    missing = [k for k in ("Fs", "Fc", "vs") if k not in d]
    if missing:
        raise InputError(f"{where} lacks {', '.join(missing)} (needs Fs, Fc, vs; beta and B optional)")
    unknown = [k for k in d if k not in SIDE_KEYS]
    if unknown:
        raise InputError(f"{where}: unknown key '{unknown[0]}' (the keys of a side are {', '.join(SIDE_KEYS)})")
    obj = StribeckSide.__new__(StribeckSide)
    object.__setattr__(obj, "_where", f"{where}.")
    for k in SIDE_KEYS:
        # strict: a JSON true, "0.5" or [0.5] is refused here, not coerced by numpy later;
        # beta <= 10: beyond it the curve is a step and (s/vs)^beta overflows
        val = real(d.get(k, 1.0 if k == "beta" else 0.0), f"{where}.{k}", positive=k in ("vs", "beta"),
                   nonnegative=k in ("Fs", "Fc", "B"), hi=10.0 if k == "beta" else None, unit=UNITS[k])
        object.__setattr__(obj, k, val)
    obj.__post_init__()
    return obj


@dataclass(frozen=True)
class Friction:
    """Asymmetric Stribeck friction model of a servo axis (docs/design.md, "Plant and friction").

    Parameters
    ----------
    positive, negative : StribeckSide
        Parameters for ``q' > 0`` and ``q' < 0``; magnitudes, all positive.
    offset : float
        Constant load torque [N m] acting like ``J q'' = tau - F_f(q') - offset``.
    meta : dict
        Anything else kept with the model (units, standard errors, source); it is written
        back to JSON unchanged.

    Examples
    --------
    >>> f = Friction.preset("table1")
    >>> round(float(f.sliding(0.1)), 4)
    0.4407
    """

    positive: StribeckSide
    negative: StribeckSide
    offset: Any = 0.0
    meta: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "positive", _side(self.positive, "positive"))
        object.__setattr__(self, "negative", _side(self.negative, "negative"))
        object.__setattr__(self, "offset", _check_number("offset", self.offset))

    # ----------------------------------------------------------------- constructors
    @classmethod
    def symmetric(cls, Fs, Fc, vs, beta=1.0, B=0.0, offset=0.0, **meta) -> "Friction":
        """The same parameters in both directions."""
        side = StribeckSide(Fs, Fc, vs, beta, B)
        return cls(side, side, offset, dict(meta))

    @classmethod
    def from_lugre(cls, a0: float, a1: float, v0: float, sigma2: float = 0.0, offset: float = 0.0) -> "Friction":
        """Indri's static LuGre friction ``[a0 + a1 exp(-(v/v0)^2)] sgn(v) + sigma2 v``.

        That is the symmetric case ``beta = 2``, ``Fc = a0``, ``Fs = a0 + a1``, ``vs = v0``,
        ``B = sigma2``.
        """
        return cls.symmetric(a0 + a1, a0, v0, 2.0, sigma2, offset, source="LuGre static map")

    @classmethod
    def preset(cls, name: str) -> "Friction":
        """A named model: ``table1`` (asymmetric, seed's Table 1) or ``table1-symmetric``."""
        try:
            return PRESETS[name]()
        except KeyError:
            raise InputError(
                f"unknown friction preset '{name}': use a JSON file or one of {', '.join(PRESETS)}"
            ) from None

    @classmethod
    def stack(cls, models: "list[Friction]") -> "Friction":
        """One model whose fields are arrays, one entry per model (for batch simulation)."""
        if not models:
            raise InputError("cannot stack an empty list of friction models")

        def col(side: str, k: str) -> np.ndarray:
            return np.array([float(getattr(getattr(m, side), k)) for m in models])

        pos = StribeckSide(*(col("positive", k) for k in SIDE_KEYS))
        neg = StribeckSide(*(col("negative", k) for k in SIDE_KEYS))
        return cls(pos, neg, np.array([float(m.offset) for m in models]))

    def scaled(self, **factors: float) -> "Friction":
        """A copy with parameters multiplied in both directions, e.g. ``scaled(Fs=1.1, Fc=1.1)``."""
        sides = {}
        for name in ("positive", "negative"):
            s = getattr(self, name)
            sides[name] = replace(s, **{k: getattr(s, k) * f for k, f in factors.items() if k in SIDE_KEYS})
        return Friction(sides["positive"], sides["negative"], self.offset * factors.get("offset", 1.0), dict(self.meta))

    # ----------------------------------------------------------------- evaluations
    @property
    def is_symmetric(self) -> bool:
        return self.positive.to_dict() == self.negative.to_dict()

    @property
    def stick_band(self) -> tuple[Any, Any]:
        """``(-Fs_-, +Fs_+)``: the friction torques available at rest."""
        return -self.negative.Fs, self.positive.Fs

    def _sign_and_speed(self, v, eps, sign=None):
        """Exact (``eps=None``: sgn, |v|) or smooth (tanh, v tanh) sign and speed of ``v``.

        ``sign`` (+1/-1) holds the branch, for an event-driven simulator that must not
        see the switch before it has located it.
        """
        if sign is not None:
            v = np.asarray(v, dtype=float)
            return np.asarray(sign, dtype=float), np.abs(v)
        if eps is None:
            if _is_symbolic(v):  # the exact law on symbols (the C export generates it)
                return _ops(v).sign(v), _ops(v).fabs(v)
            v = np.asarray(v, dtype=float)
            return np.sign(v), np.abs(v)
        # the tiny floor keeps d/dbeta of (s/vs)^beta finite at v == 0
        return smooth_sign(v, eps), smooth_abs(v, eps) + 1e-12

    def coulomb_stribeck(self, v, eps=None, sign=None):
        """``g_d(|v|) sgn(v)`` by side, without the viscous term (Mallon's compensation).

        With ``eps=None`` it is exact: ``+g_+``, ``0`` at rest, ``-g_-``. With a smoothing
        width ``eps`` the sign is ``tanh(v/eps)`` and the two sides are blended by
        ``(1 +- tanh)/2``, which is the exact value again for ``|v| >> eps``. ``sign``
        forces the branch (see :meth:`sliding`).
        """
        s, a = self._sign_and_speed(v, eps, sign)
        wp, wn = (1 + s) / 2, (1 - s) / 2
        return s * (wp * self.positive.curve(a) + wn * self.negative.curve(a))

    def _viscous(self, v, eps=None, sign=None):
        s, _ = self._sign_and_speed(v, eps, sign)
        return ((1 + s) / 2 * self.positive.B + (1 - s) / 2 * self.negative.B) * v

    def sliding(self, v, sign=None):
        """Exact friction torque for ``v != 0`` (numeric; 0 at ``v == 0``).

        The value at rest is set-valued; the simulators handle ``v == 0`` themselves.
        ``sign`` (+1/-1) evaluates one sliding branch whatever the sign of ``v``.
        """
        if sign is not None and isinstance(v, float) and not isinstance(sign, np.ndarray):
            # one scalar branch (the event-driven simulators' right-hand side): one side only
            s = self.positive if sign > 0 else self.negative
            return float(sliding_branch(v, float(sign), s.Fs, s.Fc, s.vs, s.beta, s.B))
        return self.coulomb_stribeck(v, sign=sign) + self._viscous(v, sign=sign)

    def smooth(self, v, eps):
        """Smooth friction torque for NLPs: ``sgn -> tanh(v/eps)``, ``|v| -> v tanh(v/eps)``.

        Works on floats, numpy arrays and CasADi symbols; tends to :meth:`sliding` for
        ``|v| >> eps``. The offset is not included (it is a separate load torque).
        """
        return self.coulomb_stribeck(v, eps) + self._viscous(v, eps)

    def max_slope(self) -> float:
        """Largest ``|g'|`` over both sides [N m s/rad] (for Mallon's observer-gain rule)."""
        return max(self.positive.max_slope(), self.negative.max_slope())

    # ----------------------------------------------------------------- JSON
    def to_dict(self) -> dict[str, Any]:
        """The friction JSON of the contract; ``meta`` entries are kept beside the keys."""
        out = dict(self.meta)
        out.update(positive=self.positive.to_dict(), negative=self.negative.to_dict(), offset=float(self.offset))
        out.setdefault("units", UNITS)
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Friction":
        """A model from its JSON document; every number is checked strictly (a one-line
        :class:`InputError` naming the key path, e.g. ``positive.Fs``)."""
        if not isinstance(d, dict):
            raise InputError(f"friction JSON must be an object with 'positive' and 'negative', not {describe(d)}")
        for key in ("positive", "negative"):
            if key not in d:
                raise InputError(f"friction JSON lacks '{key}' (needs positive, negative and optional offset)")
        meta = {k: v for k, v in d.items() if k not in ("positive", "negative", "offset")}
        if meta.get("J") is not None:  # the inertia fitted with it: read by simulate and identify --init
            meta["J"] = real(meta["J"], "J", positive=True, unit="kg m^2")
        offset = real(d.get("offset", 0.0), "offset", unit="N m")
        return cls(_side(d["positive"], "positive"), _side(d["negative"], "negative"), offset, meta)

    def to_json(self, path: str | Path | None = None, indent: int = 2) -> str:
        """Serialise to a JSON string; also write it to ``path`` when given."""
        text = json.dumps(self.to_dict(), indent=indent)
        if path is not None:
            Path(path).write_text(text + "\n")
        return text

    @classmethod
    def from_json(cls, text_or_path: str | Path) -> "Friction":
        """Read a model from a JSON string or file."""
        p = Path(text_or_path) if not str(text_or_path).lstrip().startswith("{") else None
        if p is not None:
            from ..outputs import read_json

            d = read_json(p, "friction file", f"give a JSON file or a preset: {', '.join(PRESETS)}")
            try:
                return cls.from_dict(d)
            except InputError as exc:
                raise InputError(f"{p}: {exc}") from None
        try:
            return cls.from_dict(json.loads(str(text_or_path)))
        except json.JSONDecodeError as exc:
            raise InputError(f"friction JSON is not valid ({exc.msg})") from None

    def __str__(self) -> str:
        head = f"{'':6}" + "".join(f"{k:>10}" for k in SIDE_KEYS)
        rows = [head]
        for name, s in (("q'>0", self.positive), ("q'<0", self.negative)):
            rows.append(f"{name:6}" + "".join(f"{float(getattr(s, k)):10.4g}" for k in SIDE_KEYS))
        rows.append(f"offset {float(self.offset):.4g} N m")
        return "\n".join(rows)


def _table1() -> Friction:
    return Friction(
        StribeckSide(Fs=0.5738, Fc=0.3919, vs=0.0667, beta=1.0, B=0.0820),
        StribeckSide(Fs=0.5121, Fc=0.3880, vs=0.0815, beta=1.0, B=0.0793),
        0.0,
        {"source": "Table 1 of the one-link-robot study (Mallon et al. 2006 set-up)", "J": TABLE1_J},
    )


def _table1_symmetric() -> Friction:
    return Friction.symmetric(
        0.5431, 0.3939, 0.0758, 1.0, 0.0801,
        source="Table 1, 'mean value' column (symmetric fit)", J=TABLE1_J,
    )


PRESETS = {"table1": _table1, "table1-symmetric": _table1_symmetric}


def load_friction(spec: "str | Path | Friction | dict") -> Friction:
    """A friction model from a preset name, a JSON file path, a dict or a model."""
    if isinstance(spec, Friction):
        return spec
    if isinstance(spec, dict):
        return Friction.from_dict(spec)
    if str(spec) in PRESETS:
        return Friction.preset(str(spec))
    return Friction.from_json(spec)
