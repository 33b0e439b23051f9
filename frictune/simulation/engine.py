"""Compiled event-driven engine (numba) behind :func:`frictune.simulation.simulate.simulate`.

The algorithm is the reference's (:mod:`frictune.simulation.simulate`, scipy ``solve_ivp``) step for
step, compiled: the same DOP853 pair and step-size control (:mod:`frictune.simulation.dop853`), the
same event functions, detection (a sign change over an accepted step, in the event's
direction) and location (Brent's method on the dense output), the same mode logic (stick,
slip per direction, Mallon's held sign of ``vhat``), and for a drive the same sampled
controller and held-torque RK4 pieces. Results agree with the reference to the
integrator's tolerance (tests/test_engine.py).

Nothing is retyped: the closed loop comes from the scheme objects. Both schemes are affine
in ``(q, v, c)`` except one term, ``scale * g_d(|w|) * s(w)`` (:meth:`Scheme.compensation
<frictune.model.schemes.Scheme.compensation>`). The affine parts are probed exactly (the
difference at unit vectors, as :func:`frictune.model.sampling.linear_matrix` does) and checked
against the scheme's own equations at random points; the friction functions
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
from ..model import schemes as _sc
from . import dop853 as _tab
from . import simulate as _sim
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
breakaway = _inline(_sim._breakaway)

#: event kinds, by the codes the kernels record
EVENT_KINDS = ("breakaway+", "breakaway-", "stick", "reversal", "switch")
_BRK_POS, _BRK_NEG, _STICK, _REVERSAL, _SWITCH = range(5)
#: event functions of a segment (the reference's order)
_EV_BRK_POS, _EV_BRK_NEG, _EV_STOP, _EV_SWITCH = range(4)

# plant parameters P: J, offset, breakaway tolerance, then (Fs, Fc, vs, beta, B) per side
_J, _OFF, _TOLF, _POS, _NEG = 0, 1, 2, 3, 8
# compensation parameters K: present, scale, standstill band, switches (events), model sides
_HAS, _SCALE, _BAND, _SWITCHES, _KPOS, _KNEG = 0, 1, 2, 3, 4, 9
# affine rows (torque T, switching signal W, controller rows C): q, v, constant, then c
_Q, _V, _1, _C = 0, 1, 2, 3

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
def _side_branch(v, sign, S, at):
    """``sign g(|v|) + B v`` of the side of parameter array ``S`` starting at ``at``."""
    return sliding_branch(v, sign, S[at], S[at + 1], S[at + 2], S[at + 3], S[at + 4])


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
def _torque(T, W, K, q, v, c, sigma):
    return _affine(T, q, v, c) + _compensation(W, K, q, c, sigma)


@_inline
def _ctrl_rhs(Cm, q, v, c, out, at):
    for i in range(c.size):
        out[at + i] = _affine(Cm[i], q, v, c)


@_inline
def _rhs(T, W, K, Cm, P, d, sigma, y, out):
    """Right-hand side of one mode: ``d`` = 0 stick, +-1 slip on that branch."""
    c = y[2:]
    if d == 0.0:
        out[0] = 0.0
        out[1] = 0.0
        _ctrl_rhs(Cm, y[0], 0.0, c, out, 2)
        return
    tau = _torque(T, W, K, y[0], y[1], c, sigma)
    at = _POS if d > 0 else _NEG
    out[0] = y[1]
    out[1] = axis_acceleration(tau, _side_branch(y[1], d, P, at), P[_OFF], P[_J])
    _ctrl_rhs(Cm, y[0], y[1], c, out, 2)


@_inline
def _rest_mode(T, W, K, P, y, sigma):
    """Where the mass at rest goes under the load at ``y`` (with v = 0): +1, -1 or 0."""
    load = _torque(T, W, K, y[0], 0.0, y[2:], sigma) - P[_OFF]
    return breakaway(load, P[_POS], P[_NEG])


@_inline
def _sigma_from(T, W, K, Cm, y, work):
    """Sign of the switching signal, or of its rate when it is exactly zero (0: none)."""
    if K[_HAS] == 0.0 or K[_SWITCHES] == 0.0:
        return 0.0
    c = y[2:]
    s = _affine(W, y[0], 0.0, c)
    if s != 0.0:
        return np.sign(s)
    _ctrl_rhs(Cm, y[0], y[1], c, work, 0)
    ds = W[_Q] * y[1]
    for i in range(c.size):
        ds += W[_C + i] * work[i]
    return np.sign(ds)


@_inline
def _event(e, T, W, K, P, sigma, y):
    c = y[2:]
    if e == _EV_BRK_POS:
        return _torque(T, W, K, y[0], y[1], c, sigma) - P[_OFF] - P[_POS] - P[_TOLF]
    if e == _EV_BRK_NEG:
        return _torque(T, W, K, y[0], y[1], c, sigma) - P[_OFF] + P[_NEG] + P[_TOLF]
    if e == _EV_STOP:
        return y[1]
    return _affine(W, y[0], 0.0, c)


@_kernel
def _loop_values(T, W, K, Cm, q, v, c, out):
    """Torque with the switch held +1, held -1 and exact; the switching signal; the
    controller's right-hand side: into ``out`` (the checks against the scheme)."""
    out[0] = _torque(T, W, K, q, v, c, 1.0)
    out[1] = _torque(T, W, K, q, v, c, -1.0)
    out[2] = _torque(T, W, K, q, v, c, 0.0)
    out[3] = _affine(W, q, 0.0, c)
    _ctrl_rhs(Cm, q, v, c, out, 4)


