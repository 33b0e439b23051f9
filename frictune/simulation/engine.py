"""Compiled event-driven engine (numba) behind :func:`frictune.simulation.simulate.simulate`.

The algorithm is the reference's (:mod:`frictune.simulation.simulate`, scipy ``solve_ivp``) step for
step, compiled: the same DOP853 pair and step-size control (:mod:`frictune.simulation.dop853`), the
same event functions, detection (a sign change over an accepted step, in the event's
direction) and location (Brent's method on the dense output), the same mode logic (stick,
slip per direction, Mallon's held sign of ``vhat``, the held side of the torque limit), and
for a drive the same sampled controller and held-torque pieces, rigid, two-mass or with
LuGre presliding (:mod:`frictune.simulation.held`, :func:`frictune.model.sampling.velocity_estimate` and
:func:`~frictune.model.sampling.hold` compiled as they stand). Results agree with the
reference to the integrator's tolerance (tests/test_engine.py).

Two shortcuts the reference does not take, checked against it: a stick phase of a loop
whose torque is affine in its one controller state (Indri) follows that state's linear
ODE in closed form, so the next breakaway (or the torque limit) is found by a logarithm
instead of stepping; and in the sampled loop an axis at rest whose controller is
stationary, or (affine torque) ramps linearly, is advanced to two samples before its next
breakaway in closed form.

Nothing is retyped: the closed loop comes from the scheme objects. Both schemes are affine
in ``(q, v, c)`` and in the saturation excess except one term, ``scale * g_d(|w|) * s(w)``
(:meth:`Scheme.compensation <frictune.model.schemes.Scheme.compensation>`). The affine parts
are probed exactly (the difference at unit vectors, as
:func:`frictune.model.sampling.linear_matrix` does) and checked against the scheme's own
equations at random points; the friction functions
(:func:`~frictune.model.friction.stribeck_curve`, :func:`~frictune.model.friction.sliding_branch`,
:func:`~frictune.model.schemes.axis_acceleration`) are compiled as they stand.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import os

import numba as nb
import numpy as np
from numba.extending import overload, register_jitable

from ..model import friction as _fr
from ..model import lugre as _lg
from ..model import resonance as _rs
from ..model import sampling as _sa
from ..model import schemes as _sc
from . import dop853 as _tab
from . import held as _hd
from .held import EVENT_KINDS, plant_array
from .cache import configure as _configure_cache

#: numba's cache folder: the user's, never the installed package (:mod:`.cache`); set before
#: the kernels below are defined, since numba picks a cached function's folder then
_CACHE = _configure_cache()

__all__ = ["CompiledLoop", "NotCompilable", "compile_loop", "run_held", "plant_array", "EVENT_KINDS"]


class NotCompilable(ValueError):
    """The closed loop is not of the affine-plus-compensation form the engine runs."""


@overload(_fr._exp, jit_options={"cache": _CACHE.enabled})
def _exp_compiled(x, *like):
    return lambda x, *like: np.exp(x)


@overload(_sc.saturate, jit_options={"cache": True})
def _saturate_compiled(tau, tau_max, width=None):
    # numbers only in the kernels: the clip (tau_max = inf: tau unchanged)
    return lambda tau, tau_max, width=None: min(max(tau, -tau_max), tau_max)


#: entry points called from Python: compiled once, cached on disk (in the user's cache
#: folder, when it can be written) and releasing the GIL so verification can run scenarios
#: on threads
_kernel = nb.njit(cache=_CACHE.enabled, nogil=True, error_model="numpy")
#: helpers, compiled into the entry points that call them (one cache file per entry point)
_inline = register_jitable

# the equations written once elsewhere, compiled as they stand
stribeck_curve = _inline(_fr.stribeck_curve)
sliding_branch = _inline(_fr.sliding_branch)
axis_acceleration = _inline(_sc.axis_acceleration)
velocity_estimate = _inline(_sa.velocity_estimate)
hold = _inline(_sa.hold)
breakaway = _inline(_hd.breakaway)
_record = _inline(_hd.record)
for _f in (_hd.illinois, _hd.held_acceleration, _hd.rk4, _hd.rest_sample):
    _inline(_f)
held_sample = _inline(_hd.held_sample)
rest_sample = _hd.rest_sample
_inline(_rs.shaft_torque)
for _f in (_hd.two_mass_net_load, _hd.two_mass_bound, _hd.two_mass_swing, _hd.two_mass_stays, _hd.two_mass_deriv,
           _hd.two_mass_rk4, _hd.two_mass_event):
    _inline(_f)
two_mass_sample = _inline(_hd.two_mass_sample)
_inline(_lg.bristle_rate)
_inline(_lg.bristle_torque)
for _f in (_hd.lugre_rhs, _hd.lu_factor, _hd.lu_solve, _hd.lugre_step, _hd.lugre_dense):
    _inline(_f)
lugre_sample = _inline(_hd.lugre_sample)

_BRK_POS, _BRK_NEG, _STICK, _REVERSAL, _SWITCH = _hd.BRK_POS, _hd.BRK_NEG, _hd.STICK, _hd.REVERSAL, _hd.SWITCH
_LIMIT_POS, _LIMIT_NEG, _LIMIT_OFF, _DENSE = _hd.LIMIT_POS, _hd.LIMIT_NEG, _hd.LIMIT_OFF, _hd.DENSE
#: event functions of a segment (the reference's order)
_EV_BRK_POS, _EV_BRK_NEG, _EV_STOP, _EV_SWITCH, _EV_LIM_POS, _EV_LIM_NEG = range(6)

_J, _OFF, _TOLF, _POS, _NEG = _hd.J_, _hd.OFF, _hd.TOLF, _hd.POS, _hd.NEG
# compensation and limit parameters K: present, scale, standstill band, switches (events),
# model sides, the torque limit (inf: none)
_HAS, _SCALE, _BAND, _SWITCHES, _KPOS, _KNEG, _TMAX = 0, 1, 2, 3, 4, 9, 14
_NK = 15
# affine rows (torque T, switching signal W, controller rows C): q, v, constant, then c;
# a controller row ends with the coefficient of the saturation excess
_Q, _V, _1, _C = 0, 1, 2, 3
# the mode of a segment, md: slip direction (0: stick), held sign of the switching signal
# (0: none), held side of the torque limit (0: inside), breakaway tolerance factor
_MD, _MSIG, _MSAT, _MTOL = 0, 1, 2, 3

#: dense switching (:data:`frictune.simulation.held.DENSE_N` and its kin)
_DENSE_N, _DENSE_SPAN, _DENSE_DQ, _DENSE_TOL = _hd.DENSE_N, _hd.DENSE_SPAN, _hd.DENSE_DQ, _hd.DENSE_TOL

# (the loop is autonomous, so the stages' nodes C are not needed)
_A, _B, _E3, _E5, _D = _tab.A, _tab.B, _tab.E3, _tab.E5, _tab.D
_NS = _tab.N_STAGES
_NSX = _tab.N_STAGES_EXTENDED
_NI = _tab.INTERPOLATOR_POWER
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0  # scipy's RungeKutta step control
_ERR_EXP = -1.0 / 8.0  # DOP853's error estimator is of order 7
_EPS = np.finfo(float).eps

# --------------------------------------------------------------------------- closed loop


@_inline
def _affine(R, q, v, c):
    x = R[_Q] * q + R[_V] * v + R[_1]
    for i in range(c.size):
        x += R[_C + i] * c[i]
    return x


@_inline
def _compensation(W, K, q, c, sigma):
    """``scale g_d(|w|) sgn(w) min(1, |w|/band)`` (band 0: no ramp); ``sigma`` = +-1 holds
    the sign (and side), 0 takes ``sgn(w)``."""
    if K[_HAS] == 0.0:
        return 0.0
    w = _affine(W, q, 0.0, c)
    s = sigma if sigma != 0.0 else np.sign(w)
    if s == 0.0:
        return 0.0
    blend = min(abs(w) / K[_BAND], 1.0) if K[_BAND] > 0.0 else 1.0  # the standstill band's ramp
    # g_d(|w|) sgn: a sliding branch of the model friction without its viscous part
    at = _KPOS if s > 0 else _KNEG
    return K[_SCALE] * sliding_branch(w, s, K[at], K[at + 1], K[at + 2], K[at + 3], 0.0) * blend


@_inline
def _command(T, W, K, q, v, c, sigma):
    """The scheme's commanded torque."""
    return _affine(T, q, v, c) + _compensation(W, K, q, c, sigma)


