"""The linearised loop in the frequency domain: controller, axis, sensitivity, margins.

The loop is the one :func:`frictune.model.sampling.linear_matrix` linearises: no Coulomb
or Stribeck term, the plant's mean viscous ``B`` kept, a switching compensation dropped,
the torque limit not reached. Both schemes have one controller state ``c`` and are affine
in ``(q, v, c)``, so their linear part is six numbers probed from the scheme's own
equations (:func:`controller_coefficients`)::

    tau = Tq q + Tv v + Tc c,        c' = Cq q + Cv v + Cc c

- **continuous** (``v = s q``): ``tau = -K(s) q`` with
  ``K(s) = -[Tq + Tv s + Tc (Cq + Cv s) / (s - Cc)]``; for Indri this is the PID
  ``Jhat [(Kv + mu) s^2 + (Kp + Kv mu) s + Kp mu] / s`` (docs/design.md);
- **sampled**, as :class:`~frictune.model.sampling.SampledController` runs it (no
  quantisation): the velocity ``F(z) q`` with ``F(z) = alpha (1 - z^-1) / (Ts (1 - (1 -
  alpha) z^-1))``, the state ``c = phi (Cq + Cv F) / (z - 1 - phi Cc) q``, the torque
  ``d`` samples late: ``K(z) = -z^-d [Tq + Tv F + Tc phi (Cq + Cv F) / (z - 1 - phi Cc)]``.

The rigid axis is ``P(s) = 1 / (J s^2 + B s)``, sampled through the zero-order hold
exactly (:func:`axis_response`); an axis with a first resonance is the two-mass model of
:mod:`frictune.model.resonance` (every function takes it as ``resonance``). The loop gain is ``L = K P`` (negative feedback), the
sensitivity ``S = 1 / (1 + L)`` and its peak ``Ms = max |S(j w)|`` over ``0 < w`` (up to
the Nyquist frequency for a drive): ``1/Ms`` is the distance of the Nyquist curve from
``-1``, which bounds the gain margin below by ``Ms / (Ms - 1)`` and the phase margin by
``2 asin(1 / (2 Ms))``.

Every function works on numbers (numpy complex arrays over a frequency grid) and, for the
tuning NLP, on CasADi symbols (gains as symbols, one frequency at a time, with the small
complex type :class:`Complex`): the equations are written once.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from .resonance import Resonance
from .sampling import Sampling, linear_poles

__all__ = ["Complex", "controller_coefficients", "controller_response", "axis_response", "loop_response",
           "sensitivity", "peak_sensitivity", "Margins", "margins", "sensitivity_constraints", "frequency_grid",
           "transfer_functions", "two_mass_state_space", "viscous"]


class Complex:
    """A complex number whose parts may be CasADi symbols (``+ - * /`` with numbers too)."""

    __slots__ = ("re", "im")

    def __init__(self, re, im=0.0):
        self.re, self.im = re, im

    @staticmethod
    def of(x) -> "Complex":
        if isinstance(x, Complex):
            return x
        if isinstance(x, complex):
            return Complex(x.real, x.imag)
        return Complex(x, 0.0)

    def __add__(self, o):
        o = Complex.of(o)
        return Complex(self.re + o.re, self.im + o.im)

    __radd__ = __add__

    def __neg__(self):
        return Complex(-self.re, -self.im)

    def __sub__(self, o):
        return self + (-Complex.of(o))

    def __rsub__(self, o):
        return Complex.of(o) + (-self)

    def __mul__(self, o):
        o = Complex.of(o)
        return Complex(self.re * o.re - self.im * o.im, self.re * o.im + self.im * o.re)

    __rmul__ = __mul__

    def __truediv__(self, o):
        o = Complex.of(o)
        d = o.re * o.re + o.im * o.im
        return Complex((self.re * o.re + self.im * o.im) / d, (self.im * o.re - self.re * o.im) / d)

    def __rtruediv__(self, o):
        return Complex.of(o) / self

    def abs2(self):
        """``|x|^2``."""
        return self.re * self.re + self.im * self.im


def controller_coefficients(scheme) -> dict[str, Any]:
    """``Tq, Tv, Tc, Cq, Cv, Cc`` of the scheme's linear part (numbers or CasADi symbols).

    Probed exactly from :meth:`~frictune.model.schemes.Scheme.torque` and
    :meth:`~frictune.model.schemes.Scheme.controller_rhs` at unit vectors with the target 0
    (the law is affine, so the differences are its coefficients); the scheme must already
    know its model (:meth:`~frictune.model.schemes.Scheme.for_plant`)."""
    if scheme.n_ctrl != 1:
        raise InputError(f"the frequency response needs a scheme with one controller state ({scheme.name} has "
                         f"{scheme.n_ctrl})")
    sch = scheme.linear_part()

    def at(q, v, c):
        return sch.torque(q, v, (c,), 0.0, eps=1.0), sch.controller_rhs(q, v, (c,), 0.0)[0]

    t0, r0 = at(0.0, 0.0, 0.0)
    (tq, rq), (tv, rv), (tc, rc) = at(1.0, 0.0, 0.0), at(0.0, 1.0, 0.0), at(0.0, 0.0, 1.0)
    return {"Tq": tq - t0, "Tv": tv - t0, "Tc": tc - t0, "Cq": rq - r0, "Cv": rv - r0, "Cc": rc - r0}


def _phi(Cc, sampling: Sampling):
    """The controller state's discretisation factor (as :class:`SampledController` has it)."""
    Ts = sampling.Ts
    if sampling.observer == "euler":
        return Ts
    if isinstance(Cc, (int, float, np.floating)):
        x = float(Cc) * Ts
        return math.expm1(x) / float(Cc) if abs(x) > 1e-12 else Ts
    import casadi as ca  # a symbol: the same expression, NaN-free in both branches of the if

    x = Cc * Ts
    if x.is_zero():  # Indri's pure integrator: CasADi simplifies its own pole to 0
        return Ts
    small = ca.fabs(x) <= 1e-6
    return Ts * ca.if_else(small, 1 + x / 2 + x * x / 6, ca.expm1(x) / (x + small))


