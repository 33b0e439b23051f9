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
    ufc  = r g(vhat) sgn(vhat)                          (standstill w = 0)
         = r g(vhat) clip(vhat / w, -1, 1)              (standstill band w > 0)
    tau  = uc + ufc
    z'   = -(bhat/Jhat + L)(z + L q) + uc/Jhat

The drive's current limit (``tau_max``, both schemes): the plant receives
``tau_a = clip(tau, -tau_max, tau_max)`` and each observer is fed what the plant receives,
so nothing winds up: Indri ``xi' = -mu xi - mu^2 v - mu tau_a/Jhat``, Mallon
``z' = ... + (tau_a - ufc)/Jhat``. Both are the unsaturated laws plus the excess
``tau_a - tau`` (0 below the limit), which is how :meth:`Scheme.controller_rhs` takes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, ClassVar, NamedTuple

import numpy as np

from ..errors import InputError
from ..validate import MAX_SET_SIZE, describe, parse_pairs, real, real_text
from .friction import TABLE1_B_OBSERVER, TABLE1_J, Friction, _is_symbolic, _ops, check_number

__all__ = ["Plant", "Indri", "Mallon", "Scheme", "make_scheme", "parse_gains", "SCHEMES", "DEFAULT_GAINS", "table1_plant", "load_gains"]


def _positive(name: str, value: Any, allow_zero: bool = False) -> Any:
    return check_number(name, value, positive=not allow_zero, nonnegative=allow_zero)


def _limit(value: Any) -> Any:
    """The drive's torque limit: a positive number, or ``inf`` (None) for none."""
    if value is None or (isinstance(value, (int, float)) and not isinstance(value, bool) and value == math.inf):
        return math.inf
    return _positive("torque limit tau_max", value)


def saturate(tau, tau_max, width=None):
    """``clip(tau, -tau_max, tau_max)``: the torque the plant receives (numbers, arrays,
    CasADi symbols; ``tau_max = inf``: ``tau`` unchanged).

    ``width`` > 0 gives the smooth stand-in of the NLPs,
    ``(sqrt((tau + T)^2 + w^2) - sqrt((tau - T)^2 + w^2)) / 2``: odd, below ``T`` in
    magnitude, slope ``T / sqrt(T^2 + w^2)`` at 0; its distance from the clip is largest at
    the corners ``tau = +-T`` (about ``w/2``) and tends to 0 with ``w``.
    """
    if not _is_symbolic(tau_max) and np.ndim(tau_max) == 0 and float(tau_max) == math.inf:
        return tau
    if width is not None:
        ops = _ops(tau, tau_max, width)
        w2 = width * width
        return 0.5 * (ops.sqrt((tau + tau_max) ** 2 + w2) - ops.sqrt((tau - tau_max) ** 2 + w2))
    if _is_symbolic(tau, tau_max):
        ops = _ops(tau, tau_max)
        return ops.fmin(ops.fmax(tau, -tau_max), tau_max)
    if np.ndim(tau) == 0 and np.ndim(tau_max) == 0:
        return min(max(tau, -tau_max), tau_max)
    return np.clip(tau, -tau_max, tau_max)


def _no_excess(excess) -> bool:
    """The saturation excess is the number 0 (unsaturated: the law's graph unchanged)."""
    return isinstance(excess, (int, float)) and excess == 0.0


def axis_acceleration(tau, friction_torque, offset, J):
    """``q'' = (tau - F_f - offset) / J`` (any numeric or symbolic type; compiled as it
    stands by :mod:`frictune.simulation.engine`)."""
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