@_inline
def _applied(T, W, K, q, v, c, md):
    """``(applied, command)``: the torque the plant receives under the held limit side."""
    tau = _command(T, W, K, q, v, c, md[_MSIG])
    return (md[_MSAT] * K[_TMAX] if md[_MSAT] != 0.0 else tau), tau


@_inline
def _ctrl_rhs(Cm, q, v, c, excess, out, at):
    n = c.size
    for i in range(n):
        out[at + i] = _affine(Cm[i], q, v, c) + Cm[i, _C + n] * excess


@_inline
def _rhs(T, W, K, Cm, P, md, y, out):
    """Right-hand side of one mode: ``md[_MD]`` = 0 stick, +-1 slip on that branch."""
    c = y[2:]
    d = md[_MD]
    if d == 0.0:
        ta, tau = _applied(T, W, K, y[0], 0.0, c, md)
        out[0] = 0.0
        out[1] = 0.0
        _ctrl_rhs(Cm, y[0], 0.0, c, ta - tau, out, 2)
        return
    ta, tau = _applied(T, W, K, y[0], y[1], c, md)
    at = _POS if d > 0 else _NEG
    out[0] = y[1]
    out[1] = axis_acceleration(ta, sliding_branch(y[1], d, P[at], P[at + 1], P[at + 2], P[at + 3], P[at + 4]),
                               P[_OFF], P[_J])
    _ctrl_rhs(Cm, y[0], y[1], c, ta - tau, out, 2)


@_inline
def _rest_mode(T, W, K, P, y, md):
    """Where the mass at rest goes under the load at ``y`` (with v = 0): +1, -1 or 0."""
    ta, _ = _applied(T, W, K, y[0], 0.0, y[2:], md)
    return breakaway(ta - P[_OFF], P[_POS], P[_NEG], md[_MTOL])


@_inline
def _sat_side(T, W, K, y, sigma):
    """The side of the torque limit the command is on at ``y``: +1, -1, or 0 inside."""
    tau = _command(T, W, K, y[0], y[1], y[2:], sigma)
    if tau > K[_TMAX]:
        return 1.0
    if tau < -K[_TMAX]:
        return -1.0
    return 0.0


@_inline
def _sigma_from(T, W, K, Cm, y, md, work):
    """Sign of the switching signal, or of its rate when it is exactly zero (0: none)."""
    if K[_HAS] == 0.0 or K[_SWITCHES] == 0.0:
        return 0.0
    c = y[2:]
    s = _affine(W, y[0], 0.0, c)
    if s != 0.0:
        return np.sign(s)
    ta, tau = _applied(T, W, K, y[0], y[1], c, md)
    _ctrl_rhs(Cm, y[0], y[1], c, ta - tau, work, 0)
    ds = W[_Q] * y[1]
    for i in range(c.size):
        ds += W[_C + i] * work[i]
    return np.sign(ds)


@_inline
def _event(e, T, W, K, P, md, y):
    c = y[2:]
    if e == _EV_STOP:
        return y[1]
    if e == _EV_SWITCH:
        return _affine(W, y[0], 0.0, c)
    ta, tau = _applied(T, W, K, y[0], y[1], c, md)
    if e == _EV_BRK_POS:
        return ta - P[_OFF] - P[_POS] - md[_MTOL] * P[_TOLF]
    if e == _EV_BRK_NEG:
        return ta - P[_OFF] + P[_NEG] + md[_MTOL] * P[_TOLF]
    if e == _EV_LIM_POS:
        return tau - K[_TMAX]
    return tau + K[_TMAX]


@_kernel
def _loop_values(T, W, K, Cm, q, v, c, excess, out):
    """Torque with the switch held +1, held -1 and exact; the switching signal; the
    controller's right-hand side with the saturation ``excess``: into ``out`` (the checks
    against the scheme)."""
    out[0] = _command(T, W, K, q, v, c, 1.0)
    out[1] = _command(T, W, K, q, v, c, -1.0)
    out[2] = _command(T, W, K, q, v, c, 0.0)
    out[3] = _affine(W, q, 0.0, c)
    _ctrl_rhs(Cm, q, v, c, excess, out, 4)


# --------------------------------------------------------------------------- DOP853


@_inline
def _rms(x, scale):
    s = 0.0
    for i in range(x.size):
        s += (x[i] / scale[i]) ** 2
    return math.sqrt(s / x.size)


@_inline
def _initial_step(T, W, K, Cm, P, md, t0, y0, f0, t_bound, rtol, atol, y1, f1):
    """scipy's ``select_initial_step`` (Hairer's), for the error estimator of order 7."""
    n = y0.size
    length = abs(t_bound - t0)
    if length == 0.0:
        return 0.0
    scale = atol + np.abs(y0) * rtol
    d0 = _rms(y0, scale)
    d1 = _rms(f0, scale)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, length)
    for i in range(n):
        y1[i] = y0[i] + h0 * f0[i]
    _rhs(T, W, K, Cm, P, md, y1, f1)
    d2 = 0.0
    for i in range(n):
        d2 += ((f1[i] - f0[i]) / scale[i]) ** 2
    d2 = math.sqrt(d2 / n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 8.0)
    return min(100 * h0, h1, length)


@_inline
def _stage_state(Ks, s, y, h, out):
    n = y.size
    for i in range(n):
        acc = 0.0
        for j in range(s):
            acc += _A[s, j] * Ks[j, i]
        out[i] = y[i] + h * acc