def _alpha(sampling: Sampling) -> float:
    fc = sampling.velocity_filter
    return 1.0 if fc is None else 1.0 - math.exp(-2 * math.pi * fc * sampling.Ts)


def controller_response(coef: dict, x, sampling: Sampling | None = None):
    """``K`` at ``x`` (``s = j w``, or ``z = e^{j w Ts}`` for a drive): ``tau = -K q``.

    ``coef`` from :func:`controller_coefficients`; ``x`` a complex array or a
    :class:`Complex` (then the coefficients may be symbols)."""
    Tq, Tv, Tc, Cq, Cv, Cc = (coef[k] for k in ("Tq", "Tv", "Tc", "Cq", "Cv", "Cc"))
    # (the frequency-dependent factor first in every product and sum: a symbol's own
    # operators do not know Complex)
    if sampling is None:
        return -(x * Tv + Tq + (x * Cv + Cq) / (x - Cc) * Tc)
    Ts, d, alpha, phi = sampling.Ts, sampling.delay, _alpha(sampling), _phi(Cc, sampling)
    zi = 1.0 / x
    F = (1.0 - zi) * (alpha / Ts) / (1.0 - zi * (1.0 - alpha))
    K = F * Tv + Tq + (F * Cv + Cq) / (x - (1.0 + phi * Cc)) * (phi * Tc)
    for _ in range(d):
        K = K * zi
    return -K


