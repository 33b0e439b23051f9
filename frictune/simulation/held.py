"""The exact plant under a held torque: one sample of a drive, written once for both engines.

Within one sample of a digital drive the applied torque is constant, so the plant ``J q''
= tau - F_f(q') - offset`` with its set-valued friction moves in at most a few smooth
pieces: slip on one friction branch, ended by ``v`` reaching zero, after which the load
decides between sticking for the rest of the sample and reversing (:func:`held_sample`).
The same for the two-mass axis, where the load on the stuck motor varies within the sample
(:func:`two_mass_sample`), and for LuGre presliding, smooth but stiff
(:func:`lugre_sample`).

The functions here are plain Python on floats and a parameter array ``P`` (the plant as
:func:`plant_array` lays it out). The reference engine (:mod:`frictune.simulation.simulate`)
calls them as they stand; the compiled engine (:mod:`frictune.simulation.engine`)
compiles the same functions with numba. So the two engines differ in how they run the
sampled loop, not in what they compute.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.friction import sliding_branch, stribeck_curve
from ..model.lugre import bristle_rate, bristle_torque
from ..model.resonance import shaft_torque
from ..model.schemes import axis_acceleration

__all__ = ["BREAKAWAY_HYSTERESIS", "DENSE_N", "DENSE_SPAN", "DENSE_DQ", "DENSE_TOL", "stop_reason", "breakaway",
           "plant_array", "side_array", "held_sample", "n_substeps", "EVENT_KINDS",
           "record", "RK4_STIFF", "two_mass_array", "two_mass_substeps", "two_mass_sample",
           "TWO_MASS_MAX_EVENTS", "lugre_array", "lugre_state", "lugre_sample", "LUGRE_MAX_STEPS"]

#: Breakaway needs the load to exceed Fs by this relative margin: without the hysteresis
#: round-off at a load of exactly Fs (r = 1 compensation at vhat -> 0+) re-triggers
#: breakaway and sticking at one instant forever.
BREAKAWAY_HYSTERESIS = 1e-9

#: dense switching: this many mode changes within DENSE_SPAN seconds, the axis moving less
#: than DENSE_DQ, is a cascade at the breakaway threshold (the load pinned at Fs, the error
#: ~1e-11 rad): resolved as sticking, with the breakaway tolerance widened DENSE_TOL times,
#: once (both engines' rule)
DENSE_N, DENSE_SPAN, DENSE_DQ, DENSE_TOL = 64, 1e-5, 1e-9, 1e3


def stop_reason(status: int, t: float, max_events: int) -> str | None:
    """Why a run stopped before the horizon (None: it did not), in words: status 1 too many
    events, 2 a dense switching sequence again after widening the tolerance, < 0 step size
    underflow (both engines' codes)."""
    if status == 1:
        return (f"more than {max_events} friction/switch events before t={t:.6g} s: an accumulation of mode "
                "changes the simulator does not resolve")
    if status == 2:
        return (f"dense switching at t={t:.6g} s: {DENSE_N} mode changes within {DENSE_SPAN:g} s with the axis "
                f"still, again after widening the breakaway tolerance {DENSE_TOL:g}x")
    if status < 0:
        return f"integration failed at t={t:.6g} s: required step size is less than the spacing between numbers"
    return None


#: event kinds, by the codes the kernels record
EVENT_KINDS = ("breakaway+", "breakaway-", "stick", "reversal", "switch", "limit+", "limit-", "limit off",
               "dense switching")
BRK_POS, BRK_NEG, STICK, REVERSAL, SWITCH, LIMIT_POS, LIMIT_NEG, LIMIT_OFF, DENSE = range(9)

# plant parameters P: J, offset, breakaway tolerance, then (Fs, Fc, vs, beta, B) per side
J_, OFF, TOLF, POS, NEG = 0, 1, 2, 3, 8

#: RK4 substeps per sample are chosen so that h |d(acc)/dv| <= this (local error ~1e-9 relative)
RK4_STIFF = 0.05


def breakaway(load, Fs_pos, Fs_neg, scale):
    """Where a mass at rest under ``load`` (applied torque minus offset) goes: +1, -1 or 0
    (``scale`` widens the hysteresis; 1 but after a dense switching sequence)."""
    tol = scale * BREAKAWAY_HYSTERESIS * max(Fs_pos, Fs_neg)
    if load > Fs_pos + tol:
        return 1.0
    if load < -Fs_neg - tol:
        return -1.0
    return 0.0


def side_array(s) -> list:
    """One friction side as the kernels read it: ``Fs, Fc, vs, beta, B``."""
    return [float(s.Fs), float(s.Fc), float(s.vs), float(s.beta), float(s.B)]


def plant_array(plant) -> np.ndarray:
    """The plant as the kernels read it: J, offset, breakaway tolerance, both sides.

    Raises TypeError for a batch plant (array inertia or friction)."""
    f = plant.friction
    P = [float(plant.J), float(f.offset), BREAKAWAY_HYSTERESIS * max(float(f.positive.Fs), float(f.negative.Fs))]
    return np.array(P + side_array(f.positive) + side_array(f.negative))


def n_substeps(plant, Ts: float, per: int) -> int:
    """RK4 substeps per output interval of a held-torque sample of ``plant`` (0: the branch
    Jacobian is unbounded, ``beta < 1``, and the DOP853 path runs instead)."""
    f = plant.friction
    slope = max(f.positive.max_slope() + float(f.positive.B), f.negative.max_slope() + float(f.negative.B))
    stiff = slope / float(plant.J)
    return max(2, int(math.ceil(Ts / per * stiff / RK4_STIFF))) if math.isfinite(stiff) else 0


def record(ev_t, ev_k, ne, t, kind):
    """Append event ``kind`` at ``t`` (counting past the arrays' capacity); the new count."""
    if ne < ev_t.size:
        ev_t[ne] = t
        ev_k[ne] = kind
    return ne + 1


def illinois(a, b, fa, fb, c, fc, side):
    """One step of regula falsi (Illinois) on the bracket ``[a, b]`` with ``fa > 0 >= fb``
    and the new point ``c``, ``fc = f(c)``: the bracket kept around the root, the side that
    did not move halved after two moves of the other (``side``: -1 the left end moved last,
    1 the right, 0 neither). Returns ``(a, b, fa, fb, side)``. The next point is
    ``b - fb (b - a) / (fb - fa)``."""
    if fc > 0:
        if side == -1:
            fb *= 0.5
        return c, b, fc, fb, -1
    if side == 1:
        fa *= 0.5
    return a, c, fa, fc, 1


def held_acceleration(tau, v, d, P):
    """``q''`` on the friction branch of direction ``d`` under the applied torque ``tau``."""
    at = POS if d > 0 else NEG
    F = sliding_branch(v, d, P[at], P[at + 1], P[at + 2], P[at + 3], P[at + 4])
    return axis_acceleration(tau, F, P[OFF], P[J_])


def rk4(tau, d, P, q0, v0, hh):
    """One classical RK4 step of ``(q, v)`` on the branch ``d``."""
    k1 = held_acceleration(tau, v0, d, P)
    k2 = held_acceleration(tau, v0 + 0.5 * hh * k1, d, P)
    k3 = held_acceleration(tau, v0 + 0.5 * hh * k2, d, P)
    k4 = held_acceleration(tau, v0 + hh * k3, d, P)
    return q0 + hh * (v0 + hh * (k1 + k2 + k3) / 6.0), v0 + hh * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0


def held_sample(P, tau, q, v, Ts, per, n_sub, qs, vs, at, t0, ev_t, ev_k, ne):
    """The exact plant over one sample of held torque ``tau`` (RK4 pieces).

    Slip on one branch by classical RK4 with ``n_sub`` steps per output interval
    (``h |d acc/dv| <= RK4_STIFF``), ``v = 0`` located on the step by regula falsi
    (Illinois), then stick or reversal by :func:`breakaway`. Writes the state at the
    ``per`` output times ``k Ts / per`` into ``qs/vs[at:at + per]`` and records events at
    ``t0 +`` their time. Returns ``(q, v, ne)`` at the end of the sample.
    """
    rest = breakaway(tau - P[OFF], P[POS], P[NEG], 1.0)  # constant over the sample, as the load is
    dt_out = Ts / per
    h = dt_out / n_sub
    t = 0.0
    d = 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)
    for j in range(per):
        qs[at + j] = q
        vs[at + j] = v
        t_end = (j + 1) * dt_out
        while t < t_end - 1e-15 * Ts:
            if d == 0.0:  # at rest: stays for the whole sample, or breaks away now
                if rest == 0.0:
                    t = t_end
                    break
                d = rest
                ne = record(ev_t, ev_k, ne, t0 + t, BRK_POS if d > 0 else BRK_NEG)
            hh = min(h, t_end - t)
            q1, v1 = rk4(tau, d, P, q, v, hh)
            if v1 * d > 0:
                q, v, t = q1, v1, t + hh
                continue
            # v reaches 0 inside this step: regula falsi (Illinois) on the step length
            a, b, fa, fb = 0.0, hh, v * d, v1 * d
            side = 0
            c = qc = 0.0
            for _ in range(60):
                c = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
                qc, vc = rk4(tau, d, P, q, v, c)
                if abs(vc) <= 1e-13 * (1.0 + abs(v)) or b - a <= 1e-15 * Ts:
                    break
                a, b, fa, fb, side = illinois(a, b, fa, fb, c, vc * d, side)
            q, v, t = qc, 0.0, t + c
            d = rest
            ne = record(ev_t, ev_k, ne, t0 + t, STICK if d == 0.0 else REVERSAL)
    return q, v, ne