@_inline
def _dense_coeffs(T, W, K, Cm, P, md, y_old, y_new, f_new, h, Ks, F, tmp):
    """The order-7 interpolant of the last step (scipy's ``Dop853DenseOutput``)."""
    n = y_old.size
    for s in range(_NS + 1, _NSX):
        _stage_state(Ks, s, y_old, h, tmp)
        _rhs(T, W, K, Cm, P, md, tmp, Ks[s])
    for i in range(n):
        dy = y_new[i] - y_old[i]
        F[0, i] = dy
        F[1, i] = h * Ks[0, i] - dy
        F[2, i] = 2 * dy - h * (f_new[i] + Ks[0, i])
        for r in range(4):
            acc = 0.0
            for j in range(_NSX):
                acc += _D[r, j] * Ks[j, i]
            F[3 + r, i] = h * acc


@_inline
def _dense_eval(F, y_old, x, out):
    for i in range(y_old.size):
        acc = 0.0
        for r in range(_NI - 1, -1, -1):
            acc += F[r, i]
            if (_NI - 1 - r) % 2 == 0:
                acc *= x
            else:
                acc *= 1.0 - x
        out[i] = acc + y_old[i]


@_inline
def _event_at(e, T, W, K, P, md, F, y_old, t_old, h, t, tmp):
    _dense_eval(F, y_old, (t - t_old) / h, tmp)
    return _event(e, T, W, K, P, md, tmp)


@_inline
def _locate(e, T, W, K, P, md, F, y_old, t_old, h, xa, xb, tmp):
    """scipy's ``brentq`` (xtol = rtol = 4 eps) on the event along the dense output."""
    xtol = rtol = 4 * _EPS
    xpre, xcur = xa, xb
    xblk = fblk = spre = scur = 0.0
    fpre = _event_at(e, T, W, K, P, md, F, y_old, t_old, h, xpre, tmp)
    fcur = _event_at(e, T, W, K, P, md, F, y_old, t_old, h, xcur, tmp)
    if fpre == 0.0:
        return xpre
    if fcur == 0.0:
        return xcur
    for _ in range(100):
        if fpre != 0.0 and fcur != 0.0 and (np.signbit(fpre) != np.signbit(fcur)):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                spre, scur = scur, stry
            else:
                spre = scur = sbis
        else:
            spre = scur = sbis
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0 else -delta)
        fcur = _event_at(e, T, W, K, P, md, F, y_old, t_old, h, xcur, tmp)
    return xcur


@_inline
def _segment(T, W, K, Cm, P, md, events, direction, y, t, t_bound, rtol, atol, t_grid, k, out):
    """One ``solve_ivp(DOP853)`` call with the mode held: from ``(t, y)`` to ``t_bound`` or
    the first event (``events[e]`` active with its ``direction``), output rows
    ``out[k:]`` filled from the dense output up to the end. ``y`` is updated in place.

    Returns ``(status, t_end, event, k)``: status 0 reached ``t_bound``, 1 an event, -1
    step size underflow."""
    n = y.size
    Ks = np.empty((_NSX, n))
    F = np.empty((_NI, n))
    y_new, f, tmp, tmp2 = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    n_ev = events.size
    g = np.empty(n_ev)
    g_new = np.empty(n_ev)
    for i in range(n_ev):
        g[i] = _event(events[i], T, W, K, P, md, y)
    _rhs(T, W, K, Cm, P, md, y, f)
    h_abs = _initial_step(T, W, K, Cm, P, md, t, y, f, t_bound, rtol, atol, tmp, tmp2)
    n_grid = t_grid.size
    while True:
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        h_abs = max(h_abs, min_step)
        rejected = False
        while True:  # one accepted step (scipy's RungeKutta._step_impl)
            if h_abs < min_step:
                return -1, t, -1, k
            t_new = t + h_abs
            if t_new - t_bound > 0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            Ks[0] = f
            for s in range(1, _NS):
                _stage_state(Ks, s, y, h, tmp)
                _rhs(T, W, K, Cm, P, md, tmp, Ks[s])
            for i in range(n):
                acc = 0.0
                for j in range(_NS):
                    acc += _B[j] * Ks[j, i]
                y_new[i] = y[i] + h * acc
            _rhs(T, W, K, Cm, P, md, y_new, Ks[_NS])
            e5 = e3 = 0.0
            for i in range(n):
                sc = atol + max(abs(y[i]), abs(y_new[i])) * rtol
                a5 = a3 = 0.0
                for j in range(_NS + 1):
                    a5 += _E5[j] * Ks[j, i]
                    a3 += _E3[j] * Ks[j, i]
                e5 += (a5 / sc) ** 2
                e3 += (a3 / sc) ** 2
            if e5 == 0.0 and e3 == 0.0:
                err = 0.0
            else:
                err = h_abs * e5 / math.sqrt((e5 + 0.01 * e3) * n)
            if err < 1:
                factor = _MAX_FACTOR if err == 0 else min(_MAX_FACTOR, _SAFETY * err ** _ERR_EXP)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            h_abs *= max(_MIN_FACTOR, _SAFETY * err ** _ERR_EXP)
            rejected = True
        finished = t_new - t_bound >= 0
        # events: a sign change over the step in the event's direction (scipy's rule)
        have_dense = False
        first, t_ev = -1, 0.0
        for i in range(n_ev):
            g_new[i] = _event(events[i], T, W, K, P, md, y_new)
            up = g[i] <= 0 and g_new[i] >= 0
            down = g[i] >= 0 and g_new[i] <= 0
            if (up and direction[i] > 0) or (down and direction[i] < 0):
                if not have_dense:
                    _dense_coeffs(T, W, K, Cm, P, md, y, y_new, Ks[_NS], h, Ks, F, tmp)
                    have_dense = True
                root = _locate(events[i], T, W, K, P, md, F, y, t, h, t, t_new, tmp)
                if first < 0 or root < t_ev:
                    first, t_ev = i, root
        t_end = t_ev if first >= 0 else t_new
        if k < n_grid and t_grid[k] <= t_end:
            if not have_dense:
                _dense_coeffs(T, W, K, Cm, P, md, y, y_new, Ks[_NS], h, Ks, F, tmp)
                have_dense = True
            while k < n_grid and t_grid[k] <= t_end:
                _dense_eval(F, y, (t_grid[k] - t) / h, out[k])
                k += 1
        if first >= 0:
            _dense_eval(F, y, (t_ev - t) / h, tmp)
            y[:] = tmp
            return 1, t_ev, events[first], k
        y[:] = y_new
        f[:] = Ks[_NS]
        t = t_new
        if finished:
            return 0, t, -1, k
        g[:] = g_new



# --------------------------------------------------------------------------- continuous loop


@_inline
def _level_time(c0, alpha, beta, level):
    """First ``t > 0`` at which ``c' = alpha c + beta`` from ``c0`` reaches ``level`` (inf:
    never). ``c - c0 = r (e^{alpha t} - 1)/alpha`` with ``r = c'(0)``: ``t = log1p((level -
    c0) alpha / r) / alpha`` (exact as ``alpha -> 0``)."""
    r = alpha * c0 + beta
    if r == 0.0:
        return math.inf
    if alpha == 0.0:
        t = (level - c0) / r
    else:
        x = (level - c0) * alpha / r
        if x <= -1.0:
            return math.inf
        t = math.log1p(x) / alpha
    return t if t > 0.0 else math.inf