def _number(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        raise InputError(f"--standstill {x!r}: give a band width in rad/s or 'auto'") from None


class Scheme:
    """Common interface of a control scheme (see :class:`Indri`, :class:`Mallon`).

    A scheme has ``n_ctrl`` controller states ``c`` (a tuple). ``torque`` (the command)
    and ``controller_rhs`` are the closed-loop equations; both are affine in ``v`` and in
    ``c``, which the batch simulator relies on. :meth:`applied` is what the plant
    receives (the command clipped at the scheme's ``tau_max``, the drive's current limit);
    ``controller_rhs`` takes the excess ``applied - command`` so the observer is fed the
    applied torque (anti-windup).
    """

    name: ClassVar[str]
    gain_names: ClassVar[tuple[str, ...]]
    n_ctrl: ClassVar[int] = 1
    #: whether the torque switches on the sign of a controller signal (an event)
    switches: ClassVar[bool] = False
    #: the gain that sets the controller state's pole (capped by a sampled drive's pole bound)
    observer_gain: ClassVar[str] = ""
    #: the gain behind hunting (a stick-slip limit cycle around the target) and the factor
    #: on its value that the next design is bounded by (< 1: an upper bound, > 1: a lower one)
    hunting_gain: ClassVar[tuple[str, float]] = ("", 1.0)

    @classmethod
    def gain_bounds(cls, Jhat: float, drive_rate: float) -> dict[str, tuple[float, float]]:
        """Gain bounds a digital drive sampling at ``drive_rate`` Hz can realise."""
        raise NotImplementedError

    @classmethod
    def linear_design(cls, Jhat: float, step: float, tau_max: float, static_friction: float, bhat: float,
                      lower: dict[str, float]) -> dict[str, float]:
        """Starting gains from a friction-free linear design at ``Jhat`` (``lower``: the design
        rules' lower bounds on gains, with their margin)."""
        raise NotImplementedError

    @classmethod
    def reference_gains(cls, Jhat: float, step: float, tau_max: float) -> tuple[dict[str, float], str]:
        """Published or hand gains to compare a tuned design with, and what they are."""
        raise NotImplementedError

    def design_rule_bounds(self) -> dict[str, tuple[float, str]]:
        """Lower bounds on gains from the scheme's design rules, ``{gain: (value, rule)}``
        (the model parameters of this instance decide them; its gains do not)."""
        return {}

    def gains(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.gain_names}

    def with_gains(self, **gains: Any) -> "Scheme":
        return replace(self, **gains)

    def for_plant(self, plant: Plant) -> "Scheme":  # pragma: no cover - interface
        raise NotImplementedError

    def initial_state(self, q0, v0, qr):  # pragma: no cover - interface
        raise NotImplementedError

    def torque(self, q, v, c, qr, eps=None, switch=None):  # pragma: no cover - interface
        """Commanded torque; ``switch`` holds the sign of :meth:`switching_signal`."""
        raise NotImplementedError

    def controller_rhs(self, q, v, c, qr, eps=None, excess=0.0):  # pragma: no cover - interface
        """``c'``; ``excess`` is the applied minus the commanded torque (0 below the limit)."""
        raise NotImplementedError

    def applied(self, tau):
        """The torque the plant receives: the command clipped at ``+-tau_max``
        (:func:`saturate`; the NLP calls its smooth stand-in with the NLP's own limit)."""
        return saturate(tau, getattr(self, "tau_max", math.inf))

    @property
    def saturates(self) -> bool:
        """Whether the scheme clips its torque (a finite ``tau_max``)."""
        tm = getattr(self, "tau_max", math.inf)
        return _is_symbolic(tm) or float(tm) < math.inf

    def switching_signal(self, q, c):
        """Signal whose sign the control law switches on (None when it does not switch)."""
        return None

    def linear_part(self) -> "Scheme":
        """The scheme without its non-linear terms: the friction compensation and the torque
        limit (the linearised loop, the frequency responses and the certificate use it)."""
        return replace(self, tau_max=math.inf) if self.saturates else self

    def with_standstill(self, width, final_error: float = 1e-3, resolution: float = 0.0) -> "Scheme":
        """A standstill band on a switching compensation (see :meth:`Mallon.with_standstill`)."""
        if width is None or (isinstance(width, str) and width.strip().lower() == "auto") or _number(width) == 0.0:
            return self  # nothing switches: no band is needed
        raise InputError(f"--standstill: the {self.name} scheme has no switching friction compensation to blend "
                         f"(the option is for mallon)")

    def compensation(self) -> "Compensation | None":
        """The torque's non-affine term (None: torque and controller are affine in q, v, c)."""
        return None

    def state_signal(self) -> tuple[Any, int]:
        """``(k, i)``: the controller state is ``c = y - k x_i`` for a physical signal ``y``
        (``x = (q, v)``); ``y`` is a well-scaled coordinate for an NLP (``c`` is a difference
        of large numbers)."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        d = {"scheme": self.name, "gains": {k: float(v) for k, v in self.gains().items()}}
        d.update({k: (None if v is None else float(v)) for k, v in self._model_params().items()})
        return d

    def _model_params(self) -> dict[str, Any]:
        return {}

    def _limit_param(self) -> dict[str, Any]:
        """``{"tau_max": ...}`` when the scheme clips (written and printed only then)."""
        return {"tau_max": self.tau_max} if self.saturates else {}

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
    tau_max: Any = math.inf

    name: ClassVar[str] = "indri"
    gain_names: ClassVar[tuple[str, ...]] = ("Kp", "Kv", "mu")
    observer_gain: ClassVar[str] = "mu"
    #: the observer integrates the error at rest (docs/design.md): faster, it hunts
    hunting_gain: ClassVar[tuple[str, float]] = ("mu", 0.7)

    @classmethod
    def gain_bounds(cls, Jhat: float, drive_rate: float) -> dict[str, tuple[float, float]]:
        """The observer pole ``mu`` below ``drive_rate`` rad/s (``|s| T <= 1``), the PD poles
        below a fifth of it: ``sqrt(Kp) <= 0.2 fs``, ``Kv <= 0.4 fs``; lower bounds three
        (Kp: six) decades lower."""
        w = 0.2 * drive_rate
        ub = {"Kp": w**2, "Kv": 2 * w, "mu": drive_rate}
        return {k: (u * (1e-6 if k == "Kp" else 1e-3), u) for k, u in ub.items()}

    @classmethod
    def linear_design(cls, Jhat: float, step: float, tau_max: float, static_friction: float, bhat: float,
                      lower: dict[str, float]) -> dict[str, float]:
        """``Jhat Kp |step| = tau_max/2`` with ``Kp = w^2``, ``Kv = 2 w`` (critically damped)
        and the observer at ``mu = 2 w``."""
        w = math.sqrt(0.5 * tau_max / (Jhat * step))
        return {"Kp": w * w, "Kv": 2 * w, "mu": 2 * w}

    @classmethod
    def reference_gains(cls, Jhat: float, step: float, tau_max: float) -> tuple[dict[str, float], str]:
        """The hand set (critically damped PD at ``w`` = 30 rad/s, observer at ``5 w/3``); when
        its step torque ``Jhat w^2 |step|`` exceeds ``tau_max``, the same rule at the largest
        ``w`` the limit allows, so that the comparison is between admissible designs."""
        g = dict(DEFAULT_GAINS[cls.name])
        w, w_lim = math.sqrt(g["Kp"]), math.sqrt(tau_max / (Jhat * step))
        if w <= w_lim:
            return g, "hand-tuned (Kp=900, Kv=60, mu=50)"
        g = {"Kp": w_lim**2, "Kv": 2 * w_lim, "mu": 5 * w_lim / 3}
        return g, f"hand rule at w={w_lim:.3g} rad/s (Kp=w^2, Kv=2w, mu=5w/3; 900/60/50 exceeds tau_max)"

    def __post_init__(self) -> None:
        for k in self.gain_names:
            object.__setattr__(self, k, _positive(f"gain {k}", getattr(self, k)))
        object.__setattr__(self, "Jhat", _positive("Jhat", self.Jhat))
        object.__setattr__(self, "tau_max", _limit(self.tau_max))

    def _model_params(self) -> dict[str, Any]:
        return {"Jhat": self.Jhat, **self._limit_param()}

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

    def controller_rhs(self, q, v, c, qr, eps=None, excess=0.0):
        u = self._u(q, v, c, qr)
        if not _no_excess(excess):
            u = u + excess / self.Jhat  # the applied torque / Jhat
        return (-self.mu * c[0] - self.mu**2 * v - self.mu * u,)

    def state_signal(self) -> tuple[Any, int]:
        """``xi = dhat - mu v``: the disturbance estimate ``dhat`` is the physical signal."""
        return self.mu, 1

    def frozen_polynomial(self, J: float, d: float = 0.0) -> np.ndarray:
        """Coefficients of the frozen-coefficient characteristic polynomial (derived).

        ``s^3 + [rho (Kv + mu) + d] s^2 + rho (Kp + mu Kv) s + rho mu Kp`` with
        ``rho = Jhat/J`` and ``d = F_f'(v)/J`` (<= 0 on a Stribeck branch).
        """
        rho = (self.Jhat if self.Jhat is not None else J) / J
        Kp, Kv, mu = self.Kp, self.Kv, self.mu
        coeffs = [1.0, rho * (Kv + mu) + d, rho * (Kp + mu * Kv), rho * mu * Kp]
        # numbers -> an array for np.roots; CasADi symbols (the tuning NLP's rule) -> a list
        return coeffs if any(not isinstance(c, (int, float, np.floating)) for c in coeffs) else np.array(coeffs)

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
    standstill : float
        Standstill band ``w`` [rad/s] (0: the exact set-valued law). With ``w > 0`` the
        compensation is ``r g(vhat) clip(vhat/w, -1, 1)``: continuous, so it does not
        toggle between ``+-Fs`` while the axis stands still; it creates a stuck band of
        final errors of half-width about ``w (bhat + n2 + Jhat L) / n1`` (see
        :meth:`stuck_band`, :meth:`standstill_width` and :meth:`with_standstill`).

    Notes
    -----
    Why a continuous blend and how wide (derived; docs/design.md, "Standstill band"). At
    rest the observer settles at ``vhat = n1 e_m / (bhat + n2 + Jhat L)`` (``e_m`` the
    measured error) and the applied torque is ``(bhat + Jhat L) vhat + r g(vhat) s(vhat)``.
    With ``s = sgn`` and the observer rule ``Jhat L + bhat > max|g'|`` that torque exceeds
    ``Fs`` for every ``e_m != 0``, so the axis cannot rest anywhere but at ``e_m = 0``; on
    an encoder whose counts miss the target (almost always) it creeps count by count and
    the compensation flips between ``+-Fs`` for ever. With ``s = clip(vhat/w)`` the torque
    at rest is ``(bhat + Jhat L + r g/w) vhat`` for ``|vhat| < w``: below ``Fs`` up to
    ``vhat_b < w``, a stuck band ``|e_m| < vhat_b (bhat + n2 + Jhat L)/n1`` in which the
    torque settles to a constant (no sign change, no hum). A dead zone would leave a torque
    jump at its edge (chatter moved, not removed) and hysteresis a state the export and the
    simulators would all have to carry; the blend is a plain function of ``vhat``.
    """

    n1: Any
    n2: Any
    L: Any
    r: Any = 1.0
    Jhat: Any = None
    bhat: Any = None
    model_friction: Friction | None = field(default=None, repr=False)
    standstill: Any = 0.0
    tau_max: Any = math.inf

    name: ClassVar[str] = "mallon"
    gain_names: ClassVar[tuple[str, ...]] = ("n1", "n2", "L")
    observer_gain: ClassVar[str] = "L"
    #: below the observer rule a stuck state exists; a faster observer follows the stick
    hunting_gain: ClassVar[tuple[str, float]] = ("L", 1.5)

    @classmethod
    def gain_bounds(cls, Jhat: float, drive_rate: float) -> dict[str, tuple[float, float]]:
        """The observer pole ``L`` below ``drive_rate`` rad/s, the PD poles below a fifth of
        it: ``n1 <= Jhat (0.2 fs)^2``, ``n2 <= 0.4 fs Jhat``; lower bounds three (n1: six)
        decades lower."""
        w = 0.2 * drive_rate
        ub = {"n1": Jhat * w**2, "n2": 2 * w * Jhat, "L": drive_rate}
        return {k: (u * (1e-6 if k == "n1" else 1e-3), u) for k, u in ub.items()}

    @classmethod
    def linear_design(cls, Jhat: float, step: float, tau_max: float, static_friction: float, bhat: float,
                      lower: dict[str, float]) -> dict[str, float]:
        """``n1 |step| + max(Fs) = tau_max/2`` with ``n1 = Jhat w^2``, ``n2 = 2 Jhat w - bhat``,
        and ``L`` the larger of ``5 w`` and 1.5 x the observer rule's bound."""
        avail = max(0.5 * tau_max - static_friction, 0.1 * tau_max)
        w = math.sqrt(avail / (Jhat * step))
        n2 = max(2 * Jhat * w - bhat, 0.2 * Jhat * w)
        return {"n1": Jhat * w * w, "n2": n2, "L": max(5 * w, 1.5 * lower.get("L", 0.0))}

    @classmethod
    def reference_gains(cls, Jhat: float, step: float, tau_max: float) -> tuple[dict[str, float], str]:
        """The seed's gains (n1 = 0.4, n2 = 0.02, L = 80)."""
        return dict(DEFAULT_GAINS[cls.name]), "seed (n1=0.4, n2=0.02, L=80)"

    def design_rule_bounds(self) -> dict[str, tuple[float, str]]:
        """With exact compensation (r = 1), ``L`` above the observer rule ``Jhat L + bhat >
        max|g'|`` (below it a stuck state with an error exists: docs/design.md)."""
        if self.r != 1.0:
            return {}
        return {"L": (self.observer_gain_rule(), "observer rule (Jhat L + bhat > max|g'|)")}

    @property
    def switches(self) -> bool:
        """The exact law switches on ``sgn(vhat)`` (an event) unless a standstill band blends it."""
        w = self.standstill
        return not (_is_symbolic(w) or bool(np.any(np.asarray(w) > 0)))

    def __post_init__(self) -> None:
        for k in self.gain_names:
            object.__setattr__(self, k, _positive(f"gain {k}", getattr(self, k)))
        object.__setattr__(self, "r", _positive("compensation scale r", self.r, allow_zero=True))
        object.__setattr__(self, "Jhat", _positive("Jhat", self.Jhat))
        object.__setattr__(self, "bhat", _positive("bhat", self.bhat, allow_zero=True))
        object.__setattr__(self, "standstill", _positive("standstill band", self.standstill, allow_zero=True))
        object.__setattr__(self, "tau_max", _limit(self.tau_max))

    def _model_params(self) -> dict[str, Any]:
        p = {"r": self.r, "Jhat": self.Jhat, "bhat": self.bhat}
        if not self.switches:  # written (and printed) only when set: 0 is the exact law
            p["standstill"] = self.standstill
        return {**p, **self._limit_param()}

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

    def state_signal(self) -> tuple[Any, int]:
        """``z = vhat - L q``: the velocity estimate ``vhat`` is the physical signal."""
        return self.L, 0

    def _uc(self, q, c, qr):
        return self.n1 * (qr - q) - self.n2 * self.vhat(q, c)

    def torque(self, q, v, c, qr, eps=None, switch=None):
        if isinstance(self.r, (int, float)) and self.r == 0.0:  # the linear part: no model friction needed
            return self._uc(q, c, qr)
        return self._uc(q, c, qr) + self.r * self.compensation_shape(self.vhat(q, c), eps, switch)

    def compensation_shape(self, vh, eps=None, switch=None):
        """``g(|vhat|) sgn(vhat)``, or ``g(|vhat|) clip(vhat/w, -1, 1)`` with a standstill
        band ``w`` (the compensation before its scale ``r``).

        ``g sgn(vhat) min(1, |vhat|/w)`` is that clip. With ``eps`` (an NLP) both are
        smoothings of ``sgn``, so they merge into one: the smooth law of width
        ``sqrt(eps^2 + w^2)`` (``tanh``, within 24 % of the clip at ``|vhat| = w`` when
        ``w >> eps``; the NLP's own law when ``w << eps``, as the width rule makes it: a
        separate ramp that sharp only makes the NLP stiff, docs/performance.md).
        """
        if self.switches:
            return self.model_friction.coulomb_stribeck(vh, eps, switch)
        w = self.standstill
        if eps is not None:
            return self.model_friction.coulomb_stribeck(vh, (eps * eps + w * w) ** 0.5)
        g_sgn = self.model_friction.coulomb_stribeck(vh, eps, switch)
        if _is_symbolic(vh, w):
            return g_sgn * _ops(vh, w).fmin(1.0, _ops(vh, w).fabs(vh) / w)
        if isinstance(w, float):  # w > 0 here
            return g_sgn * np.minimum(1.0, np.abs(vh) / w)
        w = np.asarray(w, dtype=float)
        on = w > 0  # a batch may mix blended (w > 0) and exact (w = 0) scenarios
        return g_sgn * np.where(on, np.minimum(1.0, np.abs(vh) / np.where(on, w, 1.0)), 1.0)

    def controller_rhs(self, q, v, c, qr, eps=None, excess=0.0):
        a = self.bhat / self.Jhat + self.L
        uc = self._uc(q, c, qr)
        if not _no_excess(excess):
            uc = uc + excess  # the applied torque minus the compensation
        return (-a * (c[0] + self.L * q) + uc / self.Jhat,)

    def switching_signal(self, q, c):
        return self.vhat(q, c)

    def linear_part(self) -> "Mallon":
        return replace(self, r=0.0, standstill=0.0, tau_max=math.inf)

    def standstill_width(self, stuck_error):
        """Band width ``w`` [rad/s] whose stuck band is at most ``stuck_error`` [rad] wide
        each side: ``w = stuck_error n1 / (bhat + n2 + Jhat L)`` (gains may be symbols).

        At rest the observer settles at ``vhat = n1 e_m/(bhat + n2 + Jhat L)`` and the axis
        breaks away once ``|vhat|`` passes ``vhat_b < w`` (the torque reaches ``Fs`` inside
        the blend: :meth:`stuck_band`), so ``|e_m| < stuck_error``.
        """
        return stuck_error * self.n1 / (self.bhat + self.n2 + self.Jhat * self.L)

    def with_standstill(self, width, final_error: float = 1e-3, resolution: float = 0.0) -> "Mallon":
        """This scheme with a standstill band: a width [rad/s], or ``"auto"``.

        ``auto`` keeps the final-error spec: the measured error at rest stays inside the
        stuck band and the true position within one count of it, so the band's half-width
        is half of what the spec leaves after one count, ``(final_error - resolution)/2``
        (:meth:`standstill_width`), which must cover at least half a count (some count
        then lies in the band whatever the target). Needs ``Jhat`` and ``bhat`` (see
        :meth:`for_plant`).
        """
        if isinstance(width, str) and width.strip().lower() == "auto":
            if self.Jhat is None or self.bhat is None:
                raise InputError("standstill 'auto' needs the observer model Jhat and bhat (call for_plant first)")
            res = float(resolution)
            half = 0.5 * (float(final_error) - res)
            if not (half > 0 and half >= 0.5 * res):
                raise InputError(
                    f"--standstill auto: a final-error spec of {final_error:g} rad leaves no stuck band of at least "
                    f"half an encoder count ({res:.3g} rad/count): it needs --final-error >= {2 * res:.3g} rad, "
                    f"or give the band width in rad/s")
            return replace(self, standstill=self.standstill_width(half))
        return replace(self, standstill=_positive("--standstill", _number(width), allow_zero=True))

    def stuck_band(self, friction: Friction | None = None, qr: float = 0.0) -> tuple[float, float]:
        """Half-widths ``(below, above)`` [rad] of the band of measured errors ``e_m = qr -
        q_m`` in which the axis, at rest with the observer settled, stays stuck (derived).

        Computed from this scheme's own equations: the settled observer state solves
        ``controller_rhs = 0`` (affine in ``c``), the torque there is ``torque(q, 0, c)``,
        and the axis sticks while that torque minus the offset is inside the friction band
        ``[-Fs-, +Fs+]`` of ``friction`` (default: the model's). The band is the interval
        around ``e_m = 0`` where that holds (0 when the exact law breaks away at once).
        """
        f = friction if friction is not None else self.model_friction
        if f is None or self.Jhat is None or self.bhat is None:
            raise InputError("stuck_band needs the observer model and a friction model (call for_plant first)")

        def load(e):
            q = qr - e
            c0 = self.controller_rhs(q, 0.0, (0.0,), qr)[0]
            a = self.controller_rhs(q, 0.0, (1.0,), qr)[0] - c0
            return float(self.torque(q, 0.0, (-c0 / a,), qr)) - float(f.offset)

        def side(d, limit):
            inside = lambda e: d * load(d * e) <= limit  # noqa: E731
            hi = 1e-12
            while inside(hi):
                hi *= 2.0
                if hi > 1e6:
                    return math.inf
            lo = hi / 2.0 if hi > 1e-12 else 0.0
            if not inside(lo):
                return 0.0
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if inside(mid) else (lo, mid)
            return lo

        return side(-1.0, float(f.negative.Fs)), side(1.0, float(f.positive.Fs))

    def compensation(self) -> Compensation:
        """``r g(|vhat|) s(vhat)`` of the model friction (call on :meth:`for_plant`'s result)."""
        return Compensation(self.linear_part(), self.model_friction, float(self.r), float(self.standstill))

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


def parse_gains(text: str | None, scheme: str, option: str = "--gains") -> dict[str, float]:
    """``"Kp=900,Kv=60,mu=50"`` -> dict; missing gains keep the defaults of the scheme
    (``option`` names the command-line option in messages, e.g. ``"--start"``)."""
    if scheme not in SCHEMES:
        raise InputError(f"unknown scheme '{scheme}': use one of {', '.join(SCHEMES)}")
    names = SCHEMES[scheme].gain_names
    given = parse_pairs(text, option, names, lambda raw, where: real_text(raw, where, positive=True),
                        unknown=f"is not a gain of the {scheme} scheme", example=f"{names[0]}=1.0")
    return {**DEFAULT_GAINS[scheme], **given}


def check_scheme_options(name: str, *, bhat=None, r=None, velocity_filter=None) -> None:
    """Refuse an option of the other scheme (it would be ignored without a word): ``--bhat``
    and ``--r`` are Mallon's, ``--velocity-filter`` Indri's."""
    if name == "indri":
        for option, value, what in (("--bhat", bhat, "its observer's viscous coefficient"),
                                    ("--r", r, "its compensation scale")):
            if value is not None:
                raise InputError(f"{option} is Mallon's ({what}); the indri scheme has none: leave it out")
    elif velocity_filter is not None:
        raise InputError("--velocity-filter is Indri's (a low-pass on the differenced velocity); Mallon's observer "
                         "estimates the velocity itself: leave it out")


def make_scheme(name: str, gains: dict[str, float], **model: Any) -> Scheme:
    """Build a scheme by name from gains and model parameters (``Jhat``, ``bhat``, ``r``,
    ``standstill``, ``tau_max``)."""
    if name not in SCHEMES:
        raise InputError(f"unknown scheme '{name}': use one of {', '.join(SCHEMES)}")
    cls = SCHEMES[name]
    allowed = {f.name for f in fields(cls)} - set(cls.gain_names)  # the scheme's own model parameters
    kwargs = {k: v for k, v in model.items() if k in allowed and v is not None}
    return cls(**gains, **kwargs)


def table1_plant(J: float = TABLE1_J) -> Plant:
    """The seed's one-link robot: Table 1 friction, ``J = 0.026``."""
    return Plant(J, Friction.preset("table1"))


def load_gains(spec: "str | dict") -> tuple[Scheme, dict]:
    """Read a GAINS.json (from ``frictune tune``) or an equivalent dict.

    The file holds ``scheme``, ``gains`` and optionally the model parameters ``Jhat``,
    ``bhat``, ``r``, ``standstill``, ``tau_max`` (the drive's limit the design clips to) and anything else (``verification``, ``task``, ``friction``), which is
    returned as the second element.

    Returns
    -------
    (Scheme, dict)
        The scheme with its gains, and the whole document.
    """
    from ..outputs import read_json

    if isinstance(spec, dict):
        doc = spec
    else:
        doc = read_json(spec, "gains file", f"write one with 'frictune tune --out {spec}'")
    name = str(spec) if not isinstance(spec, dict) else "gains"
    doc, gain_values, model = _checked_gains_doc(doc, name)
    try:
        sch = make_scheme(doc["scheme"], gain_values, **model)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: {exc}") from None
    return sch, doc


def _checked_gains_doc(doc: Any, name: str) -> tuple[dict, dict, dict]:
    """Validate a GAINS.json document strictly (key paths in the messages).

    Returns the document with its ``task`` numbers as floats, the gains and the model
    parameters; ``friction`` is checked as a friction JSON.
    """
    if not isinstance(doc, dict) or "scheme" not in doc or "gains" not in doc:
        raise InputError(f"{name}: a gains file needs 'scheme' and 'gains' (as written by 'frictune tune')")
    scheme = doc["scheme"]
    if not isinstance(scheme, str) or scheme not in SCHEMES:
        raise InputError(f"{name}: scheme: {describe(scheme)} is not a scheme (use one of {', '.join(SCHEMES)})")
    gains = doc["gains"]
    names = SCHEMES[scheme].gain_names
    if not isinstance(gains, dict):
        raise InputError(f"{name}: gains: {describe(gains)} is not an object of gains {', '.join(names)}")
    missing = [k for k in names if k not in gains]
    if missing:
        raise InputError(f"{name}: gains lack {', '.join(missing)} for the {scheme} scheme")
    unknown = [k for k in gains if k not in names]
    if unknown:
        raise InputError(f"{name}: gains.{unknown[0]} is not a gain of the {scheme} scheme (its gains: {', '.join(names)})")
    values = {k: real(gains[k], f"{name}: gains.{k}", positive=True) for k in names}
    model = {k: doc.get(k) for k in ("Jhat", "bhat", "r", "standstill", "tau_max")}
    own = {f.name for f in fields(SCHEMES[scheme])}
    for k in ("bhat", "r", "standstill"):  # the other scheme's: refused, as the options are, not ignored
        if k not in own and model[k] is not None and not (k == "standstill" and model[k] == 0):
            raise InputError(f"{name}: {k} is Mallon's; the {scheme} scheme has none: remove the key")
    for k, pos in (("Jhat", True), ("bhat", False), ("r", False), ("tau_max", True)):
        if model[k] is not None:
            model[k] = real(model[k], f"{name}: {k}", positive=pos, nonnegative=not pos)
    if model["standstill"] is not None:
        model["standstill"] = real(model["standstill"], f"{name}: standstill", nonnegative=True, unit="rad/s")
    doc = dict(doc)
    task = doc.get("task")
    if task is not None:
        if not isinstance(task, dict):
            raise InputError(f"{name}: task: {describe(task)} is not an object")
        task = dict(task)
        for k in ("step", "horizon", "verify_horizon", "tau_max", "J", "Jhat", "window_floor"):
            if task.get(k) is not None:
                task[k] = real(task[k], f"{name}: task.{k}", positive=k != "step")
        if task.get("step") == 0.0:
            raise InputError(f"{name}: task.step: 0 is not a step; give a non-zero size in rad")
        if task.get("inertias") is not None:
            inertias = task["inertias"]
            if not isinstance(inertias, list) or not inertias or len(inertias) > MAX_SET_SIZE:
                raise InputError(f"{name}: task.inertias: {describe(inertias)} is not a list of 1 to "
                                 f"{MAX_SET_SIZE} inertias")
            task["inertias"] = [real(x, f"{name}: task.inertias[{i}]", positive=True) for i, x in enumerate(inertias)]
        if task.get("moves") is not None:
            moves = task["moves"]
            if not isinstance(moves, list) or not moves or len(moves) > MAX_SET_SIZE:
                raise InputError(f"{name}: task.moves: {describe(moves)} is not a list of 1 to {MAX_SET_SIZE} move "
                                 "sizes in rad")
            task["moves"] = [real(x, f"{name}: task.moves[{i}]", positive=True, unit="rad") for i, x in enumerate(moves)]
        if task.get("directions") is not None:
            dirs = task["directions"]
            if not isinstance(dirs, list) or not 1 <= len(dirs) <= 2:
                raise InputError(f"{name}: task.directions: {describe(dirs)} is not a list of step directions "
                                 "(1 and/or -1)")
            task["directions"] = [real(x, f"{name}: task.directions[{i}]", lo=-1, hi=1) for i, x in enumerate(dirs)]
            if any(abs(x) != 1.0 for x in task["directions"]):
                raise InputError(f"{name}: task.directions: {describe(dirs)}: a direction is 1 or -1")
        if task.get("spec") is not None:
            spec = task["spec"]
            if not isinstance(spec, dict):
                raise InputError(f"{name}: task.spec: {describe(spec)} is not an object")
            spec = dict(spec)
            for k, pos, hi in (("settle", True, None), ("final_error", True, None), ("band", True, 1.0),
                               ("overshoot", False, None), ("chatter", False, None), ("tau_tol", False, None),
                               ("gap_tol", True, None), ("in_position", True, None)):
                if spec.get(k) is not None:
                    spec[k] = real(spec[k], f"{name}: task.spec.{k}", positive=pos, nonnegative=not pos, hi=hi)
            if spec.get("band") == 1.0:
                raise InputError(f"{name}: task.spec.band: 1 is the whole step; a settling band is a fraction of the "
                                 "step in (0, 1)")
            task["spec"] = spec
        if task.get("sampling") is not None:
            from .sampling import checked_sampling_doc

            task["sampling"] = checked_sampling_doc(task["sampling"], f"{name}: task.sampling")
        doc["task"] = task
    if doc.get("friction") is not None:
        try:
            Friction.from_dict(doc["friction"])
        except InputError as exc:
            raise InputError(f"{name}: friction: {exc}") from None
    return doc, values, model


@dataclass(frozen=True)
class HeldTorque(Scheme):
    """A constant applied torque ``tau0`` [N m]: open loop, or one zero-order-hold
    interval of a sampled controller (see :mod:`frictune.model.sampling`)."""

    tau0: Any
    name: ClassVar[str] = "held-torque"
    gain_names: ClassVar[tuple[str, ...]] = ()

    def for_plant(self, plant: Plant) -> "HeldTorque":
        return self

    def initial_state(self, q0, v0, qr):
        return (0.0 * np.asarray(q0, dtype=float),)

    def torque(self, q, v, c, qr, eps=None, switch=None):
        return self.tau0 + 0.0 * q

    def controller_rhs(self, q, v, c, qr, eps=None, excess=0.0):
        return (0.0 * q,)