def rest_sample(P, tau, q, v, per, qs, vs, at):
    """The at-rest shortcut of a sample: a mass at rest under a held load inside the friction
    band stays exactly at rest (outputs written). Returns whether it applied."""
    if v != 0.0 or breakaway(tau - P[OFF], P[POS], P[NEG], 1.0) != 0.0:
        return False
    for j in range(per):
        qs[at + j] = q
        vs[at + j] = 0.0
    return True


# --------------------------------------------------------------------------- the two-mass axis
#
# The two-mass plant R: the rigid layout P with the motor's inertia Jm at J_, then the
# load's inertia, the spring, the damper and where the encoder sits (0 motor, 1 load).
# State x = (qm, vm, ql, vl); friction on the motor. Slip: both masses move, ended by vm
# reaching zero. Stick: vm = 0 and qm fixed exactly while the load swings on the shaft, so
# the motor's net load tau - offset - shaft varies within the sample; the stick ends when
# it reaches the breakaway threshold of a side (located as an event too).
JL, KS, CS, ENC, PHI = 13, 14, 15, 16, 17

#: a sample with more mode changes than this stops the run (an accumulation of events)
TWO_MASS_MAX_EVENTS = 1000


def two_mass_array(plant, resonance, dt_out: float) -> np.ndarray:
    """The two-mass plant as the kernels read it: :func:`plant_array` with the motor's
    inertia, then ``Jl, k, c`` and the encoder's place (from the resonance's own
    :meth:`~frictune.model.resonance.Resonance.inertias` and
    :meth:`~frictune.model.resonance.Resonance.coupling` at the plant's total inertia),
    then the transition matrix (row-major) of the load's swing about a stuck motor over
    one output interval ``dt_out`` (:func:`two_mass_swing`)."""
    P = plant_array(plant)
    J = float(plant.J)
    Jm, Jl = resonance.inertias(J)
    k, c = (float(x) for x in resonance.coupling(J))
    P[J_] = Jm
    P = np.concatenate([P, [float(Jl), k, c, 1.0 if resonance.encoder == "load" else 0.0], np.zeros(4)])
    P[PHI:PHI + 2] = two_mass_swing(P, 1.0, 0.0, dt_out)
    P[PHI + 2:PHI + 4] = two_mass_swing(P, 0.0, 1.0, dt_out)
    P[PHI:PHI + 4] = P[[PHI, PHI + 2, PHI + 1, PHI + 3]]  # columns to rows
    return P