@_inline
def _linear_path(c0, alpha, beta, t):
    """``c(t)`` of ``c' = alpha c + beta`` from ``c0``."""
    r = alpha * c0 + beta
    if alpha == 0.0:
        return c0 + r * t
    return c0 + r * (math.expm1(alpha * t) / alpha)


@_inline
def _stick_closed(T, K, Cm, P, md, y, t, horizon, t_grid, k, out):
    """A stick segment of a loop whose torque is affine in its one controller state (no
    compensation) in closed form: with ``q`` fixed and ``v = 0`` the state follows ``c' =
    alpha c + beta`` (the limit side held), the load is affine in ``c``, so each event is a
    level of ``c`` reached at :func:`_level_time`. Output rows filled, ``y`` updated.

    Returns ``(status, t_end, event, k)`` as :func:`_segment`."""
    q, c0 = y[0], y[2]
    t0 = T[_Q] * q + T[_1]  # the command at v = 0 is t0 + tc c
    tc = T[_C]
    base = Cm[0, _Q] * q + Cm[0, _1]
    ka = Cm[0, _C + 1]
    sat = md[_MSAT]
    if sat == 0.0:
        alpha, beta = Cm[0, _C], base
    else:  # the observer fed the limit: excess = sat tmax - (t0 + tc c)
        alpha, beta = Cm[0, _C] - ka * tc, base + ka * (sat * K[_TMAX] - t0)
    best, ev = math.inf, -1
    if tc != 0.0:
        if sat == 0.0:
            tol = md[_MTOL] * P[_TOLF]
            for e, load in ((_EV_BRK_POS, P[_POS] + tol), (_EV_BRK_NEG, -P[_NEG] - tol),
                            (_EV_LIM_POS, K[_TMAX] - P[_OFF]), (_EV_LIM_NEG, -K[_TMAX] - P[_OFF])):
                if math.isfinite(load):
                    te = _level_time(c0, alpha, beta, (load + P[_OFF] - t0) / tc)
                    if te < best:
                        best, ev = te, e
        else:
            best = _level_time(c0, alpha, beta, (sat * K[_TMAX] - t0) / tc)
            ev = _EV_LIM_POS if sat > 0 else _EV_LIM_NEG
    t_end = min(t + best, horizon)
    n_grid = t_grid.size
    while k < n_grid and t_grid[k] <= t_end:
        out[k, 0] = q
        out[k, 1] = 0.0
        out[k, 2] = _linear_path(c0, alpha, beta, t_grid[k] - t)
        k += 1
    y[1] = 0.0
    y[2] = _linear_path(c0, alpha, beta, t_end - t)
    if t + best > horizon:
        return 0, horizon, -1, k
    return 1, t_end, ev, k


@_kernel
def _run_continuous(T, W, K, Cm, P, y0, t_grid, horizon, rtol, atol, max_events, closed, out, ev_t, ev_k):
    """The reference's event loop (:func:`frictune.simulation.simulate.simulate`), compiled;
    ``closed``: stick phases of an affine loop in closed form (:func:`_stick_closed`).

    Returns ``(status, n_events, t)``: status 0 done, 1 too many events, 2 a dense switching
    sequence that widening the breakaway tolerance did not resolve, -1 step size
    underflow (at ``t``)."""
    y = y0.copy()
    work = np.empty(y.size)
    out[0] = y
    md = np.zeros(4)
    md[_MTOL] = 1.0
    md[_MSAT] = _sat_side(T, W, K, y, 0.0)
    md[_MSIG] = _sigma_from(T, W, K, Cm, y, md, work)
    md[_MSAT] = _sat_side(T, W, K, y, md[_MSIG])
    if y[1] != 0.0:
        md[_MD] = np.sign(y[1])
    else:
        md[_MD] = _rest_mode(T, W, K, P, y, md)
    t, k, ne = 0.0, 1, 0
    if md[_MD] != 0.0 and y[1] == 0.0:
        ne = _record(ev_t, ev_k, ne, 0.0, _BRK_POS if md[_MD] > 0 else _BRK_NEG)
    repeats = 0
    zq = np.zeros(_DENSE_N)  # positions at the last _DENSE_N events
    events = np.empty(6, np.int64)
    direction = np.empty(6)
    n_grid = t_grid.size
    finite_limit = math.isfinite(K[_TMAX])
    affine = closed and K[_HAS] == 0.0 and y.size == 3
    while t < horizon and k < n_grid:
        if ne > max_events:
            return 1, ne, t
        d = md[_MD]
        if d != 0.0 and y[1] * d < 0:
            # the last segment (ended by a switch) stopped just past v = 0: take the v = 0
            # event of this branch here (simulate.py says why)
            y[1] = 0.0
            md[_MD] = _rest_mode(T, W, K, P, y, md)
            d = md[_MD]
            ne = _record(ev_t, ev_k, ne, t, _STICK if d == 0.0 else _REVERSAL)
        k_start, q_start = k, y[0]
        if d == 0.0 and affine:
            status, t_end, e, k = _stick_closed(T, K, Cm, P, md, y, t, horizon, t_grid, k, out)
        else:
            m = 0
            if d == 0.0:
                events[0], direction[0] = _EV_BRK_POS, 1.0
                events[1], direction[1] = _EV_BRK_NEG, -1.0
                m = 2
            else:
                events[0], direction[0] = _EV_STOP, -d
                m = 1
            if finite_limit:
                sat = md[_MSAT]
                if sat >= 0.0:
                    events[m], direction[m] = _EV_LIM_POS, (1.0 if sat == 0.0 else -1.0)
                    m += 1
                if sat <= 0.0:
                    events[m], direction[m] = _EV_LIM_NEG, (-1.0 if sat == 0.0 else 1.0)
                    m += 1
            if md[_MSIG] != 0.0:
                events[m], direction[m] = _EV_SWITCH, -md[_MSIG]
                m += 1
            status, t_end, e, k = _segment(T, W, K, Cm, P, md, events[:m], direction[:m], y, t, horizon,
                                           rtol, atol, t_grid, k, out)
        if status < 0:
            return -1, ne, t
        if d == 0.0:
            for i in range(k_start, k):
                out[i, 0] = q_start
                out[i, 1] = 0.0
        repeats = repeats + 1 if t_end - t <= 1e-12 * (1.0 + t) else 0
        t = t_end
        if status == 0:
            break
        if e == _EV_SWITCH:
            # vhat sits on zero: stop holding a branch and let the exact sgn act
            md[_MSIG] = 0.0 if repeats >= 3 else -md[_MSIG]
            md[_MSAT] = _sat_side(T, W, K, y, md[_MSIG])  # the compensation jumps
            if d == 0.0:
                md[_MD] = _rest_mode(T, W, K, P, y, md)
            kind = _SWITCH
        elif e == _EV_STOP:
            y[1] = 0.0
            md[_MD] = _rest_mode(T, W, K, P, y, md)
            kind = _STICK if md[_MD] == 0.0 else _REVERSAL
        elif e == _EV_LIM_POS or e == _EV_LIM_NEG:
            side = 1.0 if e == _EV_LIM_POS else -1.0
            md[_MSAT] = side if md[_MSAT] == 0.0 else 0.0
            kind = _LIMIT_OFF if md[_MSAT] == 0.0 else (_LIMIT_POS if side > 0 else _LIMIT_NEG)
        else:
            md[_MD] = 1.0 if e == _EV_BRK_POS else -1.0
            kind = _BRK_POS if e == _EV_BRK_POS else _BRK_NEG
        if md[_MSIG] == 0.0 and repeats < 3:
            md[_MSIG] = _sigma_from(T, W, K, Cm, y, md, work)
        ne = _record(ev_t, ev_k, ne, t, kind)
        # a dense switching sequence: _DENSE_N mode changes within _DENSE_SPAN, the axis
        # (nearly) still: resolved as sticking with a wider breakaway tolerance, once
        slot = ne % _DENSE_N
        q_old, zq[slot] = zq[slot], y[0]
        if ne > _DENSE_N and ne <= ev_t.size and t - ev_t[ne - 1 - _DENSE_N] < _DENSE_SPAN \
                and abs(y[0] - q_old) < _DENSE_DQ:
            if md[_MTOL] > 1.0:
                return 2, ne, t
            md[_MTOL] = _DENSE_TOL
            y[1] = 0.0
            md[_MD] = _rest_mode(T, W, K, P, y, md)
            ne = _record(ev_t, ev_k, ne, t, _DENSE)
    return 0, ne, t