# --------------------------------------------------------------------------- DOP853


@_inline
def _rms(x, scale):
    s = 0.0
    for i in range(x.size):
        s += (x[i] / scale[i]) ** 2
    return math.sqrt(s / x.size)


@_inline
def _initial_step(T, W, K, Cm, P, d, sigma, t0, y0, f0, t_bound, rtol, atol, y1, f1):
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
    _rhs(T, W, K, Cm, P, d, sigma, y1, f1)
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
def _dense_coeffs(T, W, K, Cm, P, d, sigma, y_old, y_new, f_new, h, Ks, F, tmp):
    """The order-7 interpolant of the last step (scipy's ``Dop853DenseOutput``)."""
    n = y_old.size
    for s in range(_NS + 1, _NSX):
        _stage_state(Ks, s, y_old, h, tmp)
        _rhs(T, W, K, Cm, P, d, sigma, tmp, Ks[s])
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
def _event_at(e, T, W, K, P, sigma, F, y_old, t_old, h, t, tmp):
    _dense_eval(F, y_old, (t - t_old) / h, tmp)
    return _event(e, T, W, K, P, sigma, tmp)


@_inline
def _locate(e, T, W, K, P, sigma, F, y_old, t_old, h, xa, xb, tmp):
    """scipy's ``brentq`` (xtol = rtol = 4 eps) on the event along the dense output."""
    xtol = rtol = 4 * _EPS
    xpre, xcur = xa, xb
    xblk = fblk = spre = scur = 0.0
    fpre = _event_at(e, T, W, K, P, sigma, F, y_old, t_old, h, xpre, tmp)
    fcur = _event_at(e, T, W, K, P, sigma, F, y_old, t_old, h, xcur, tmp)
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
        fcur = _event_at(e, T, W, K, P, sigma, F, y_old, t_old, h, xcur, tmp)
    return xcur


@_inline
def _segment(T, W, K, Cm, P, d, sigma, events, direction, y, t, t_bound, rtol, atol, t_grid, k, out):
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
        g[i] = _event(events[i], T, W, K, P, sigma, y)
    _rhs(T, W, K, Cm, P, d, sigma, y, f)
    h_abs = _initial_step(T, W, K, Cm, P, d, sigma, t, y, f, t_bound, rtol, atol, tmp, tmp2)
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
                _rhs(T, W, K, Cm, P, d, sigma, tmp, Ks[s])
            for i in range(n):
                acc = 0.0
                for j in range(_NS):
                    acc += _B[j] * Ks[j, i]
                y_new[i] = y[i] + h * acc
            _rhs(T, W, K, Cm, P, d, sigma, y_new, Ks[_NS])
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
            g_new[i] = _event(events[i], T, W, K, P, sigma, y_new)
            up = g[i] <= 0 and g_new[i] >= 0
            down = g[i] >= 0 and g_new[i] <= 0
            if (up and direction[i] > 0) or (down and direction[i] < 0):
                if not have_dense:
                    _dense_coeffs(T, W, K, Cm, P, d, sigma, y, y_new, Ks[_NS], h, Ks, F, tmp)
                    have_dense = True
                root = _locate(events[i], T, W, K, P, sigma, F, y, t, h, t, t_new, tmp)
                if first < 0 or root < t_ev:
                    first, t_ev = i, root
        t_end = t_ev if first >= 0 else t_new
        if k < n_grid and t_grid[k] <= t_end:
            if not have_dense:
                _dense_coeffs(T, W, K, Cm, P, d, sigma, y, y_new, Ks[_NS], h, Ks, F, tmp)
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