def two_mass_swing(P, e, de, s):
    """The load's swing about a stuck motor after ``s`` seconds: ``e = ql - qm`` and ``e'``
    of ``Jl e'' = -k e - c e'`` in closed form (always underdamped: the load's damping
    ratio is the resonance's times ``sqrt(J_red / Jl) < 1``)."""
    k, c, Jl = P[KS], P[CS], P[JL]
    sig = 0.5 * c / Jl
    wd = math.sqrt(k / Jl - sig * sig)
    ex, co, si = math.exp(-sig * s), math.cos(wd * s), math.sin(wd * s)
    return (ex * (e * co + (de + sig * e) / wd * si),
            ex * (de * co - (sig * de + k / Jl * e) / wd * si))


def two_mass_bound(P, qm, ql, vl):
    """A bound on the shaft's torque ``|k e + c e'|`` (``e = ql - qm``) at this and every
    later time of a stuck motor: ``sqrt((k + c^2/Jl) 2E)`` (Cauchy-Schwarz), ``E = (k e^2 +
    Jl e'^2)/2`` the swing's energy, which the damper only lowers."""
    k, c, Jl = P[KS], P[CS], P[JL]
    e = ql - qm
    return math.sqrt((k + c * c / Jl) * (k * e * e + Jl * vl * vl)) * (1.0 + 1e-12)