# --------------------------------------------------------------------------- sampled loop


@_inline
def _measure(q, res):
    return q if res == 0.0 else math.floor(q / res) * res


@_inline
def _sample_step(T, W, K, Cm, S, state, c, q, dc):
    """:meth:`frictune.model.sampling.SampledController.step`, compiled. ``S`` = (Ts, res,
    alpha, phi, delay); ``state`` = (q_prev, v_f, the delayed torques...); ``c`` updated;
    ``dc`` is work space."""
    Ts, res, alpha, phi, delay = S[0], S[1], S[2], S[3], int(S[4])
    qm = _measure(q, res)
    state[1] = velocity_estimate(qm, state[0], state[1], Ts, alpha)
    state[0] = qm
    tau = _command(T, W, K, qm, state[1], c, 0.0)
    applied = _sc.saturate(tau, K[_TMAX])
    _ctrl_rhs(Cm, qm, state[1], c, applied - tau, dc, 0)
    for i in range(c.size):
        c[i] = c[i] + phi * dc[i]
    return hold(applied, state[2:], delay)


@_kernel
def _controller_sample(T, W, K, Cm, S, state, c, q):
    """One sample of the compiled controller, called from Python (tests, :meth:`CompiledLoop.controller`)."""
    return _sample_step(T, W, K, Cm, S, state, c, q, np.empty(c.size))


@_inline
def _plant_sample(P, tau, q, v, Ts, per, n_sub, rtol, atol, qs, vs, at, t0, ev_t, ev_k, ne):
    """The exact plant over one sample of held torque (simulate.py's ``_plant_over_sample``):
    outputs into ``qs/vs[at:at+per]``. ``n_sub`` <= 0: DOP853 (unbounded friction slope).
    Returns ``(status, q, v, ne)`` (status as :func:`_run_continuous`)."""
    if rest_sample(P, tau, q, v, per, qs, vs, at):
        return 0, q, v, ne
    if n_sub > 0:
        q, v, ne = held_sample(P, tau, q, v, Ts, per, n_sub, qs, vs, at, t0, ev_t, ev_k, ne)
        return 0, q, v, ne
    # a constant torque, no controller state used, no compensation, no limit
    Th, Wh, Kh, Ch = np.zeros(_C + 1), np.zeros(_C + 1), np.zeros(_NK), np.zeros((1, _C + 2))
    Th[_1] = tau
    Kh[_TMAX] = math.inf
    grid = np.arange(per + 1) * (Ts / per)
    grid[-1] = min(grid[-1], Ts)
    seg = np.empty((per + 1, 3))
    yh = np.zeros(3)
    yh[0], yh[1] = q, v
    et, ek = np.empty(20003), np.empty(20003, np.int64)
    status, n_h, t_h = _run_continuous(Th, Wh, Kh, Ch, P, yh, grid, Ts, rtol, atol, 20000, False, seg, et, ek)
    if status != 0:
        return status, q, v, ne
    for j in range(per):
        qs[at + j] = seg[j, 0]
        vs[at + j] = seg[j, 1]
    for i in range(n_h):
        ne = _record(ev_t, ev_k, ne, t0 + et[i], ek[i])
    return 0, seg[per, 0], seg[per, 1], ne


@_inline
def _held_outputs(taus, cs, k, per, tau, c):
    """Sample ``k``'s held torque and controller state at its ``per`` output points."""
    for j in range(k * per, (k + 1) * per):
        taus[j] = tau
        for i in range(c.size):
            cs[j, i] = c[i]


@_inline
def _fill(qs, vs, taus, cs, k, per, q, tau, c):
    for j in range(k * per, (k + 1) * per):
        qs[j] = q
        vs[j] = 0.0
    _held_outputs(taus, cs, k, per, tau, c)