def axis_response(J, B, x, sampling: Sampling | None = None, resonance: Resonance | None = None):
    """The rigid axis ``q/tau = 1 / (J s^2 + B s)`` at ``x``, or its exact zero-order-hold
    equivalent at ``z`` for a drive::

        P(z) = (b1 z + b0) / ((z - 1)(z - p)),   p = e^{-a Ts},  a = B/J,
        b1 = (a Ts - 1 + p) / (J a^2),   b0 = (1 - p - a Ts p) / (J a^2)

    (``B = 0``: ``Ts^2 (z + 1) / (2 J (z - 1)^2)``; both from the certificate's plant rows,
    :mod:`frictune.verification.certificate`). With a ``resonance``, the two-mass axis of
    :class:`~frictune.model.resonance.Resonance`: ``c (s I - A)^-1 b``, or ``c (z I -
    Ad)^-1 bd`` with the hold's exact ``Ad = e^{A Ts}``, ``bd = int_0^Ts e^{A t} dt b``."""
    if resonance is not None:
        return _two_mass_response(J, B, x, sampling, resonance)
    if sampling is None:
        return 1.0 / (x * (x * J + B))
    Ts = sampling.Ts
    a = B / J
    y = a * Ts
    if y < 1e-4:  # series of the two coefficients (cancellation in the closed form)
        b1 = Ts**2 / J * (0.5 - y / 6 + y * y / 24)
        b0 = Ts**2 / J * (0.5 - y / 3 + y * y / 8)
    else:
        p_ = math.exp(-y)
        b1 = (y - 1 + p_) / (J * a * a)
        b0 = (1 - p_ - y * p_) / (J * a * a)
    p = math.exp(-y)
    return (x * b1 + b0) / ((x - 1.0) * (x - p))


def two_mass_state_space(J, B, sampling, resonance):
    """``(A, b, c)`` of the two-mass axis, continuous or (a drive) held exactly over ``Ts``."""
    return _two_mass_held(float(J), float(B), None if sampling is None else float(sampling.Ts), resonance)


@functools.lru_cache(maxsize=256)
def _two_mass_held(J, B, Ts, resonance):
    # cached: a sweep, its refinement and every margin ask for the same inertia's hold (the
    # arrays are read-only, as the cache shares them)
    A, b, c = resonance.state_space(J, B)
    if Ts is not None:
        from scipy.linalg import expm

        M = np.zeros((5, 5))
        M[:4, :4], M[:4, 4] = A, b
        E = expm(M * Ts)
        A, b = E[:4, :4].copy(), E[:4, 4].copy()
    for a in (A, b, c):
        a.flags.writeable = False
    return A, b, c


def _two_mass_response(J, B, x, sampling, resonance):
    A, b, c = two_mass_state_space(J, B, sampling, resonance)
    xs = np.atleast_1d(np.asarray(x, complex))
    rhs = np.broadcast_to(b.astype(complex), (xs.size, 4))[..., None]
    out = (np.linalg.solve(xs[:, None, None] * np.eye(4) - A, rhs)[..., 0]) @ c
    return out if np.ndim(x) else complex(out[0])


def _points(w, sampling):
    w = np.asarray(w, float)
    return 1j * w if sampling is None else np.exp(1j * w * sampling.Ts)


def viscous(friction) -> float:
    """The mean viscous coefficient of both directions (the linear loop's ``B``)."""
    return 0.5 * (float(friction.positive.B) + float(friction.negative.B))


def loop_response(scheme, plant, w, sampling: Sampling | None = None,
                  resonance: Resonance | None = None) -> np.ndarray:
    """``L(j w) = K P`` on the frequencies ``w`` [rad/s] (numbers); ``resonance``: the
    two-mass axis instead of the rigid one."""
    sch = scheme.for_plant(plant)
    x = _points(w, sampling)
    return controller_response(controller_coefficients(sch), x, sampling) * \
        axis_response(float(plant.J), viscous(plant.friction), x, sampling, resonance)


