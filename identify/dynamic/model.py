"""The discrete plant a dynamic fit steps: one sample of ``J q'' = tau - F_f(q') - offset``.

Two friction laws, each one CasADi step ``step(x, tau, P, dt, s) -> x(t + dt)`` with the
torque held over the sample (``x = (q, v)``, ``P = [J, theta]`` of a
:class:`~frictune.identify.models.ModelSpec`, ``s`` the smoothing width):

``"exact"`` (default): Moreau-Jean time stepping of the set-valued law: the velocity by
implicit Euler, the position by the trapezoidal rule. With ``p = J v_k + h (tau - offset)``
the momentum the step must absorb, the new velocity is::

    v_{k+1} = [p - h g_+(|v_k|)]_+ / (J + h B_+)  -  [-p - h g_-(|v_k|)]_+ / (J + h B_-)

``[.]_+ = max(., 0)``, ``g_d`` the Stribeck curve of each side (``g(0) = Fs``, so a mass at
rest sticks exactly while ``|tau - offset| <= Fs``; the Stribeck drop is taken at the
step's start velocity, it is not stiff), then ``q_{k+1} = q_k + h (v_k + v_{k+1}) / 2``
(``q_k + h v_{k+1}`` puts the position half a step ahead of the velocity: that lead biased
the fitted inertia by 1-2 standard errors and the viscous coefficients by up to 0.8 % at
4 steps per sample: docs/performance.md). In the fit
``[x]_+`` is smoothed as ``(x + sqrt(x^2 + (h s)^2)) / 2`` with ``s`` a force and
``|v| ~ sqrt(v^2 + (h s / J)^2)``; ``s -> 0`` is the exact law, and the creep a smoothed
stick allows falls as ``s^2`` (``tanh`` smoothing creeps as ``s``). No stiffness: one
step per sample is stable for every ``s``; ``substeps`` steps per sample for accuracy
(open loop over a whole EMPS record, one step per sample is within 0.08-0.11 mm RMS of the
event-driven simulation at 1/20 of the sample, four within 0.04 mm: docs/performance.md).

``"smooth"``: the friction of :meth:`frictune.model.friction.Friction.smooth` (``sgn ->
tanh(v/s)``, ``s`` a velocity) integrated by explicit RK4, ``substeps`` per sample chosen
for the stiffness ``(Fs/s + B)/J`` near ``v = 0``. This is the model of the tuning NLP; as
a model of stiction it creeps at ``v ~ s`` under any load below ``Fs``.

Both evaluate the friction of :mod:`frictune.model.friction` (the Stribeck curve and the
viscous coefficients of each side); ``"smooth"`` is
:meth:`frictune.model.schemes.Plant.acceleration` itself.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import casadi as ca
import numpy as np
from frictune.errors import InputError
from frictune.model.friction import Friction
from frictune.model.schemes import Plant

from ..models import LAWS, ModelSpec
from ..readers.timeseries import TimeSeries

__all__ = ["LAWS", "step_function", "simulate", "relative_error"]

#: Just-in-time compilation of a step (and the derivatives CasADi makes from it) with the
#: system C compiler; falls back to CasADi's virtual machine if that fails.
JIT = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}}


def relative_error(measured: np.ndarray, estimate: np.ndarray) -> float:
    """``100 ||y - y_hat|| / ||y||`` [%], eq. (11) of the EMPS description."""
    y = np.asarray(measured, dtype=float)
    return float(100.0 * np.linalg.norm(y - np.asarray(estimate, dtype=float)) / np.linalg.norm(y))


def savgol(x: np.ndarray, dt: float, window: int, deriv: int = 0, order: int = 3) -> np.ndarray:
    """Savitzky-Golay smoothing or derivative (cubic, ``window`` samples, clipped to the record).

    The ``deriv``-th derivative of the least-squares polynomial of degree ``order`` through
    each window, taken at its centre; the first and last half windows from the polynomial
    of the first and last window (``scipy.signal.savgol_filter``'s default ``interp`` mode,
    to rounding: tests/test_identify_dynamic.py). Written here because importing
    ``scipy.signal`` imports ``scipy.stats``, a start-up cost every command-line run would
    pay (docs/performance.md, "dynamic identification: time, far starts").
    """
    x = np.asarray(x, dtype=float)
    w = min(window, len(x) - (1 - len(x) % 2))
    w = max(w if w % 2 else w - 1, 5)
    half = w // 2
    pos = np.arange(-half, half + 1, dtype=float)
    fit = np.linalg.pinv(np.vander(pos, order + 1, increasing=True))  # window -> polynomial coefficients
    scale = math.factorial(deriv) / dt ** deriv
    out = np.empty_like(x)
    out[half: len(x) - half] = scale * np.correlate(x, fit[deriv], "valid")
    # the edges: derivative of the edge window's polynomial at its first / last half samples
    powers = np.arange(deriv, order + 1)
    coef = math.factorial(deriv) * np.array([math.comb(p, deriv) for p in powers]) / dt ** deriv
    edge = pos[:half, None] ** (powers - deriv)[None, :] * coef  # (half, terms) at positions -half..-1
    out[:half] = edge @ (fit[deriv:] @ x[:w])
    out[len(x) - half:] = (edge[::-1] * (-1.0) ** (powers - deriv)) @ (fit[deriv:] @ x[-w:])
    return out


def noise_level(x: np.ndarray, dt: float, window: int) -> float:
    """Noise standard deviation: the residual of a Savitzky-Golay smoothing (floored)."""
    r = float(np.std(x - savgol(x, dt, window)))
    return max(r, 1e-9 * float(np.ptp(x)), 1e-300)


def parameter_names(model: ModelSpec) -> list[str]:
    return ["J"] + model.names()


def split(model: ModelSpec, P: Sequence[Any]) -> tuple[Any, Friction]:
    """Inertia and friction model of a full parameter vector ``[J, theta]``."""
    return P[0], model.friction([P[1 + i] for i in range(model.size)])


def _pos(x, width):
    """Smooth ``max(x, 0)``: ``(x + sqrt(x^2 + width^2)) / 2`` (exact for ``width = 0``)."""
    return 0.5 * (x + ca.sqrt(x * x + width * width))


def _moreau(J, fr: Friction, z, u, h, s):
    """One Moreau-Jean step of the set-valued law (module docstring), smoothing ``s``."""
    q, v = z[0], z[1]
    p = J * v + h * (u - fr.offset)
    speed = ca.sqrt(v * v + (h * s / J) ** 2)
    up = _pos(p - h * fr.positive.curve(speed), h * s) / (J + h * fr.positive.B)
    down = _pos(-p - h * fr.negative.curve(speed), h * s) / (J + h * fr.negative.B)
    v1 = up - down
    return ca.vertcat(q + h * (v + v1) / 2, v1)


def _rk4(J, fr: Friction, z, u, h, s):
    """One RK4 step of the smoothed ODE (``sgn -> tanh(v/s)``)."""
    plant = Plant(J, fr)

    def f(y):
        return ca.vertcat(y[1], plant.acceleration(y[1], u, eps=s))

    k1 = f(z)
    k2 = f(z + h / 2 * k1)
    k3 = f(z + h / 2 * k2)
    k4 = f(z + h * k3)
    return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def step_function(model: ModelSpec, law: str, substeps: int, jit: bool = False) -> ca.Function:
    """``step(x, tau, P, dt, s) -> x(t + dt)``: ``substeps`` steps of ``law``, torque held.

    An expanded SX function; with ``jit`` compiled with the system C compiler (derivatives
    too) when one works.
    """
    if law not in LAWS:
        raise InputError(f"friction law must be one of {', '.join(LAWS)}, got '{law}'")
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("tau")
    P = ca.SX.sym("P", 1 + model.size)
    dt = ca.SX.sym("dt")
    s = ca.SX.sym("s")
    J, fr = split(model, P)
    one = _moreau if law == "exact" else _rk4
    z = x
    for _ in range(int(substeps)):
        z = one(J, fr, z, u, dt / substeps, s)
    step = ca.Function("step", [x, u, P, dt, s], [z], ["x", "tau", "P", "dt", "s"], ["xf"])
    if not jit:
        return step
    try:
        opts = dict(JIT, der_options=dict(JIT, der_options=dict(JIT)))  # derivatives compiled too
        return ca.Function("step_jit", step.sx_in(), step.call(step.sx_in()), step.name_in(), step.name_out(), opts)
    except RuntimeError:  # no working C compiler: stay with the virtual machine
        return step


def stiff_pole(model: ModelSpec, P: np.ndarray, eps: float) -> float:
    """``|d v'/d v|`` at ``v = 0`` for the ``"smooth"`` law: ``(Fs/eps + B)/J`` (worst side)."""
    J, fr = split(model, P)
    fs = max(fr.positive.Fs, fr.negative.Fs)
    b = max(fr.positive.B, fr.negative.B)
    return (fs / eps + b) / J