@_inline
def _fast_forward(T, W, K, Cm, P, S, state, c, c_old, q, tau, k, n_samples, per, qs, vs, taus, cs):
    """At rest after sample ``k - 1`` (``v = 0``, the reading unchanged): the samples from
    ``k`` on that can be written without stepping. Returns the next sample to step.

    - stationary (the state and every delayed torque unchanged, the load inside the
      friction band): every remaining sample is this one;
    - a loop whose command is affine in its one state (no compensation), no velocity left
      in the filter: ``c[j+1] = (1 + a) c[j] + s`` in closed form (``expm1``/``log1p``:
      Indri's ``a`` is 0 up to the probe's rounding), the first sample whose command
      leaves the band (or reaches the limit) from a logarithm; written up to two samples
      before it."""
    delay = int(S[4])
    res, phi = S[1], S[3]
    if state[0] != _measure(q, res) or state[1] != 0.0:
        return k
    band_ok = breakaway(tau - P[_OFF], P[_POS], P[_NEG], 1.0) == 0.0
    for i in range(delay):
        band_ok = band_ok and breakaway(state[2 + i] - P[_OFF], P[_POS], P[_NEG], 1.0) == 0.0
    if not band_ok:
        return k
    same = True
    for i in range(c.size):
        same = same and c[i] == c_old[i]
    for i in range(delay):
        same = same and state[2 + i] == tau
    if same:
        for kk in range(k, n_samples):
            _fill(qs, vs, taus, cs, kk, per, q, tau, c)
        return n_samples
    if K[_HAS] != 0.0 or c.size != 1:
        return k
    qm = state[0]
    t0, tc = T[_Q] * qm + T[_1], T[_C]  # the command, v_f = 0
    # c[j+1] = (1 + a) c[j] + s: c[j] = c0 + r0 G(j), G(j) = ((1 + a)^j - 1)/a (j as a -> 0)
    a = phi * Cm[0, _C]
    s = phi * (Cm[0, _Q] * qm + Cm[0, _1])
    c0 = c[0]
    r0 = a * c0 + s
    if tc == 0.0 or r0 == 0.0 or not (a > -1.0) or abs(t0 + tc * c0) > K[_TMAX] \
            or breakaway(t0 + tc * c0 - P[_OFF], P[_POS], P[_NEG], 1.0) != 0.0:
        return k  # (the next command already leaves the band: step it)
    la = math.log1p(a)
    # the first sample j >= 0 whose command reaches a level (breakaway, limit)
    first = math.inf
    tol = P[_TOLF]
    for load in (P[_POS] + tol, -P[_NEG] - tol, K[_TMAX] - P[_OFF], -K[_TMAX] - P[_OFF]):
        if not math.isfinite(load):
            continue
        x = ((load + P[_OFF] - t0) / tc - c0) / r0  # G(j) at the level
        if a == 0.0:
            j = x
        else:
            y = a * x
            j = math.log1p(y) / la if y > -1.0 else math.inf
        if j > 0.0 and j < first:
            first = j
    n_jump = n_samples - k if first == math.inf else min(int(first) - 2, n_samples - k)
    if n_jump < 1:
        return k
    for m in range(n_jump):
        cm = c0 + r0 * (m if a == 0.0 else math.expm1(m * la) / a)
        out = hold(t0 + tc * cm, state[2:], delay)
        c[0] = c0 + r0 * ((m + 1) if a == 0.0 else math.expm1((m + 1) * la) / a)
        _fill(qs, vs, taus, cs, k + m, per, q, out, c)
    return k + n_jump


@_kernel
def _run_sampled(T, W, K, Cm, P, S, c0, q0, v0, n_samples, per, n_sub, rtol, atol, jump, qs, vs, taus, cs,
                 ev_t, ev_k):
    """The reference's sampled loop, compiled; ``jump``: rest phases advanced by
    :func:`_fast_forward`. Returns ``(status, n_events, t)``."""
    c = c0.copy()
    delay = int(S[4])
    state = np.zeros(2 + delay)
    state[0] = _measure(q0, S[1])
    q, v, ne, tau, Ts = q0, v0, 0, 0.0, S[0]
    dc, c_old = np.empty(c.size), np.empty(c.size)
    k = 0
    while k < n_samples:
        c_old[:] = c
        tau = _sample_step(T, W, K, Cm, S, state, c, q, dc)
        q_start = q
        status, q, v, ne = _plant_sample(P, tau, q, v, Ts, per, n_sub, rtol, atol, qs, vs, k * per, k * Ts,
                                         ev_t, ev_k, ne)
        if status != 0:
            return status, ne, k * Ts
        _held_outputs(taus, cs, k, per, tau, c)
        k += 1
        if jump and v == 0.0 and q == q_start and k < n_samples:
            k = _fast_forward(T, W, K, Cm, P, S, state, c, c_old, q, tau, k, n_samples, per, qs, vs, taus, cs)
            if k == n_samples:
                tau = taus[n_samples * per - 1]
    end = n_samples * per
    qs[end], vs[end], taus[end] = q, v, tau
    for i in range(c.size):
        cs[end, i] = c[i]
    return 0, ne, n_samples * Ts


@_kernel
def _run_sampled_two_mass(T, W, K, Cm, P, S, c0, x0, n_samples, per, n_sub, jump, qs, vs, taus, cs, ev_t, ev_k):
    """The sampled loop on the two-mass axis (:func:`frictune.simulation.held.two_mass_sample`
    per sample, the controller reading the encoder where ``P`` says). ``jump`` (encoder on
    the motor): a stuck motor's rest phases advanced by :func:`_fast_forward` on the band
    narrowed by the bound on the load's swing (:func:`frictune.simulation.held.two_mass_bound`),
    the swing itself in closed form. Returns ``(status, n_events, t)``."""
    c = c0.copy()
    x = x0.copy()
    enc = P[_hd.ENC] != 0.0
    delay = int(S[4])
    state = np.zeros(2 + delay)
    state[0] = _measure(x[2] if enc else x[0], S[1])
    ne, tau, Ts = 0, 0.0, S[0]
    dc, c_old = np.empty(c.size), np.empty(c.size)
    narrow = P.copy()
    k = 0
    while k < n_samples:
        c_old[:] = c
        tau = _sample_step(T, W, K, Cm, S, state, c, x[2] if enc else x[0], dc)
        q_start = x[0]
        status, ne = two_mass_sample(P, tau, x, Ts, per, n_sub, qs, vs, k * per, k * Ts, ev_t, ev_k, ne)
        if status != 0:
            return status, ne, k * Ts
        _held_outputs(taus, cs, k, per, tau, c)
        k += 1
        if jump and not enc and x[1] == 0.0 and x[0] == q_start and k < n_samples:
            # the net load stays inside the band narrowed by the swing's bound: the rigid rule
            B = _hd.two_mass_bound(P, x[0], x[2], x[3])
            if B < P[_POS] and B < P[_NEG]:
                narrow[_POS], narrow[_NEG] = P[_POS] - B, P[_NEG] - B
                k0 = k
                k = _fast_forward(T, W, K, Cm, narrow, S, state, c, c_old, x[0], tau, k, n_samples, per, qs, vs,
                                  taus, cs)
                if k > k0:
                    e, de = _hd.two_mass_swing(P, x[2] - x[0], x[3], (k - k0) * Ts)
                    x[2], x[3] = x[0] + e, de
                    tau = taus[k * per - 1]
    end = n_samples * per
    qs[end], vs[end], taus[end] = (x[2] if enc else x[0]), x[1], tau
    for i in range(c.size):
        cs[end, i] = c[i]
    return 0, ne, n_samples * Ts


@_kernel
def _run_sampled_lugre(T, W, K, Cm, P, S, c0, y0, n_samples, per, qs, vs, taus, cs, ev_t, ev_k):
    """The sampled loop with LuGre presliding (:func:`frictune.simulation.held.lugre_sample`
    per sample). Returns ``(status, n_events, t)``."""
    c = c0.copy()
    y = y0.copy()
    n = y.size
    enc = 3 if P[_hd.TWO] != 0.0 and P[_hd.ENC] != 0.0 else 0
    delay = int(S[4])
    state = np.zeros(2 + delay)
    state[0] = _measure(y[enc], S[1])
    ne, tau, Ts = 0, 0.0, S[0]
    dc = np.empty(c.size)
    Wk, M, piv, hs = np.empty((9, n)), np.empty((n, n)), np.empty(n, np.int64), np.zeros(1)
    for k in range(n_samples):
        tau = _sample_step(T, W, K, Cm, S, state, c, y[enc], dc)
        status, ne = lugre_sample(P, tau, y, hs, Ts, per, qs, vs, k * per, k * Ts, ev_t, ev_k, ne, Wk, M, piv)
        if status != 0:
            return status, ne, k * Ts
        _held_outputs(taus, cs, k, per, tau, c)
    end = n_samples * per
    qs[end], vs[end], taus[end] = y[enc], y[1], tau
    for i in range(c.size):
        cs[end, i] = c[i]
    return 0, ne, n_samples * Ts