def sensitivity(scheme, plant, w, sampling: Sampling | None = None, resonance: Resonance | None = None) -> np.ndarray:
    """``S(j w) = 1 / (1 + L(j w))`` on the frequencies ``w`` [rad/s]."""
    return 1.0 / (1.0 + loop_response(scheme, plant, w, sampling, resonance))


def frequency_grid(sampling: Sampling | None = None, n: int = 2000, w_max: float | None = None) -> np.ndarray:
    """Geometric frequencies [rad/s] from 0.1 rad/s to the Nyquist frequency (a drive) or
    ``w_max`` (default 1e5 rad/s)."""
    top = math.pi / sampling.Ts if sampling is not None else (w_max or 1e5)
    return np.geomspace(0.1, top * (1 - 1e-9), n)


def _stable(scheme, plant, sampling, resonance=None) -> bool:
    """The closed loop's poles (continuous rigid: the linearised matrix's; otherwise those
    of ``1 + K P`` from :func:`transfer_functions`) are stable."""
    if sampling is None and resonance is None:
        return bool(np.all(linear_poles(scheme, plant).real < 0))
    import control

    K, P = transfer_functions(scheme, plant, sampling, resonance)
    poles = control.feedback(K * P, 1).poles()
    return bool(np.all(poles.real < 0) if sampling is None else np.all(np.abs(poles) < 1))


def peak_sensitivity(scheme, plant, sampling: Sampling | None = None, n: int = 2000,
                     resonance: Resonance | None = None) -> tuple[float, float]:
    """``(Ms, w)``: the peak of ``|S|`` and its frequency [rad/s] (inf for an unstable loop).

    A geometric sweep (:func:`frequency_grid`, reaching past a continuous axis's
    resonance) refined by golden-section search around its largest point (to 1e-9
    relative in ``w``)."""
    sch = scheme.for_plant(plant)
    if not _stable(sch, plant, sampling, resonance):
        return math.inf, math.nan
    top = None if resonance is None else max(1e5, 10 * resonance.frequency)
    w = frequency_grid(sampling, n, top)
    mag = np.abs(sensitivity(sch, plant, w, sampling, resonance))
    i = int(np.argmax(mag))
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, w.size - 1)]

    def f(x):
        return -float(np.abs(sensitivity(sch, plant, np.array([x]), sampling, resonance))[0])

    g = (math.sqrt(5) - 1) / 2
    a, b = math.log(lo), math.log(hi)
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(math.exp(c)), f(math.exp(d))
    while b - a > 1e-9:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(math.exp(c))
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(math.exp(d))
    x = math.exp(0.5 * (a + b))
    m = -f(x)
    return (m, x) if m >= mag[i] else (float(mag[i]), float(w[i]))


def transfer_functions(scheme, plant, sampling: Sampling | None = None, resonance: Resonance | None = None):
    """``(K, P)`` as python-control transfer functions (continuous, or discrete with ``dt =
    Ts``), from the same coefficients as :func:`controller_response` and the same axis
    as :func:`axis_response`."""
    import control

    sch = scheme.for_plant(plant)
    c = {k: float(v) for k, v in controller_coefficients(sch).items()}
    J, B = float(plant.J), viscous(plant.friction)
    s = control.tf([1.0, 0.0], [1.0]) if sampling is None else control.tf([1.0, 0.0], [1.0], sampling.Ts)
    K = controller_response(c, s, sampling)
    if resonance is None:
        P = axis_response(J, B, s, sampling)
    else:
        A, b, cc = two_mass_state_space(J, B, sampling, resonance)
        P = control.ss2tf(control.ss(A, b[:, None], cc[None, :], 0.0, 0 if sampling is None else sampling.Ts))
    return control.minreal(K, verbose=False), control.minreal(P, verbose=False)


