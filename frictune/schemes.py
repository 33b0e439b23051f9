"""The plant and the two friction-compensating control schemes, each written once.

Every equation here works on floats, numpy arrays (a batch of scenarios, one entry each)
and CasADi symbols (an NLP), so the exact simulators, the batch simulator and the tuning
NLP all use the same closed loop. The friction sign is either exact (``eps=None``:
``sgn``, 0 at rest) or smooth (``eps`` > 0: ``tanh(v/eps)``).

Plant (docs/design.md, "Plant and friction"; both schemes and their derivations follow there)::

    J q'' = tau - F_f(q') - offset

Indri, PD + disturbance observer (measured q and v)::

    u    = -Kp (q - qr) - Kv v - dhat,   dhat = xi + mu v
    xi'  = -mu xi - mu^2 v - mu u
    tau  = Jhat u

Mallon et al., PD + reduced-order velocity observer + friction compensation (only q)::

    vhat = z + L q
    uc   = n1 (qr - q) - n2 vhat
    ufc  = r g(vhat) sgn(vhat)
    tau  = uc + ufc
    z'   = -(bhat/Jhat + L)(z + L q) + uc/Jhat
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, NamedTuple

import numpy as np

from .errors import InputError
from .friction import TABLE1_B_OBSERVER, TABLE1_J, Friction, check_number

__all__ = ["Plant", "Indri", "Mallon", "Scheme", "make_scheme", "parse_gains", "SCHEMES", "DEFAULT_GAINS", "table1_plant", "load_gains"]


def _positive(name: str, value: Any, allow_zero: bool = False) -> Any:
    return check_number(name, value, positive=not allow_zero, nonnegative=allow_zero)


def axis_acceleration(tau, friction_torque, offset, J):
    """``q'' = (tau - F_f - offset) / J`` (any numeric or symbolic type; compiled as it
    stands by :mod:`frictune.engine`)."""
    return (tau - friction_torque - offset) / J


class Compensation(NamedTuple):
    """A scheme's one non-affine torque term ``scale * g_d(|w|) * s(w)``, described for the
    compiled simulator (:meth:`Scheme.compensation`); ``w`` is the scheme's
    :meth:`~Scheme.switching_signal` and ``g_d`` the Stribeck curve of ``friction`` on the
    side of ``sgn(w)``.

    ``standstill`` = 0: ``s = sgn(w)``, a switch located as an event; > 0:
    ``s = clip(w / standstill, -1, 1)``, continuous.
    """

    affine: "Scheme"  #: the same scheme without the term (torque affine in q, v and c)
    friction: Friction
    scale: float
    standstill: float


@dataclass(frozen=True)
class Plant:
    """One-degree-of-freedom servo axis ``J q'' = tau - F_f(q') - offset``.

    Parameters
    ----------
    J : float
        Inertia [kg m^2/rad] (or mass [kg] for a linear axis); may be an array (batch).
    friction : Friction
        Friction model (its ``offset`` is the constant load torque).
    """

    J: Any
    friction: Friction

    def __post_init__(self) -> None:
        object.__setattr__(self, "J", _positive("inertia J", self.J))

    def acceleration(self, v, tau, eps=None, sign=None):
        """``q''`` while sliding (``eps=None``: exact, numeric; ``sign`` holds the branch)
        or with smoothed friction (``eps`` > 0; symbolic OK)."""
        f = self.friction
        F = f.sliding(v, sign) if eps is None else f.smooth(v, eps)
        return axis_acceleration(tau, F, f.offset, self.J)


class Scheme:
    """Common interface of a control scheme (see :class:`Indri`, :class:`Mallon`).

    A scheme has ``n_ctrl`` controller states ``c`` (a tuple). ``torque`` and
    ``controller_rhs`` are the closed-loop equations; both are affine in ``v`` and in
    ``c``, which the batch simulator relies on.
    """

    name: ClassVar[str]
    gain_names: ClassVar[tuple[str, ...]]
    n_ctrl: ClassVar[int] = 1
    #: whether the torque switches on the sign of a controller signal (an event)
    switches: ClassVar[bool] = False

    def gains(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.gain_names}

    def with_gains(self, **gains: Any) -> "Scheme":
        return replace(self, **gains)

    def for_plant(self, plant: Plant) -> "Scheme":  # pragma: no cover - interface
        raise NotImplementedError

    def initial_state(self, q0, v0, qr):  # pragma: no cover - interface
        raise NotImplementedError

    def torque(self, q, v, c, qr, eps=None, switch=None):  # pragma: no cover - interface
        """Applied torque; ``switch`` holds the sign of :meth:`switching_signal`."""
        raise NotImplementedError

    def controller_rhs(self, q, v, c, qr, eps=None):  # pragma: no cover - interface
        raise NotImplementedError

    def switching_signal(self, q, c):
        """Signal whose sign the control law switches on (None when it does not switch)."""
        return None

    def compensation(self) -> "Compensation | None":
        """The torque's non-affine term (None: torque and controller are affine in q, v, c)."""
        return None

    def to_dict(self) -> dict[str, Any]:
        d = {"scheme": self.name, "gains": {k: float(v) for k, v in self.gains().items()}}
        d.update({k: (None if v is None else float(v)) for k, v in self._model_params().items()})
        return d

    def _model_params(self) -> dict[str, Any]:
        return {}

    def __str__(self) -> str:
        g = ", ".join(f"{k}={float(v):.5g}" for k, v in self.gains().items())
        m = ", ".join(f"{k}={float(v):.5g}" for k, v in self._model_params().items() if v is not None)
        return f"{self.name}({g}{'; ' + m if m else ''})"


@dataclass(frozen=True)
class Indri(Scheme):
    """Indri's PD + disturbance observer (gains ``Kp`` [1/s^2], ``Kv`` [1/s], ``mu`` [1/s]).

    ``Jhat`` is the controller's inertia (``tau = Jhat u``); ``None`` means the plant's
    inertia is known exactly. The observer gives ``dhat' = mu (q'' - u - dhat)``, so it
    also absorbs an inertia mismatch; while stuck it integrates ``mu Kp e``.
    """

    Kp: Any
    Kv: Any
    mu: Any
    Jhat: Any = None

    name: ClassVar[str] = "indri"
    gain_names: ClassVar[tuple[str, ...]] = ("Kp", "Kv", "mu")

    def __post_init__(self) -> None:
        for k in self.gain_names:
            object.__setattr__(self, k, _positive(f"gain {k}", getattr(self, k)))
        object.__setattr__(self, "Jhat", _positive("Jhat", self.Jhat))

    def _model_params(self) -> dict[str, Any]:
        return {"Jhat": self.Jhat}

    def for_plant(self, plant: Plant) -> "Indri":
        return self if self.Jhat is not None else replace(self, Jhat=plant.J)

    def initial_state(self, q0, v0, qr):
        # dhat(0) = 0: the observer starts with no disturbance estimate
        return (-self.mu * v0,)

    def _u(self, q, v, c, qr):
        dhat = c[0] + self.mu * v
        return -self.Kp * (q - qr) - self.Kv * v - dhat

    def torque(self, q, v, c, qr, eps=None, switch=None):
        return self.Jhat * self._u(q, v, c, qr)

    def controller_rhs(self, q, v, c, qr, eps=None):
        u = self._u(q, v, c, qr)
        return (-self.mu * c[0] - self.mu**2 * v - self.mu * u,)

    def frozen_polynomial(self, J: float, d: float = 0.0) -> np.ndarray:
        """Coefficients of the frozen-coefficient characteristic polynomial (derived).

        ``s^3 + [rho (Kv + mu) + d] s^2 + rho (Kp + mu Kv) s + rho mu Kp`` with
        ``rho = Jhat/J`` and ``d = F_f'(v)/J`` (<= 0 on a Stribeck branch).
        """
        rho = float(self.Jhat if self.Jhat is not None else J) / J
        Kp, Kv, mu = float(self.Kp), float(self.Kv), float(self.mu)
        return np.array([1.0, rho * (Kv + mu) + d, rho * (Kp + mu * Kv), rho * mu * Kp])

    def frozen_stable(self, J: float, d: float = 0.0) -> bool:
        """Routh-Hurwitz for the frozen cubic: all coefficients > 0 and a2 a1 > a0."""
        _, a2, a1, a0 = self.frozen_polynomial(J, d)
        return bool(a2 > 0 and a1 > 0 and a0 > 0 and a2 * a1 > a0)


@dataclass(frozen=True)
class Mallon(Scheme):
    """Mallon et al.'s PD + reduced-order velocity observer + friction compensation.

    Parameters
    ----------
    n1 : float
        Proportional gain [N m/rad].
    n2 : float
        Derivative gain on the estimated velocity [N m s/rad].
    L : float
        Observer gain [1/s].
    r : float
        Compensation scale: 1 exact, < 1 under-, > 1 over-compensation.
    Jhat, bhat : float or None
        The observer's model inertia and viscous coefficient (``None``: the plant's J and
        the seed's ``b = 0.0809``).
    model_friction : Friction or None
        Friction model used in the compensation ``g(vhat)`` (``None``: the plant's).
    """

    n1: Any
    n2: Any
    L: Any
    r: Any = 1.0
    Jhat: Any = None
    bhat: Any = None
    model_friction: Friction | None = field(default=None, repr=False)

    name: ClassVar[str] = "mallon"
    gain_names: ClassVar[tuple[str, ...]] = ("n1", "n2", "L")
    switches: ClassVar[bool] = True

    def __post_init__(self) -> None:
        for k in self.gain_names:
            object.__setattr__(self, k, _positive(f"gain {k}", getattr(self, k)))
        object.__setattr__(self, "r", _positive("compensation scale r", self.r, allow_zero=True))
        object.__setattr__(self, "Jhat", _positive("Jhat", self.Jhat))
        object.__setattr__(self, "bhat", _positive("bhat", self.bhat, allow_zero=True))

    def _model_params(self) -> dict[str, Any]:
        return {"r": self.r, "Jhat": self.Jhat, "bhat": self.bhat}

    def for_plant(self, plant: Plant) -> "Mallon":
        return replace(
            self,
            Jhat=plant.J if self.Jhat is None else self.Jhat,
            bhat=TABLE1_B_OBSERVER if self.bhat is None else self.bhat,
            model_friction=plant.friction if self.model_friction is None else self.model_friction,
        )

    def initial_state(self, q0, v0, qr):
        # vhat(0) = 0: the observer starts from rest, z = vhat - L q
        return (-self.L * q0,)

    def vhat(self, q, c):
        return c[0] + self.L * q

    def _uc(self, q, c, qr):
        return self.n1 * (qr - q) - self.n2 * self.vhat(q, c)

    def torque(self, q, v, c, qr, eps=None, switch=None):
        vh = self.vhat(q, c)
        return self._uc(q, c, qr) + self.r * self.model_friction.coulomb_stribeck(vh, eps, switch)

    def controller_rhs(self, q, v, c, qr, eps=None):
        a = self.bhat / self.Jhat + self.L
        return (-a * (c[0] + self.L * q) + self._uc(q, c, qr) / self.Jhat,)

    def switching_signal(self, q, c):
        return self.vhat(q, c)

    def compensation(self) -> Compensation:
        """``r g(|vhat|) s(vhat)`` of the model friction (call on :meth:`for_plant`'s result)."""
        return Compensation(replace(self, r=0.0), self.model_friction, float(self.r),
                            float(getattr(self, "standstill", 0.0)))

    def observer_gain_rule(self, friction: Friction | None = None, J: float | None = None) -> float:
        """Smallest ``L`` [1/s] with ``J L + b > max |g'|`` (derived stuck analysis, r = 1).

        Below it a stuck state with ``q != qr`` exists (docs/design.md, Mallon's stuck analysis).
        """
        f = friction if friction is not None else self.model_friction
        if f is None:
            raise InputError("observer_gain_rule needs a friction model")
        J = float(J if J is not None else self.Jhat)
        b = float(self.bhat if self.bhat is not None else TABLE1_B_OBSERVER)
        slope = f.max_slope()
        return max(0.0, (slope - b) / J) if math.isfinite(slope) else math.inf


SCHEMES: dict[str, type[Scheme]] = {"indri": Indri, "mallon": Mallon}

#: Gains used when the user gives none: the seed's for Mallon, a hand design for Indri
#: (PD poles at 30 rad/s critically damped, observer at 50 rad/s).
DEFAULT_GAINS = {
    "mallon": {"n1": 0.4, "n2": 0.02, "L": 80.0},
    "indri": {"Kp": 900.0, "Kv": 60.0, "mu": 50.0},
}


def parse_gains(text: str | None, scheme: str) -> dict[str, float]:
    """``"Kp=900,Kv=60,mu=50"`` -> dict; missing gains keep the defaults of the scheme."""
    if scheme not in SCHEMES:
        raise InputError(f"unknown scheme '{scheme}': use one of {', '.join(SCHEMES)}")
    names = SCHEMES[scheme].gain_names
    gains = dict(DEFAULT_GAINS[scheme])
    if not text:
        return gains
    for item in text.split(","):
        if not item.strip():
            continue
        if "=" not in item:
            raise InputError(f"--gains item '{item}' is not KEY=VALUE (e.g. {names[0]}=1.0)")
        k, val = (s.strip() for s in item.split("=", 1))
        if k not in names:
            raise InputError(f"--gains: '{k}' is not a gain of the {scheme} scheme (use {', '.join(names)})")
        try:
            gains[k] = float(val)
        except ValueError:
            raise InputError(f"--gains: {k}={val!r} is not a number") from None
    return gains


def make_scheme(name: str, gains: dict[str, float], **model: Any) -> Scheme:
    """Build a scheme by name from gains and model parameters (``Jhat``, ``bhat``, ``r``)."""
    if name not in SCHEMES:
        raise InputError(f"unknown scheme '{name}': use one of {', '.join(SCHEMES)}")
    cls = SCHEMES[name]
    allowed = {"indri": ("Jhat",), "mallon": ("Jhat", "bhat", "r", "model_friction")}[name]
    kwargs = {k: v for k, v in model.items() if k in allowed and v is not None}
    return cls(**gains, **kwargs)


def table1_plant(J: float = TABLE1_J) -> Plant:
    """The seed's one-link robot: Table 1 friction, ``J = 0.026``."""
    return Plant(J, Friction.preset("table1"))


def load_gains(spec: "str | dict") -> tuple[Scheme, dict]:
    """Read a GAINS.json (from ``frictune tune``) or an equivalent dict.

    The file holds ``scheme``, ``gains`` and optionally the model parameters ``Jhat``,
    ``bhat``, ``r`` and anything else (``verification``, ``task``, ``friction``), which is
    returned as the second element.

    Returns
    -------
    (Scheme, dict)
        The scheme with its gains, and the whole document.
    """
    from .outputs import read_json

    if isinstance(spec, dict):
        doc = spec
    else:
        doc = read_json(spec, "gains file", f"write one with 'frictune tune --out {spec}'")
    name = str(spec) if not isinstance(spec, dict) else "gains"
    if not isinstance(doc, dict) or "scheme" not in doc or "gains" not in doc:
        raise InputError(f"{name}: a gains file needs 'scheme' and 'gains' (as written by 'frictune tune')")
    scheme = doc["scheme"]
    if scheme not in SCHEMES:
        raise InputError(f"{name}: unknown scheme '{scheme}' (use one of {', '.join(SCHEMES)})")
    gains = doc["gains"]
    missing = [k for k in SCHEMES[scheme].gain_names if k not in gains]
    if missing:
        raise InputError(f"{name}: gains lack {', '.join(missing)} for the {scheme} scheme")
    model = {k: doc.get(k) for k in ("Jhat", "bhat", "r")}
    try:
        sch = make_scheme(scheme, {k: float(gains[k]) for k in SCHEMES[scheme].gain_names}, **model)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: {exc}") from None
    return sch, doc


@dataclass(frozen=True)
class HeldTorque(Scheme):
    """A constant applied torque ``tau0`` [N m]: open loop, or one zero-order-hold
    interval of a sampled controller (see :mod:`frictune.sampling`)."""

    tau0: Any
    name: ClassVar[str] = "held-torque"
    gain_names: ClassVar[tuple[str, ...]] = ()

    def for_plant(self, plant: Plant) -> "HeldTorque":
        return self

    def initial_state(self, q0, v0, qr):
        return (0.0 * np.asarray(q0, dtype=float),)

    def torque(self, q, v, c, qr, eps=None, switch=None):
        return self.tau0 + 0.0 * q

    def controller_rhs(self, q, v, c, qr, eps=None):
        return (0.0 * q,)