@_inline
def _record(ev_t, ev_k, ne, t, kind):
    if ne < ev_t.size:
        ev_t[ne] = t
        ev_k[ne] = kind
    return ne + 1


@_kernel
def _run_continuous(T, W, K, Cm, P, y0, t_grid, horizon, rtol, atol, max_events, out, ev_t, ev_k):
    """The reference's event loop (:func:`frictune.simulation.simulate.simulate`), compiled.

    Returns ``(status, n_events, t)``: status 0 done, 1 too many events, -1 step size
    underflow (at ``t``)."""
    y = y0.copy()
    work = np.empty(y.size)
    out[0] = y
    sigma = _sigma_from(T, W, K, Cm, y, work)
    if y[1] != 0.0:
        d = np.sign(y[1])
    else:
        d = _rest_mode(T, W, K, P, y, sigma)
    t, k, ne = 0.0, 1, 0
    if d != 0.0 and y[1] == 0.0:
        ne = _record(ev_t, ev_k, ne, 0.0, _BRK_POS if d > 0 else _BRK_NEG)
    repeats = 0
    events = np.empty(3, np.int64)
    direction = np.empty(3)
    n_grid = t_grid.size
    while t < horizon and k < n_grid:
        if ne > max_events:
            return 1, ne, t
        if d != 0.0 and y[1] * d < 0:
            # the last segment (ended by a switch) stopped just past v = 0: take the v = 0
            # event of this branch here (simulate.py says why)
            y[1] = 0.0
            d = _rest_mode(T, W, K, P, y, sigma)
            ne = _record(ev_t, ev_k, ne, t, _STICK if d == 0.0 else _REVERSAL)
        m = 0
        if d == 0.0:
            events[0], direction[0] = _EV_BRK_POS, 1.0
            events[1], direction[1] = _EV_BRK_NEG, -1.0
            m = 2
        else:
            events[0], direction[0] = _EV_STOP, -d
            m = 1
        if sigma != 0.0:
            events[m], direction[m] = _EV_SWITCH, -sigma
            m += 1
        q_start, k_start = y[0], k
        status, t_end, e, k = _segment(T, W, K, Cm, P, d, sigma, events[:m], direction[:m], y, t, horizon,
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
            sigma = 0.0 if repeats >= 3 else -sigma
            if d == 0.0:
                d = _rest_mode(T, W, K, P, y, sigma)
            kind = _SWITCH
        elif e == _EV_STOP:
            y[1] = 0.0
            d = _rest_mode(T, W, K, P, y, sigma)
            kind = _STICK if d == 0.0 else _REVERSAL
        else:
            d = 1.0 if e == _EV_BRK_POS else -1.0
            kind = _BRK_POS if e == _EV_BRK_POS else _BRK_NEG
        if sigma == 0.0 and repeats < 3:
            sigma = _sigma_from(T, W, K, Cm, y, work)
        ne = _record(ev_t, ev_k, ne, t, kind)
    return 0, ne, t


# --------------------------------------------------------------------------- sampled loop


@_inline
def _held_acc(tau, v, d, P):
    return axis_acceleration(tau, _side_branch(v, d, P, _POS if d > 0 else _NEG), P[_OFF], P[_J])


@_inline
def _rk4(tau, d, P, q0, v0, hh):
    k1 = _held_acc(tau, v0, d, P)
    k2 = _held_acc(tau, v0 + 0.5 * hh * k1, d, P)
    k3 = _held_acc(tau, v0 + 0.5 * hh * k2, d, P)
    k4 = _held_acc(tau, v0 + hh * k3, d, P)
    return q0 + hh * (v0 + hh * (k1 + k2 + k3) / 6.0), v0 + hh * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0


@_inline
def _held_sample(P, tau, q, v, Ts, per, n_sub, qs, vs, at, t0, ev_t, ev_k, ne):
    """:func:`frictune.simulation.simulate._held_sample`, compiled: outputs into ``qs/vs[at:at+per]``,
    events recorded at ``t0 +`` their time. Returns ``(q, v, ne)``."""
    rest = breakaway(tau - P[_OFF], P[_POS], P[_NEG])
    dt_out = Ts / per
    h = dt_out / n_sub
    t = 0.0
    d = 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)
    for j in range(per):
        qs[at + j] = q
        vs[at + j] = v
        t_end = (j + 1) * dt_out
        while t < t_end - 1e-15 * Ts:
            if d == 0.0:
                if rest == 0.0:
                    t = t_end
                    break
                d = rest
                ne = _record(ev_t, ev_k, ne, t0 + t, _BRK_POS if d > 0 else _BRK_NEG)
            hh = min(h, t_end - t)
            q1, v1 = _rk4(tau, d, P, q, v, hh)
            if v1 * d > 0:
                q, v, t = q1, v1, t + hh
                continue
            # v reaches 0 inside this step: regula falsi (Illinois) on the step length
            a, b, va, vb = 0.0, hh, v, v1
            side = 0
            c = qc = 0.0
            for _ in range(60):
                c = b - vb * (b - a) / (vb - va) if vb != va else 0.5 * (a + b)
                qc, vc = _rk4(tau, d, P, q, v, c)
                if abs(vc) <= 1e-13 * (1.0 + abs(v)) or b - a <= 1e-15 * Ts:
                    break
                if vc * d > 0:
                    a, va = c, vc
                    if side == -1:
                        vb *= 0.5
                    side = -1
                else:
                    b, vb = c, vc
                    if side == 1:
                        va *= 0.5
                    side = 1
            q, v, t = qc, 0.0, t + c
            d = rest
            ne = _record(ev_t, ev_k, ne, t0 + t, _STICK if d == 0.0 else _REVERSAL)
    return q, v, ne