def smooth_substeps(model: ModelSpec, P: np.ndarray, eps: float, dt: float, limit: float = 0.5) -> int:
    """RK4 steps per sample for the ``"smooth"`` law: ``h |pole| <= limit`` (RK4 is stable to 2.8)."""
    return max(1, math.ceil(dt * stiff_pole(model, P, eps) / limit))


def loop_inputs(rec: TimeSeries) -> np.ndarray:
    """``(n, 2)``: reference and extra controller input at each sample."""
    L = rec.loop
    extra = np.zeros(len(rec)) if L.extra is None else L.extra
    return np.column_stack([L.qr, extra])


def closed_loop_step(step: ca.Function, L) -> ca.Function:
    """One sample of the PD loop: ``(c, r, P, dt, s) -> (c_next, tau)``.

    State ``c = (q_k, v_k, q_{k-1}, q_{k-2})``, input ``r = (qr_k, extra_k)``; the
    controller of :class:`~frictune.identify.readers.timeseries.PDLoop` computes ``tau`` from the
    sampled position and the plant step holds it over the sample.
    """
    c = ca.SX.sym("c", 4)
    r = ca.SX.sym("r", 2)
    P = ca.SX.sym("P", step.size1_in(2))
    dt = ca.SX.sym("dt")
    s = ca.SX.sym("s")
    qd_f = (c[0] - c[3]) / (2 * dt)
    nu = L.kp * L.kv * (r[0] - c[0]) - L.kv * qd_f + r[1]
    nu = ca.fmin(ca.fmax(nu, -L.limit), L.limit) if np.isfinite(L.limit) else nu
    tau = L.gain * nu
    xn = step(c[:2], tau, P, dt, s)
    return ca.Function("cl_step", [c, r, P, dt, s], [ca.vertcat(xn, c[0], c[2]), tau])