def two_mass_substeps(plant, resonance, Ts: float, per: int) -> int:
    """RK4 substeps per output interval of a held-torque sample of the two-mass axis: ``h``
    times the friction branch's rate on the motor plus the resonance at most
    :data:`RK4_STIFF`. 0 for an unbounded friction slope (``beta < 1``), which this path
    does not run."""
    f = plant.friction
    Jm = resonance.inertias(float(plant.J))[0]
    slope = max(f.positive.max_slope() + float(f.positive.B), f.negative.max_slope() + float(f.negative.B))
    stiff = slope / Jm + resonance.frequency
    return max(2, int(math.ceil(Ts / per * stiff / RK4_STIFF))) if math.isfinite(stiff) else 0


def two_mass_net_load(P, tau, qm, ql, vl):
    """What the motor at rest must hold: the applied torque minus the offset and the shaft's."""
    return tau - P[OFF] - shaft_torque(P[KS], P[CS], qm, 0.0, ql, vl)


def two_mass_stays(P, tau, qm, ql, vl):
    """Whether a stuck motor stays stuck however the load swings from here on, under the
    held ``tau``: the net load stays inside the band with :func:`two_mass_bound` on either
    side."""
    bound = two_mass_bound(P, qm, ql, vl)
    L = tau - P[OFF]
    return L + bound <= P[POS] + P[TOLF] and L - bound >= -P[NEG] - P[TOLF]


def two_mass_deriv(P, tau, d, qm, vm, ql, vl):
    """``(qm', vm', ql', vl')`` with the motor slipping on the branch ``d`` (0: stuck, ``vm`` 0)."""
    S = shaft_torque(P[KS], P[CS], qm, vm, ql, vl)
    al = S / P[JL]
    if d == 0.0:
        return 0.0, 0.0, vl, al
    at = POS if d > 0 else NEG
    F = sliding_branch(vm, d, P[at], P[at + 1], P[at + 2], P[at + 3], P[at + 4])
    return vm, axis_acceleration(tau - S, F, P[OFF], P[J_]), vl, al


def two_mass_rk4(P, tau, d, qm, vm, ql, vl, h):
    """One classical RK4 step of the two-mass state in the mode ``d``."""
    a1, b1, c1, d1 = two_mass_deriv(P, tau, d, qm, vm, ql, vl)
    a2, b2, c2, d2 = two_mass_deriv(P, tau, d, qm + 0.5 * h * a1, vm + 0.5 * h * b1, ql + 0.5 * h * c1,
                                    vl + 0.5 * h * d1)
    a3, b3, c3, d3 = two_mass_deriv(P, tau, d, qm + 0.5 * h * a2, vm + 0.5 * h * b2, ql + 0.5 * h * c2,
                                    vl + 0.5 * h * d2)
    a4, b4, c4, d4 = two_mass_deriv(P, tau, d, qm + h * a3, vm + h * b3, ql + h * c3, vl + h * d3)
    return (qm + h * (a1 + 2 * a2 + 2 * a3 + a4) / 6.0, vm + h * (b1 + 2 * b2 + 2 * b3 + b4) / 6.0,
            ql + h * (c1 + 2 * c2 + 2 * c3 + c4) / 6.0, vl + h * (d1 + 2 * d2 + 2 * d3 + d4) / 6.0)