@_inline
def _measure(q, res):
    return q if res == 0.0 else math.floor(q / res) * res


@_inline
def _sample_step(T, W, K, Cm, S, state, c, q, dc):
    """:meth:`frictune.model.sampling.SampledController.sample`, compiled. ``S`` = (Ts, res,
    alpha, phi, delay); ``state`` = (q_prev, v_f, pending, has_pending); ``c`` updated;
    ``dc`` is work space."""
    Ts, res, alpha, phi, delay = S[0], S[1], S[2], S[3], S[4]
    qm = _measure(q, res)
    v_raw = (qm - state[0]) / Ts
    state[1] = state[1] + alpha * (v_raw - state[1])
    state[0] = qm
    tau = _torque(T, W, K, qm, state[1], c, 0.0)
    _ctrl_rhs(Cm, qm, state[1], c, dc, 0)
    for i in range(c.size):
        c[i] = c[i] + phi * dc[i]
    if delay != 0.0:
        out = tau * 0.0 if state[3] == 0.0 else state[2]
        state[2] = tau
        state[3] = 1.0
        return out
    return tau


@_kernel
def _controller_sample(T, W, K, Cm, S, state, c, q):
    """One sample of the compiled controller, called from Python (tests, :meth:`CompiledLoop.controller`)."""
    return _sample_step(T, W, K, Cm, S, state, c, q, np.empty(c.size))


