"""The exact plant under a held torque: one sample of a drive, written once for both engines.

Within one sample of a digital drive the applied torque is constant, so the plant ``J q''
= tau - F_f(q') - offset`` with its set-valued friction moves in at most a few smooth
pieces: slip on one friction branch, ended by ``v`` reaching zero, after which the load
decides between sticking for the rest of the sample and reversing.

The functions here are plain Python on floats and a parameter array ``P`` (the plant as
:func:`plant_array` lays it out). The reference engine (:mod:`frictune.simulation.simulate`)
calls them as they stand; the compiled engine (:mod:`frictune.simulation.engine`)
compiles the same functions with numba. So the two engines differ in how they run the
sampled loop, not in what they compute.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.friction import sliding_branch
from ..model.schemes import axis_acceleration

__all__ = ["BREAKAWAY_HYSTERESIS", "DENSE_N", "DENSE_SPAN", "DENSE_DQ", "DENSE_TOL", "stop_reason", "breakaway",
           "plant_array", "side_array", "held_sample", "n_substeps", "EVENT_KINDS",
           "record", "RK4_STIFF"]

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
            a, b, va, vb = 0.0, hh, v, v1
            side = 0
            c = qc = 0.0
            for _ in range(60):
                c = b - vb * (b - a) / (vb - va) if vb != va else 0.5 * (a + b)
                qc, vc = rk4(tau, d, P, q, v, c)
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