#: A ModelSpec that reproduces any numeric friction model exactly (for simulation).
EXACT_SPEC = ModelSpec(kind="stribeck", beta=None, offset=True, symmetric=False)


def simulate(
    J: float,
    friction: Friction,
    rec: TimeSeries,
    law: str = "exact",
    s: float = 0.0,
    substeps: int = 1,
    x0: Sequence[float] | None = None,
    closed_loop: bool = False,
) -> dict[str, np.ndarray]:
    """Simulate a fit's discrete model on a record's time grid (torque held per sample).

    Parameters
    ----------
    J : float
        Inertia (or mass).
    friction : Friction
        Friction model.
    rec : TimeSeries
        Supplies the time grid and either the torque (open loop) or, with
        ``closed_loop=True``, its :class:`~frictune.identify.readers.timeseries.PDLoop`.
    law : {"exact", "smooth"}
        The step (module docstring); ``"exact"`` with ``s = 0`` is the exact law.
    s : float
        Smoothing width (a force for ``"exact"``, a velocity for ``"smooth"``).
    substeps : int
        Steps per sample.
    x0 : (q0, v0) or None
        Initial state; default: measured position and zero velocity (closed loop) or the
        filtered velocity (open loop).
    closed_loop : bool
        Run the record's PD loop (EMPS eq. 6) instead of applying the measured torque:
        ``nu_k = clip(kp kv (qr_k - q_k) - kv (q_k - q_{k-2}) / (2 dt) + extra_k)``,
        ``tau = gain * nu`` held over the step (the discrete controller of the EMPS).

    Returns
    -------
    dict
        ``t``, ``q``, ``v``, ``tau`` (the applied torque) at the samples.
    """
    if law == "smooth" and not s > 0:
        raise InputError("the smooth friction law needs a smoothing width s > 0")
    model = EXACT_SPEC
    P = np.r_[J, model.theta(friction)]
    step = step_function(model, law, substeps)
    n = len(rec)
    dt = rec.dt
    if x0 is None:
        x0 = (rec.q[0], 0.0 if closed_loop else savgol(rec.q, dt, 21, 1)[0])
    if not closed_loop:
        sim = step.mapaccum("sim", n - 1)
        X = np.array(sim(ca.DM(x0), rec.tau[:-1].reshape(1, -1), P, dt, s))
        X = np.c_[np.asarray(x0, float).reshape(2, 1), X]
        return {"t": rec.t, "q": X[0], "v": X[1], "tau": rec.tau}
    if rec.loop is None:
        raise InputError(f"{rec.name}: no feedback loop known for a closed-loop simulation")
    cl = closed_loop_step(step, rec.loop)
    sim = cl.mapaccum("cl_sim", n)
    S, T = sim(ca.DM([x0[0], x0[1], x0[0], x0[0]]), loop_inputs(rec).T, P, dt, s)
    S = np.array(S)
    q = np.r_[x0[0], S[0, :-1]]
    v = np.r_[x0[1], S[1, :-1]]
    return {"t": rec.t, "q": q, "v": v, "tau": np.array(T).ravel()}