def two_mass_event(P, tau, d, side, qm, vm, ql, vl):
    """The value whose zero ends the mode, positive before it: slipping on ``d``, ``d vm``;
    stuck, the margin of the net load to the breakaway threshold of ``side``."""
    if d != 0.0:
        return d * vm
    Fs = P[POS] if side > 0 else P[NEG]
    return Fs + P[TOLF] - side * two_mass_net_load(P, tau, qm, ql, vl)


def two_mass_sample(P, tau, x, Ts, per, n_sub, qs, vs, at, t0, ev_t, ev_k, ne):
    """The exact two-mass plant over one sample of held torque ``tau`` (RK4 pieces).

    ``x = (qm, vm, ql, vl)`` is advanced in place. Each mode is integrated by classical RK4
    with ``n_sub`` steps per output interval (:func:`two_mass_substeps`); its end (slip:
    ``vm = 0``; stick: the net load reaching a breakaway threshold) is located on the step
    by regula falsi (Illinois), then :func:`breakaway` of the net load decides between
    stick and slip. Writes the encoder's position and the motor's velocity at the ``per``
    output times into ``qs/vs[at:at + per]``, records events at ``t0 +`` their time.
    Returns ``(status, ne)``: status 1 after more than :data:`TWO_MASS_MAX_EVENTS` mode
    changes in the sample.
    """
    qm, vm, ql, vl = x[0], x[1], x[2], x[3]
    enc = P[ENC] != 0.0
    tolv = 1e-3 * P[TOLF]  # the net load's location tolerance: well inside the hysteresis
    if vm == 0.0 and two_mass_stays(P, tau, qm, ql, vl):
        for j in range(per):  # stuck for the whole sample: the load's swing in closed form
            qs[at + j] = ql if enc else qm
            vs[at + j] = 0.0
            e, de = ql - qm, vl
            ql = qm + P[PHI] * e + P[PHI + 1] * de
            vl = P[PHI + 2] * e + P[PHI + 3] * de
        x[2], x[3] = ql, vl
        return 0, ne
    dt_out = Ts / per
    h = dt_out / n_sub
    t = 0.0
    n_ev = 0
    d = 1.0 if vm > 0 else (-1.0 if vm < 0 else 0.0)
    if d == 0.0:
        d = breakaway(two_mass_net_load(P, tau, qm, ql, vl), P[POS], P[NEG], 1.0)
        if d != 0.0:
            ne = record(ev_t, ev_k, ne, t0, BRK_POS if d > 0 else BRK_NEG)
    for j in range(per):
        qs[at + j] = ql if enc else qm
        vs[at + j] = vm
        t_end = (j + 1) * dt_out
        while t < t_end - 1e-15 * Ts:
            hh = min(h, t_end - t)
            y0, y1, y2, y3 = two_mass_rk4(P, tau, d, qm, vm, ql, vl, hh)
            side = 0.0
            if d == 0.0:
                side = breakaway(two_mass_net_load(P, tau, y0, y2, y3), P[POS], P[NEG], 1.0)
                if side == 0.0:
                    ql, vl, t = y2, y3, t + hh
                    continue
            elif y1 * d > 0:
                qm, vm, ql, vl, t = y0, y1, y2, y3, t + hh
                continue
            # the mode ends inside this step: regula falsi (Illinois) on the step length
            a, b = 0.0, hh
            fa = two_mass_event(P, tau, d, side, qm, vm, ql, vl)
            fb = two_mass_event(P, tau, d, side, y0, y1, y2, y3)
            tol = 1e-13 * (1.0 + abs(vm)) if d != 0.0 else tolv
            if d != 0.0 and fa <= 0.0:
                # slip from rest (vm = 0, the root at the step's start): the bracket starts
                # where the motor moves, early in the step (the shaft can stop it again within it)
                a = b
                while fa <= 0.0 and a > 1e-15 * Ts:
                    a *= 0.25
                    w0, w1, w2, w3 = two_mass_rk4(P, tau, d, qm, vm, ql, vl, a)
                    fa = two_mass_event(P, tau, d, side, w0, w1, w2, w3)
                if fa <= 0.0:  # it cannot move at all (the net load is back in the band at once): held this step
                    y0, y1, y2, y3 = two_mass_rk4(P, tau, 0.0, qm, 0.0, ql, vl, hh)
                    ql, vl, t = y2, y3, t + hh
                    d = breakaway(two_mass_net_load(P, tau, qm, ql, vl), P[POS], P[NEG], 1.0)
                    if d == 0.0:
                        ne = record(ev_t, ev_k, ne, t0 + t, STICK)
                    continue
            flag = 0
            c, z0, z1, z2, z3 = b, y0, y1, y2, y3
            for _ in range(60):
                c = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
                z0, z1, z2, z3 = two_mass_rk4(P, tau, d, qm, vm, ql, vl, c)
                fc = two_mass_event(P, tau, d, side, z0, z1, z2, z3)
                if abs(fc) <= tol or b - a <= 1e-15 * Ts:
                    break
                a, b, fa, fb, flag = illinois(a, b, fa, fb, c, fc, flag)
            t = t + c
            n_ev += 1
            if d != 0.0:  # the motor stops: it sticks or reverses as the net load says
                qm, vm, ql, vl = z0, 0.0, z2, z3
                d = breakaway(two_mass_net_load(P, tau, qm, ql, vl), P[POS], P[NEG], 1.0)
                ne = record(ev_t, ev_k, ne, t0 + t, STICK if d == 0.0 else REVERSAL)
            else:  # the net load reached the threshold of ``side``: the motor breaks away
                ql, vl = z2, z3
                d = side
                ne = record(ev_t, ev_k, ne, t0 + t, BRK_POS if d > 0 else BRK_NEG)
            if n_ev > TWO_MASS_MAX_EVENTS:
                x[0], x[1], x[2], x[3] = qm, vm, ql, vl
                return 1, ne
    x[0], x[1], x[2], x[3] = qm, vm, ql, vl
    return 0, ne