@_inline
def _plant_sample(P, tau, q, v, Ts, per, n_sub, rtol, atol, qs, vs, at, t0, ev_t, ev_k, ne):
    """The exact plant over one sample of held torque (simulate.py's ``_plant_over_sample``):
    outputs into ``qs/vs[at:at+per]``. ``n_sub`` <= 0: DOP853 (unbounded friction slope).
    Returns ``(status, q, v, ne)`` (status as :func:`_run_continuous`)."""
    if v == 0.0 and breakaway(tau - P[_OFF], P[_POS], P[_NEG]) == 0.0:
        for j in range(per):  # at rest under a load inside the friction band: stays exactly
            qs[at + j] = q
            vs[at + j] = 0.0
        return 0, q, v, ne
    if n_sub > 0:
        q, v, ne = _held_sample(P, tau, q, v, Ts, per, n_sub, qs, vs, at, t0, ev_t, ev_k, ne)
        return 0, q, v, ne
    # a constant torque, no controller state used, no compensation
    Th, Wh, Kh, Ch = np.zeros(_C + 1), np.zeros(_C + 1), np.zeros(_KNEG + 5), np.zeros((1, _C + 1))
    Th[_1] = tau
    grid = np.arange(per + 1) * (Ts / per)
    grid[-1] = min(grid[-1], Ts)
    seg = np.empty((per + 1, 3))
    yh = np.zeros(3)
    yh[0], yh[1] = q, v
    et, ek = np.empty(20003), np.empty(20003, np.int64)
    status, n_h, t_h = _run_continuous(Th, Wh, Kh, Ch, P, yh, grid, Ts, rtol, atol, 20000, seg, et, ek)
    if status != 0:
        return status, q, v, ne
    for j in range(per):
        qs[at + j] = seg[j, 0]
        vs[at + j] = seg[j, 1]
    for i in range(n_h):
        ne = _record(ev_t, ev_k, ne, t0 + et[i], ek[i])
    return 0, seg[per, 0], seg[per, 1], ne


@_kernel
def _run_sampled(T, W, K, Cm, P, S, c0, q0, v0, n_samples, per, n_sub, rtol, atol,
                 qs, vs, taus, cs, ev_t, ev_k):
    """The reference's sampled loop, compiled. Returns ``(status, n_events, t)``."""
    c = c0.copy()
    state = np.zeros(4)
    state[0] = _measure(q0, S[1])
    q, v, ne, tau, Ts = q0, v0, 0, 0.0, S[0]
    dc = np.empty(c.size)
    for k in range(n_samples):
        tau = _sample_step(T, W, K, Cm, S, state, c, q, dc)
        status, q, v, ne = _plant_sample(P, tau, q, v, Ts, per, n_sub, rtol, atol, qs, vs, k * per, k * Ts,
                                         ev_t, ev_k, ne)
        if status != 0:
            return status, ne, k * Ts
        for j in range(k * per, (k + 1) * per):
            taus[j] = tau
            for i in range(c.size):
                cs[j, i] = c[i]
    end = n_samples * per
    qs[end], vs[end], taus[end] = q, v, tau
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


def _side(s) -> list:
    return [float(s.Fs), float(s.Fc), float(s.vs), float(s.beta), float(s.B)]


def plant_array(plant) -> np.ndarray:
    """The plant as the kernels read it: J, offset, breakaway tolerance, both sides."""
    f = plant.friction
    try:
        P = [float(plant.J), float(f.offset), _sim._BREAKAWAY_HYSTERESIS * max(float(f.positive.Fs), float(f.negative.Fs))]
        return np.array(P + _side(f.positive) + _side(f.negative))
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