@dataclass(frozen=True)
class Margins:
    """Robustness of the linear loop at one inertia.

    Attributes
    ----------
    J : float
        Plant inertia [kg m^2].
    ms : float
        Sensitivity peak ``max |S|`` (inf: unstable).
    w_ms : float
        Its frequency [rad/s].
    gain_margin : float
        Factor on the loop gain to instability (inf: none).
    phase_margin : float
        [deg] at the gain crossover.
    delay_margin : float
        Extra delay the loop tolerates [s] (phase margin / crossover frequency).
    crossover : float
        Gain crossover frequency [rad/s].
    gain_reduction : float
        Factor of gain *reduction* that destabilises a conditionally stable loop (0: none).
    """

    J: float
    ms: float
    w_ms: float
    gain_margin: float
    phase_margin: float
    delay_margin: float
    crossover: float
    gain_reduction: float = 0.0

    def to_dict(self) -> dict:
        return {k: float(getattr(self, k)) for k in ("J", "ms", "w_ms", "gain_margin", "phase_margin", "delay_margin",
                                                    "crossover", "gain_reduction")}


def margins(scheme, plant, sampling: Sampling | None = None, resonance: Resonance | None = None) -> Margins:
    """Ms (:func:`peak_sensitivity`, this module's sweep) and the gain, phase and delay
    margins (python-control's ``stability_margins`` on :func:`transfer_functions`)."""
    import control

    ms, w_ms = peak_sensitivity(scheme, plant, sampling, resonance=resonance)
    J = float(plant.J)
    if not math.isfinite(ms):
        return Margins(J, ms, w_ms, 0.0, 0.0, 0.0, math.nan, 0.0)
    K, P = transfer_functions(scheme, plant, sampling, resonance)
    with warnings.catch_warnings():  # python-control says when it takes its frequency-data method
        warnings.simplefilter("ignore")
        gms, pms, _, _, wgcs, _ = (np.atleast_1d(np.asarray(a, float))
                                   for a in control.stability_margins(K * P, returnall=True))
    # a loop with integral action on a double integrator is conditionally stable: the
    # margin that matters is the factor of gain increase (a crossing with |L| < 1); the
    # reduction to instability (|L| > 1 at -180 deg, far below crossover) is reported apart
    up = gms[np.isfinite(gms) & (gms > 1)]
    down = gms[np.isfinite(gms) & (gms < 1)]
    ok = np.isfinite(pms) & (wgcs > 0)
    if ok.any():
        i = int(np.argmin(np.where(ok, np.abs(pms), np.inf)))
        pm, wgc = float(pms[i]), float(wgcs[i])
        dm = min(float(np.min(np.radians(pms[ok] % 360.0) / wgcs[ok])), math.inf)
    else:
        pm, wgc, dm = math.inf, math.nan, math.inf
    return Margins(J, ms, w_ms, float(up.min()) if up.size else math.inf, pm, dm, wgc,
                   float(down.max()) if down.size else 0.0)


def sensitivity_constraints(scheme, J: float, B: float, sampling: Sampling | None, ms: float, w,
                            resonance: Resonance | None = None) -> list:
    """Expressions ``>= 0`` exactly when ``|S(j w_i)| <= ms`` at every frequency of ``w``:
    ``1 - |S|^2 / ms^2 = 1 - 1 / (ms^2 |1 + L|^2)`` (gains may be CasADi symbols; the tuning
    NLP's constraint). In ``[-inf, 1]`` whatever the loop gain: ``|1 + L|`` is huge at low
    frequency (integral action on a double integrator), where ``ms^2 |1 + L|^2 - 1`` would
    be badly scaled."""
    coef = controller_coefficients(scheme)
    out = []
    for wi in np.asarray(w, float):
        x = Complex(0.0, float(wi)) if sampling is None else Complex.of(complex(np.exp(1j * wi * sampling.Ts)))
        P = axis_response(J, B, complex(x.re, x.im), sampling, resonance)
        one_plus_L = 1.0 + controller_response(coef, x, sampling) * Complex.of(P)
        out.append(1.0 - 1.0 / (ms * ms * one_plus_L.abs2()))
    return out