# --------------------------------------------------------------------------- LuGre presliding
#
# The LuGre plant R: the two-mass layout (its entries zero on a rigid axis), then sigma0,
# sigma1, whether the axis has two masses, and the integrator's rtol and atol. State y =
# (q, v, z) or (qm, vm, z, ql, vl), friction on the (motor's) contact. Smooth but stiff: the
# bristle spring sqrt(sigma0 / J) and, at speed, z relaxing at sigma0 |v| / g. Integrated by
# a Rosenbrock method (L-stable, so the step follows the accuracy, not the stiffness) with
# error control, the Jacobian by differences of the right-hand side; v = 0, where the
# contact changes side (the |v| kink of z'), located on the step's continuous extension.
S0, S1, TWO, RTOL_, ATOL_ = 21, 22, 23, 24, 25

#: a sample needing more Rosenbrock steps than this stops the run (step size underflow)
LUGRE_MAX_STEPS = 1_000_000
_D23 = 1.0 / (2.0 + math.sqrt(2.0))  # Shampine and Reichelt's ode23s pair
_E32 = 6.0 + math.sqrt(2.0)


def lugre_array(plant, presliding, resonance=None, dt_out: float = 1.0, rtol: float = 1e-9,
                atol: float = 1e-12) -> np.ndarray:
    """The LuGre plant as the kernels read it (``sigma0``, ``sigma1`` from the presliding's own
    :meth:`~frictune.model.lugre.Presliding.sigma0` and
    :meth:`~frictune.model.lugre.Presliding.sigma1`, on the motor's inertia with a resonance)."""
    f = plant.friction
    if resonance is None:
        P = np.concatenate([plant_array(plant), np.zeros(PHI + 4 - (NEG + 5))])
        J = float(plant.J)
    else:
        P = two_mass_array(plant, resonance, dt_out)
        J = resonance.inertias(float(plant.J))[0]
    extra = [presliding.sigma0(f), float(presliding.sigma1(f, J)), 0.0 if resonance is None else 1.0, rtol, atol]
    return np.concatenate([P, extra])