def _check_status(status: int, t: float, max_events: int) -> None:
    if status == 1:
        raise RuntimeError(f"more than {max_events} friction/switch events before t={t:.6g} s (Zeno?)")
    if status < 0:
        raise RuntimeError(f"integration failed at t={t:.6g} s: required step size is less than the spacing "
                           "between numbers")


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
        self.P = plant_array(plant)
        self.sch, self.qr, self.n = sch, float(qr), sch.n_ctrl
        comp = sch.compensation()
        aff = sch if comp is None else comp.affine
        n = self.n
        K = np.zeros(_KNEG + 5)
        try:
            self.T = _probe(lambda q, v, c: aff.torque(q, v, c, qr), n)
            self.Cm = np.array([_probe(lambda q, v, c, i=i: aff.controller_rhs(q, v, c, qr)[i], n) for i in range(n)])
            self.W = np.zeros(_C + n)
            if comp is not None:
                self.W = _probe(lambda q, v, c: sch.switching_signal(q, c), n)
                K[_HAS], K[_SCALE], K[_BAND] = 1.0, comp.scale, comp.standstill
                K[_SWITCHES] = 1.0 if (sch.switches and comp.standstill == 0.0) else 0.0
                K[_KPOS:_KPOS + 5], K[_KNEG:_KNEG + 5] = _side(comp.friction.positive), _side(comp.friction.negative)
        except TypeError:
            raise NotCompilable("the compiled engine simulates scalar gains") from None
        self.K = K
        self._check()

    def _check(self, n_points: int = 4) -> None:
        """The compiled loop reproduces the scheme's torque (switch held +-1 and exact
        sign), switching signal and controller at random points."""
        rng = np.random.default_rng(0)
        sch, qr, n = self.sch, self.qr, self.n
        got = np.empty(4 + n)
        for _ in range(n_points):
            q, v = rng.normal(scale=2.0, size=2)
            c = rng.normal(scale=5.0, size=n)
            ct = tuple(float(x) for x in c)
            _loop_values(self.T, self.W, self.K, self.Cm, q, v, c, got)
            ref = [float(sch.torque(q, v, ct, qr, switch=s)) for s in (1.0, -1.0, None)]
            w = sch.switching_signal(q, ct)
            ref.append(got[3] if w is None else float(w))
            ref += [float(x) for x in sch.controller_rhs(q, v, ct, qr)]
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
        state = np.array([q_prev, 0.0, 0.0, 0.0])

        def sample(q):
            return _controller_sample(self.T, self.W, self.K, self.Cm, S, state, c, float(q))

        return sample

    def run_continuous(self, y0, t_grid, horizon, rtol, atol, max_events):
        """The continuous loop on ``t_grid``: output rows ``(q, v, c...)`` and the events."""
        out = np.empty((t_grid.size, 2 + self.n))
        args = (self.T, self.W, self.K, self.Cm, self.P, np.asarray(y0, float), t_grid, float(horizon),
                float(rtol), float(atol), int(max_events), out)
        status, t, events = _with_events(lambda et, ek: _run_continuous(*args, et, ek), cap=int(max_events) + 3)
        _check_status(status, t, max_events)
        return out, events

    def run_sampled(self, sampling, q0, v0, n_samples, per, n_sub, rtol, atol):
        """The sampled loop: ``q, v, tau, c`` at ``per`` points per sample (and the end)."""
        S, c0, _ = self._sampled_constants(sampling, q0)
        size = n_samples * per + 1
        qs, vs, taus, cs = np.empty(size), np.empty(size), np.empty(size), np.empty((size, self.n))
        args = (self.T, self.W, self.K, self.Cm, self.P, S, c0, float(q0), float(v0), int(n_samples), int(per),
                int(n_sub or 0), float(rtol), float(atol), qs, vs, taus, cs)
        status, t, events = _with_events(lambda et, ek: _run_sampled(*args, et, ek))
        _check_status(status, t, 20000)
        return qs, vs, taus, cs, events


def run_held(plant, tau, Ts, q0, v0, per, n_sub, rtol, atol):
    """Open loop under held torques ``tau`` (one per sample): ``q, v`` and the events."""
    size = tau.size * per + 1
    qs, vs = np.empty(size), np.empty(size)
    args = (plant_array(plant), np.asarray(tau, float), float(Ts), float(q0), float(v0), int(per), int(n_sub or 0),
            float(rtol), float(atol), qs, vs)
    status, t, events = _with_events(lambda et, ek: _run_held(*args, et, ek))
    _check_status(status, t, 20000)
    return qs, vs, events


def compile_loop(sch, plant, qr: float) -> CompiledLoop:
    """The engine's form of ``sch`` (already :meth:`~frictune.model.schemes.Scheme.for_plant`)
    on ``plant`` with target ``qr``; raises :class:`NotCompilable` when it has none."""
    return CompiledLoop(sch, plant, qr)


def _refresh_cache() -> None:
    """Drop the on-disk compiled code when what it froze in has changed.

    numba keys its cache on this file alone, but the kernels also compile the functions of
    model/friction.py, model/schemes.py and simulation/simulate.py and the tableau of
    dop853.py: a fingerprint of those sources is kept beside the cache, and a change
    flushes the cache (recompiled on the next call). The cache is in the user's folder
    (:mod:`.cache`); without a writable one there is nothing to refresh."""
    if not _CACHE.enabled:
        return
    kernels = (_run_continuous, _run_sampled, _run_held, _controller_sample, _loop_values)
    try:
        parts = [inspect.getsource(f) for f in (_fr._exp, stribeck_curve, sliding_branch, axis_acceleration, breakaway)]
    except (OSError, TypeError):  # no sources (a frozen install): nothing to compare, nothing cached either
        return
    parts += [repr(_sim._BREAKAWAY_HYSTERESIS)] + [repr(a.tolist()) for a in (_A, _B, _E3, _E5, _D)]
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