@_kernel
def _run_held(P, tau, Ts, q0, v0, per, n_sub, rtol, atol, qs, vs, ev_t, ev_k):
    """Open loop under a held torque sequence (:func:`frictune.simulation.simulate.simulate_held`)."""
    q, v, ne = q0, v0, 0
    for k in range(tau.size):
        status, q, v, ne = _plant_sample(P, tau[k], q, v, Ts, per, n_sub, rtol, atol, qs, vs, k * per, k * Ts,
                                         ev_t, ev_k, ne)
        if status != 0:
            return status, ne, k * Ts
    qs[tau.size * per], vs[tau.size * per] = q, v
    return 0, ne, tau.size * Ts


# --------------------------------------------------------------------------- Python side


def _probe(fn, n: int) -> np.ndarray:
    """Affine coefficients ``[q, v, 1, c...]`` of ``fn(q, v, c)``: exact differences at unit
    vectors (the loop is affine, so no finite-difference error)."""
    base = float(fn(0.0, 0.0, (0.0,) * n))
    row = np.empty(_C + n)
    row[_Q] = float(fn(1.0, 0.0, (0.0,) * n)) - base
    row[_V] = float(fn(0.0, 1.0, (0.0,) * n)) - base
    row[_1] = base
    for i in range(n):
        row[_C + i] = float(fn(0.0, 0.0, tuple(1.0 if j == i else 0.0 for j in range(n)))) - base
    return row


def _plant(plant) -> np.ndarray:
    try:
        return plant_array(plant)
    except TypeError:
        raise NotCompilable("the compiled engine simulates one plant (scalar J and friction)") from None


def _with_events(run, cap: int = 1024):
    """Call ``run(ev_t, ev_k)`` (a kernel that counts events past its arrays' capacity) until
    every event fits; returns the kernel's ``(status, n, t)`` and the events."""
    while True:
        ev_t, ev_k = np.empty(cap), np.empty(cap, np.int64)
        status, ne, t = run(ev_t, ev_k)
        if ne <= cap or status != 0:
            return status, t, [(float(ev_t[i]), EVENT_KINDS[ev_k[i]]) for i in range(min(ne, cap))]
        cap = ne


stop_reason = _hd.stop_reason


class CompiledLoop:
    """A closed loop (scheme with its gains on a plant, one target) as the engine's arrays.

    Checked against the scheme's own equations at random points when built.

    Parameters
    ----------
    sch : Scheme
        The scheme, already :meth:`~frictune.model.schemes.Scheme.for_plant`.
    plant : Plant
        Scalar inertia and friction.
    qr : float
        Target position [rad].

    Raises
    ------
    NotCompilable
        When the loop is not affine plus the scheme's described compensation.
    """

    def __init__(self, sch, plant, qr: float):
        self.P = _plant(plant)
        self.sch, self.qr, self.n = sch, float(qr), sch.n_ctrl
        comp = sch.compensation()
        aff = sch if comp is None else comp.affine
        n = self.n
        K = np.zeros(_NK)
        try:
            self.T = _probe(lambda q, v, c: aff.torque(q, v, c, qr), n)
            zero = (0.0,) * n
            rows = []
            for i in range(n):
                row = _probe(lambda q, v, c, i=i: aff.controller_rhs(q, v, c, qr)[i], n)
                ka = float(aff.controller_rhs(0.0, 0.0, zero, qr, excess=1.0)[i]) - row[_1]
                rows.append(np.append(row, ka))  # the coefficient of the saturation excess last
            self.Cm = np.array(rows)
            self.W = np.zeros(_C + n)
            if comp is not None:
                self.W = _probe(lambda q, v, c: sch.switching_signal(q, c), n)
                K[_HAS], K[_SCALE], K[_BAND] = 1.0, comp.scale, comp.standstill
                K[_SWITCHES] = 1.0 if (sch.switches and comp.standstill == 0.0) else 0.0
                K[_KPOS:_KPOS + 5], K[_KNEG:_KNEG + 5] = (_hd.side_array(comp.friction.positive),
                                                         _hd.side_array(comp.friction.negative))
            K[_TMAX] = float(getattr(sch, "tau_max", math.inf))
        except TypeError:
            raise NotCompilable("the compiled engine simulates scalar gains") from None
        self.K = K
        self._check()

    def _check(self, n_points: int = 4) -> None:
        """The compiled loop reproduces the scheme's torque (switch held +-1 and exact
        sign), switching signal and controller (with a saturation excess) at random points."""
        rng = np.random.default_rng(0)
        sch, qr, n = self.sch, self.qr, self.n
        got = np.empty(4 + n)
        for _ in range(n_points):
            q, v, excess = rng.normal(scale=2.0, size=3)
            c = rng.normal(scale=5.0, size=n)
            ct = tuple(float(x) for x in c)
            _loop_values(self.T, self.W, self.K, self.Cm, q, v, c, excess, got)
            ref = [float(sch.torque(q, v, ct, qr, switch=s)) for s in (1.0, -1.0, None)]
            w = sch.switching_signal(q, ct)
            ref.append(got[3] if w is None else float(w))
            ref += [float(x) for x in sch.controller_rhs(q, v, ct, qr, excess=excess)]
            ref = np.array(ref)
            bad = ~(np.abs(got - ref) <= 1e-9 * (1.0 + np.abs(ref)))
            if bad.any():
                what = ["torque (switch +1)", "torque (switch -1)", "torque", "switching signal"] + \
                    [f"controller_rhs[{i}]" for i in range(n)]
                raise NotCompilable(f"{sch.name}: {what[int(np.argmax(bad))]} is not affine in (q, v, c) plus the "
                                    "described compensation")

    @property
    def switches(self) -> bool:
        """Whether the torque switches on the sign of the switching signal (events)."""
        return bool(self.K[_SWITCHES])

    def _sampled_constants(self, sampling, q0):
        from ..model.sampling import SampledController

        ref = SampledController(self.sch, sampling, q0, self.qr)  # its initial state and constants
        S = np.array([sampling.Ts, sampling.step, ref.alpha, float(ref.phi), float(sampling.delay)])
        return S, np.array([float(x) for x in ref.c]), float(ref.q_prev)

    def controller(self, sampling, q0: float):
        """The compiled :class:`~frictune.model.sampling.SampledController`: a function
        ``sample(q) -> tau``, one call per sample."""
        S, c, q_prev = self._sampled_constants(sampling, q0)
        state = np.zeros(2 + sampling.delay)
        state[0] = q_prev

        def sample(q):
            return _controller_sample(self.T, self.W, self.K, self.Cm, S, state, c, float(q))

        return sample

    def run_continuous(self, y0, t_grid, horizon, rtol, atol, max_events, closed: bool = True):
        """The continuous loop on ``t_grid``: output rows ``(q, v, c...)``, the events and why
        it stopped early (None; the rows after a stop are NaN)."""
        out = np.empty((t_grid.size, 2 + self.n))
        args = (self.T, self.W, self.K, self.Cm, self.P, np.asarray(y0, float), t_grid, float(horizon),
                float(rtol), float(atol), int(max_events), bool(closed), out)
        status, t, events = _with_events(lambda et, ek: _run_continuous(*args, et, ek), cap=int(max_events) + 3)
        stopped = stop_reason(status, t, max_events)
        if stopped:
            out[np.searchsorted(t_grid, t, side="right"):] = np.nan
        return out, events, stopped

    def _sampled_outputs(self, sampling, n_samples, per, run, max_events, cap=1024):
        """A sampled kernel's outputs ``q, v, tau, c`` (``per`` points per sample and the end),
        filled by ``run(qs, vs, taus, cs, ev_t, ev_k)``, NaN after an early stop; the events
        and why it stopped (None)."""
        size = n_samples * per + 1
        qs, vs, taus, cs = np.empty(size), np.empty(size), np.empty(size), np.empty((size, self.n))
        status, t, events = _with_events(lambda et, ek: run(qs, vs, taus, cs, et, ek), cap=cap)
        stopped = stop_reason(status, t, max_events)
        if stopped:
            k = int(round(t / sampling.Ts)) * per
            for a in (qs, vs, taus, cs):
                a[k:] = np.nan
        return qs, vs, taus, cs, events, stopped

    def run_sampled(self, sampling, q0, v0, n_samples, per, n_sub, rtol, atol, jump: bool = True):
        """The sampled loop: ``q, v, tau, c`` at ``per`` points per sample (and the end), the
        events and why it stopped early (None)."""
        S, c0, _ = self._sampled_constants(sampling, q0)
        args = (self.T, self.W, self.K, self.Cm, self.P, S, c0, float(q0), float(v0), int(n_samples), int(per),
                int(n_sub or 0), float(rtol), float(atol), bool(jump))
        return self._sampled_outputs(sampling, n_samples, per, lambda *out: _run_sampled(*args, *out), 20000)

    def run_sampled_two_mass(self, sampling, P, q0, v0, n_samples, per, n_sub, jump: bool = True):
        """The sampled loop on the two-mass axis ``P``
        (:func:`frictune.simulation.held.two_mass_array`), both masses starting at ``q0``
        with speed ``v0``: as :meth:`run_sampled` (``q`` the encoder's, ``v`` the motor's)."""
        S, c0, _ = self._sampled_constants(sampling, q0)
        x0 = np.array([q0, v0, q0, v0], float)
        args = (self.T, self.W, self.K, self.Cm, np.asarray(P, float), S, c0, x0, int(n_samples), int(per),
                int(n_sub), bool(jump))
        return self._sampled_outputs(sampling, n_samples, per, lambda *out: _run_sampled_two_mass(*args, *out),
                                     _hd.TWO_MASS_MAX_EVENTS, cap=1 << 14)

    def run_sampled_lugre(self, sampling, P, q0, v0, n_samples, per):
        """The sampled loop with LuGre presliding ``P`` (:func:`frictune.simulation.held.lugre_array`),
        starting at ``q0`` with speed ``v0``: as :meth:`run_sampled` (``q`` the encoder's,
        ``v`` the motor's)."""
        S, c0, _ = self._sampled_constants(sampling, q0)
        args = (self.T, self.W, self.K, self.Cm, np.asarray(P, float), S, c0, _hd.lugre_state(P, q0, v0),
                int(n_samples), int(per))
        return self._sampled_outputs(sampling, n_samples, per, lambda *out: _run_sampled_lugre(*args, *out), 0)