def lugre_state(P, q0: float, v0: float) -> np.ndarray:
    """The LuGre plant's initial state: at ``q0`` with speed ``v0``, the bristles relaxed
    (and the load with the motor, the shaft relaxed)."""
    return np.array([q0, v0, 0.0, q0, v0] if P[TWO] != 0.0 else [q0, v0, 0.0], float)


def lugre_rhs(P, tau, d, y, out):
    """The LuGre plant's derivative at ``y`` under ``tau``, the contact on the side ``d``."""
    at = POS if d > 0 else NEG
    v = y[1]
    g = stribeck_curve(abs(v), P[at], P[at + 1], P[at + 2], P[at + 3])
    zd = bristle_rate(y[2], v, g, P[S0])
    F = bristle_torque(y[2], zd, v, P[S0], P[S1], P[at + 4])
    S = 0.0
    if P[TWO] != 0.0:
        S = shaft_torque(P[KS], P[CS], y[0], v, y[3], y[4])
        out[3] = y[4]
        out[4] = S / P[JL]
    out[0] = v
    out[1] = axis_acceleration(tau - S, F, P[OFF], P[J_])
    out[2] = zd


def lu_factor(M, piv, n):
    """In-place LU with partial pivoting of the ``n x n`` matrix ``M``."""
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(M[i, k]) > abs(M[p, k]):
                p = i
        piv[k] = p
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
        for i in range(k + 1, n):
            M[i, k] /= M[k, k]
            for j in range(k + 1, n):
                M[i, j] -= M[i, k] * M[k, j]


def lu_solve(M, piv, b, n):
    """Solve ``M x = b`` in place from :func:`lu_factor`'s factors."""
    for k in range(n):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(n):
        for j in range(i):
            b[i] -= M[i, j] * b[j]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            b[i] -= M[i, j] * b[j]
        b[i] /= M[i, i]


def lugre_step(P, tau, d, y, h, n, Wk, M, piv):
    """One step ``h`` of the Rosenbrock pair of ode23s (L-stable, order 2 with an order-3
    error estimate) from ``y``; rows of ``Wk``: 0 F0, 1 F1, 2 F2, 3 k1, 4 k2, 5 k3, 6 the new
    state, 7 and 8 work. Returns the error norm (<= 1: within ``rtol``, ``atol``)."""
    F0, F1, F2, k1, k2, k3, yn, w, fw = Wk[0], Wk[1], Wk[2], Wk[3], Wk[4], Wk[5], Wk[6], Wk[7], Wk[8]
    lugre_rhs(P, tau, d, y, F0)
    for j in range(n):  # the Jacobian by forward differences, into M = I - h d23 J
        for i in range(n):
            w[i] = y[i]
        dy = 1.5e-8 * max(abs(y[j]), 1e-6)
        w[j] = y[j] + dy
        lugre_rhs(P, tau, d, w, fw)
        for i in range(n):
            M[i, j] = (1.0 if i == j else 0.0) - h * _D23 * (fw[i] - F0[i]) / dy
    lu_factor(M, piv, n)
    for i in range(n):
        k1[i] = F0[i]
    lu_solve(M, piv, k1, n)
    for i in range(n):
        w[i] = y[i] + 0.5 * h * k1[i]
    lugre_rhs(P, tau, d, w, F1)
    for i in range(n):
        k2[i] = F1[i] - k1[i]
    lu_solve(M, piv, k2, n)
    for i in range(n):
        k2[i] += k1[i]
        yn[i] = y[i] + h * k2[i]
    lugre_rhs(P, tau, d, yn, F2)
    for i in range(n):
        k3[i] = F2[i] - _E32 * (k2[i] - F1[i]) - 2.0 * (k1[i] - F0[i])
    lu_solve(M, piv, k3, n)
    err = 0.0
    for i in range(n):
        e = h / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i])
        sc = P[ATOL_] + P[RTOL_] * max(abs(y[i]), abs(yn[i]))
        err = max(err, abs(e) / sc)
    return err