def run_held(plant, tau, Ts, q0, v0, per, n_sub, rtol, atol):
    """Open loop under held torques ``tau`` (one per sample): ``q, v`` and the events."""
    size = tau.size * per + 1
    qs, vs = np.empty(size), np.empty(size)
    args = (_plant(plant), np.asarray(tau, float), float(Ts), float(q0), float(v0), int(per), int(n_sub or 0),
            float(rtol), float(atol), qs, vs)
    status, t, events = _with_events(lambda et, ek: _run_held(*args, et, ek))
    stopped = stop_reason(status, t, 20000)
    if stopped:
        raise RuntimeError(stopped)
    return qs, vs, events


def compile_loop(sch, plant, qr: float) -> CompiledLoop:
    """The engine's form of ``sch`` (already :meth:`~frictune.model.schemes.Scheme.for_plant`)
    on ``plant`` with target ``qr``; raises :class:`NotCompilable` when it has none."""
    return CompiledLoop(sch, plant, qr)


def _refresh_cache() -> None:
    """Drop the on-disk compiled code when what it froze in has changed.

    numba keys its cache on this file alone, but the kernels also compile the functions of
    model/friction.py, model/schemes.py, model/sampling.py and simulation/held.py and the
    tableau of dop853.py: a fingerprint of those sources is kept beside the cache, and a
    change flushes the cache (recompiled on the next call). The cache is in the user's folder
    (:mod:`.cache`); without a writable one there is nothing to refresh."""
    if not _CACHE.enabled:
        return
    kernels = (_run_continuous, _run_sampled, _run_sampled_two_mass, _run_sampled_lugre, _run_held, _controller_sample,
               _loop_values)
    frozen = (_fr._exp, stribeck_curve, sliding_branch, axis_acceleration, _sc.saturate, velocity_estimate, hold,
              _hd.breakaway, _hd.record, _hd.illinois, _hd.held_acceleration, _hd.rk4, _hd.held_sample, _hd.rest_sample,
              _rs.shaft_torque, _hd.two_mass_net_load, _hd.two_mass_bound, _hd.two_mass_swing, _hd.two_mass_stays,
              _hd.two_mass_deriv, _hd.two_mass_rk4, _hd.two_mass_event,
              _hd.two_mass_sample, _lg.bristle_rate, _lg.bristle_torque, _hd.lugre_rhs, _hd.lu_factor, _hd.lu_solve,
              _hd.lugre_step, _hd.lugre_dense, _hd.lugre_sample)
    try:
        parts = [inspect.getsource(f) for f in frozen]
    except (OSError, TypeError):  # no sources (a frozen install): nothing to compare, nothing cached either
        return
    parts += [repr(_hd.BREAKAWAY_HYSTERESIS)] + [repr(a.tolist()) for a in (_A, _B, _E3, _E5, _D)]
    fingerprint = hashlib.sha256("\n".join(parts).encode()).hexdigest()
    try:
        path = os.path.join(_run_continuous._cache.cache_path, "engine.dependencies")
        with open(path) as fh:
            if fh.read() == fingerprint:
                return
    except (AttributeError, OSError):
        pass
    try:
        for k in kernels:
            k._cache.flush()
        with open(path, "w") as fh:
            fh.write(fingerprint)
    except (AttributeError, OSError, NameError):  # no writable cache: numba compiles in memory
        pass


_refresh_cache()