def lugre_dense(y, h, s, k1, k2, i):
    """Component ``i`` of the step's continuous extension at ``t + s h``."""
    return y[i] + h * (s * (1.0 - s) / (1.0 - 2.0 * _D23) * k1[i] + s * (s - 2.0 * _D23) / (1.0 - 2.0 * _D23) * k2[i])


def lugre_sample(P, tau, y, hs, Ts, per, qs, vs, at, t0, ev_t, ev_k, ne, Wk, M, piv):
    """The LuGre plant over one sample of held torque ``tau``: ``y`` advanced in place by
    :func:`lugre_step` with error control (``hs[0]``: the step, carried from sample to
    sample), a change of the motor's direction located on the accepted step (regula
    falsi on its continuous extension) and recorded as a reversal. Writes the encoder's
    position and the (motor's) velocity at the ``per`` output times. Returns ``(status,
    ne)``: status -1 after :data:`LUGRE_MAX_STEPS` steps (the step size underflows)."""
    n = 5 if P[TWO] != 0.0 else 3
    enc = 3 if P[TWO] != 0.0 and P[ENC] != 0.0 else 0
    F0, k1, k2, yn = Wk[0], Wk[3], Wk[4], Wk[6]
    dt_out = Ts / per
    t = 0.0
    h = hs[0] if hs[0] > 0.0 else 1e-3 * dt_out
    steps = 0
    d = 1.0 if y[1] > 0 else -1.0
    if y[1] == 0.0:  # the side the contact will move to
        lugre_rhs(P, tau, 1.0, y, F0)
        d = 1.0 if F0[1] >= 0.0 else -1.0
    for j in range(per):
        qs[at + j] = y[enc]
        vs[at + j] = y[1]
        t_end = (j + 1) * dt_out
        while t < t_end - 1e-15 * Ts:
            steps += 1
            if steps > LUGRE_MAX_STEPS:
                return -1, ne
            hh = min(h, t_end - t)
            last = hh == t_end - t
            err = lugre_step(P, tau, d, y, hh, n, Wk, M, piv)
            fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** (-1.0 / 3.0)))
            if not (err <= 1.0):  # rejected (or NaN): a shorter step
                h = hh * min(fac, 0.5)
                continue
            if yn[1] * d < 0.0 and y[1] == 0.0:  # from rest the other way: the contact follows
                d = -d
            elif yn[1] * d < 0.0:  # the direction changes inside the step
                a, b, fa, fb = 0.0, 1.0, y[1] * d, yn[1] * d
                side = 0
                c = 1.0
                for _ in range(60):
                    c = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
                    fc = lugre_dense(y, hh, c, k1, k2, 1) * d
                    if abs(fc) <= 1e-13 * (1.0 + abs(y[1])) or b - a <= 1e-15:
                        break
                    a, b, fa, fb, side = illinois(a, b, fa, fb, c, fc, side)
                for i in range(n):
                    yn[i] = lugre_dense(y, hh, c, k1, k2, i)
                yn[1] = 0.0
                for i in range(n):
                    y[i] = yn[i]
                t = t + c * hh
                lugre_rhs(P, tau, d, y, F0)  # the contact moves on the side of the acceleration
                d = -d if F0[1] == 0.0 else (1.0 if F0[1] > 0.0 else -1.0)
                ne = record(ev_t, ev_k, ne, t0 + t, REVERSAL)
                h = max(c * hh, 1e-6 * hh)  # restart the step control on the other side
                continue
            for i in range(n):
                y[i] = yn[i]
            t = t_end if last else t + hh
            if hh == h or fac < 1.0:
                h = hh * fac
    hs[0] = h
    return 0, ne
