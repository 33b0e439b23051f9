"""Event-driven simulation with exact, set-valued friction.

The motion is split into smooth segments, each integrated by an adaptive Runge-Kutta
method (scipy ``solve_ivp``, DOP853) with the discrete mode held fixed:

- **stick**: ``v = 0`` and ``q`` constant exactly, while the applied load ``tau - offset``
  stays inside ``[-Fs_-, +Fs_+]``; the controller keeps running. Events: the load
  reaching ``+Fs_+`` (break away forwards) or ``-Fs_-`` (backwards).
- **slip** in direction ``d`` = +-1: the friction branch of ``d`` is used; event: ``v``
  reaching 0, after which the load decides between sticking and reversing.
- **switch** (Mallon): the compensation's sign of ``vhat`` is held per segment and
  flipped at the located zero crossing of ``vhat``, so the integrator never steps over
  the discontinuity (no chattering).

This simulator shares no integrator with the NLPs; it is the reference the batch
simulator and the tuned designs are checked against. It runs on one of two engines with
the same algorithm: the compiled one (:mod:`frictune.simulation.engine`, numba; the default) and the
reference (scipy's ``solve_ivp`` with Python callbacks), kept as the independent check.
"""

from __future__ import annotations

import numpy as np
from ..errors import InputError
from ..model.sampling import SampledController, Sampling
from ..model.schemes import HeldTorque, Plant, Scheme
from .results import SimulationResult

__all__ = ["simulate", "simulate_held", "check_task"]


#: Breakaway needs the load to exceed Fs by this relative margin: without the hysteresis
#: round-off at a load of exactly Fs (r = 1 compensation at vhat -> 0+) re-triggers
#: breakaway and sticking at one instant forever.
_BREAKAWAY_HYSTERESIS = 1e-9


def _breakaway(load, Fs_pos, Fs_neg):
    """Where a mass at rest under ``load`` (applied torque minus offset) goes: +1, -1 or 0
    (numbers; compiled as it stands by :mod:`frictune.simulation.engine`)."""
    tol = _BREAKAWAY_HYSTERESIS * max(Fs_pos, Fs_neg)
    if load > Fs_pos + tol:
        return 1.0
    if load < -Fs_neg - tol:
        return -1.0
    return 0.0


def _rest_direction(friction, load: float) -> float:
    """:func:`_breakaway` for a friction model."""
    return _breakaway(load, float(friction.positive.Fs), float(friction.negative.Fs))


#: ``simulate(engine=...)``: "compiled" (numba, :mod:`frictune.simulation.engine`), "reference" (scipy
#: DOP853 with Python callbacks, the independent check) or "auto" (compiled when the scheme
#: has the engine's form, else reference)
ENGINES = ("auto", "compiled", "reference")


def _compiled_loop(sch, plant, qr, engine: str):
    """The engine's form of the loop, or None for the reference engine."""
    if engine not in ENGINES:
        raise InputError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if engine == "reference":
        return None
    from .engine import NotCompilable, compile_loop

    try:
        return compile_loop(sch, plant, qr)
    except NotCompilable:
        if engine == "compiled":
            raise
        return None


def check_task(horizon: float, dt_out: float, qr=1.0, q0=0.0) -> None:
    """Validate the common simulation arguments (one-line errors)."""
    for name, val in (("horizon", horizon), ("output step", dt_out)):
        if not (np.isfinite(val) and val > 0):
            raise InputError(f"{name} must be a positive number of seconds, got {val}")
    if dt_out > horizon:
        raise InputError(f"output step {dt_out} s is longer than the horizon {horizon} s")
    if not (np.all(np.isfinite(qr)) and np.all(np.isfinite(q0))):
        raise InputError("step target and initial position must be finite")
    from ..validate import check_simulation  # memory of the outputs, before they are allocated

    check_simulation(horizon, dt_out, n_runs=int(np.size(qr)), horizon_option="horizon", dt_option="output step")


def simulate(
    scheme: Scheme,
    plant: Plant,
    qr: float = 1.0,
    horizon: float = 5.0,
    q0: float = 0.0,
    v0: float = 0.0,
    dt_out: float = 1e-3,
    rtol: float = 1e-9,
    atol: float = 1e-12,
    max_events: int = 20000,
    sampling: Sampling | None = None,
    engine: str = "auto",
) -> SimulationResult:
    """Simulate a step response of ``scheme`` on ``plant`` with exact stick-slip friction.

    Parameters
    ----------
    scheme : Indri or Mallon
        Controller with its gains (model parameters ``None`` take the plant's).
    plant : Plant
        Inertia and friction (scalars).
    qr : float
        Target position [rad] (the step from ``q0``).
    horizon : float
        Simulated time [s].
    q0, v0 : float
        Initial position [rad] and velocity [rad/s].
    dt_out : float
        Output sample time [s] (the integrator's steps are adaptive).
    rtol, atol : float
        Integrator tolerances.
    max_events : int
        Safety limit on mode changes (an accumulation of events is reported, not looped).
    sampling : Sampling, optional
        Run the controller as a drive does (:mod:`frictune.model.sampling`); the plant with its
        set-valued friction is integrated exactly between samples under the held torque.
        ``dt_out`` is rounded to divide ``Ts``.
    engine : {"auto", "compiled", "reference"}
        The compiled event-driven engine (:mod:`frictune.simulation.engine`, the default whenever the
        scheme has its affine-plus-compensation form) or the scipy/DOP853 reference with
        Python callbacks; both run the same algorithm and agree to the tolerances.

    Returns
    -------
    SimulationResult
        Trajectories on the output grid, the list of events and the metrics.
    """
    check_task(horizon, dt_out, qr, q0)
    sch = scheme.for_plant(plant)
    loop = _compiled_loop(sch, plant, qr, engine)
    if sampling is not None:
        return _simulate_sampled(sch, plant, sampling, qr, horizon, q0, v0, dt_out, rtol, atol, loop)
    J = float(plant.J)
    t_grid = np.arange(0.0, horizon + 0.5 * dt_out, dt_out)
    t_grid[-1] = min(t_grid[-1], horizon)
    y = np.concatenate(([q0, v0], np.ravel(sch.initial_state(q0, v0, qr)))).astype(float)
    if loop is not None:
        out, events = loop.run_continuous(y, t_grid, horizon, rtol, atol, max_events)
    else:
        out, events = _reference_continuous(sch, plant, qr, t_grid, y, horizon, rtol, atol, max_events)
    q, v = out[:, 0], out[:, 1]
    c = out[:, 2:]
    tau = np.asarray(sch.torque(q, v, tuple(c.T), qr), dtype=float) * np.ones_like(q)
    extra = {}
    if sch.switches:
        extra["vhat"] = np.asarray(sch.switching_signal(q, tuple(c.T)), dtype=float)
    info = {"simulator": "event-driven", "engine": "reference" if loop is None else "compiled", "scheme": sch.name,
            **{k_: float(v_) for k_, v_ in sch.gains().items()}, "J": J, "label": f"{sch}, J={J:.4g}"}
    return SimulationResult(t_grid, q, v, tau, c, float(qr), float(q0), events, info, extra)


def _reference_continuous(sch, plant, qr, t_grid, y, horizon, rtol, atol, max_events):
    """The reference engine: scipy ``solve_ivp`` (DOP853) per segment, Python callbacks.

    Returns the output rows ``(q, v, c...)`` on ``t_grid`` and the events."""
    from scipy.integrate import solve_ivp

    f = plant.friction
    off = float(f.offset)
    Fs_pos, Fs_neg = float(f.positive.Fs), float(f.negative.Fs)
    nc = sch.n_ctrl
    tol_F = _BREAKAWAY_HYSTERESIS * max(Fs_pos, Fs_neg)  # the breakaway events of _rest_direction

    def tau_of(y, sigma):
        return sch.torque(y[0], y[1], tuple(y[2:]), qr, switch=sigma)

    def rhs(mode, d, sigma):
        def fun(t, y):
            c = tuple(y[2:])
            if mode == "stick":
                dc = sch.controller_rhs(y[0], 0.0, c, qr)
                return np.concatenate(([0.0, 0.0], np.ravel(dc)))
            tau = sch.torque(y[0], y[1], c, qr, switch=sigma)
            acc = plant.acceleration(y[1], tau, sign=d)
            dc = sch.controller_rhs(y[0], y[1], c, qr)
            return np.concatenate(([y[1], float(acc)], np.ravel(dc)))

        return fun

    def sigma_from(y):
        """Sign of vhat, or of its rate when vhat is exactly zero (Mallon only)."""
        if not sch.switches:
            return None
        s = sch.switching_signal(y[0], tuple(y[2:]))
        if s != 0:
            return float(np.sign(s))
        ds = np.ravel(sch.controller_rhs(y[0], y[1], tuple(y[2:]), qr))[0] + float(sch.L) * y[1]
        return float(np.sign(ds)) if ds != 0 else None

    def mode_at_rest(y, sigma):
        d = _rest_direction(f, float(tau_of(np.concatenate(([y[0], 0.0], y[2:])), sigma)) - off)
        return ("stick", 0.0) if d == 0.0 else ("slip", d)

    out = np.empty((t_grid.size, 2 + nc))
    out[0] = y
    v0 = y[1]
    sigma = sigma_from(y)
    if v0 != 0:
        mode, d = "slip", float(np.sign(v0))
    else:
        mode, d = mode_at_rest(y, sigma)
    t, k, events = 0.0, 1, []
    if mode == "slip" and v0 == 0:
        events.append((0.0, "breakaway+" if d > 0 else "breakaway-"))
    repeats = 0  # zero-length segments in a row: a switch that keeps re-triggering

    while t < horizon and k < t_grid.size:
        if len(events) > max_events:
            raise RuntimeError(f"more than {max_events} friction/switch events before t={t:.6g} s (Zeno?)")
        if mode == "slip" and y[1] * d < 0:
            # the last segment (ended by a switch of vhat) stopped just past v = 0: the v = 0
            # event of this branch can no longer fire, so it is taken here (seen with v ~ 1e-11
            # hovering at zero: the wrong branch then drove the mass away from the target)
            y[1] = 0.0
            mode, d = mode_at_rest(y, sigma)
            events.append((t, "stick" if mode == "stick" else "reversal"))
        evs, kinds = [], []
        if mode == "stick":
            def brk_pos(tt, yy, s=sigma):
                return float(tau_of(yy, s)) - off - Fs_pos - tol_F

            def brk_neg(tt, yy, s=sigma):
                return float(tau_of(yy, s)) - off + Fs_neg + tol_F

            brk_pos.terminal, brk_pos.direction = True, 1
            brk_neg.terminal, brk_neg.direction = True, -1
            evs += [brk_pos, brk_neg]
            kinds += ["breakaway+", "breakaway-"]
        else:
            def stop(tt, yy):
                return yy[1]

            stop.terminal, stop.direction = True, -d
            evs.append(stop)
            kinds.append("v=0")
        if sigma is not None:
            def switch(tt, yy):
                return float(sch.switching_signal(yy[0], tuple(yy[2:])))

            switch.terminal, switch.direction = True, -sigma
            evs.append(switch)
            kinds.append("switch")

        sol = solve_ivp(rhs(mode, d, sigma), (t, horizon), y, method="DOP853", events=evs,
                        rtol=rtol, atol=atol, dense_output=True)
        if sol.status < 0:
            raise RuntimeError(f"integration failed at t={t:.6g} s: {sol.message}")
        t_end = sol.t[-1]
        j = np.searchsorted(t_grid, t_end, side="right")
        if j > k:
            out[k:j] = sol.sol(t_grid[k:j]).T
            if mode == "stick":
                out[k:j, 0], out[k:j, 1] = y[0], 0.0
            k = j
        y = sol.y[:, -1].copy()
        repeats = repeats + 1 if t_end - t <= 1e-12 * (1.0 + t) else 0
        t = t_end
        if sol.status == 0:
            break
        hit = [i for i, te in enumerate(sol.t_events) if te.size]
        kind = kinds[hit[0]] if hit else "?"
        if kind == "switch":
            # vhat sits on zero (e.g. converged while stuck, round-off flipping its
            # sign): stop holding a branch and let the exact sgn (0 at zero) act
            sigma = None if repeats >= 3 else -sigma
            if mode == "stick":
                mode, d = mode_at_rest(y, sigma)
        elif kind == "v=0":
            y[1] = 0.0
            mode, d = mode_at_rest(y, sigma)
            kind = "stick" if mode == "stick" else "reversal"
        else:  # breakaway
            mode, d = "slip", (1.0 if kind == "breakaway+" else -1.0)
        if sigma is None and repeats < 3:
            sigma = sigma_from(y)
        events.append((t, kind))
    return out, events


#: RK4 substeps per sample are chosen so that h |d(acc)/dv| <= this (local error ~1e-9 relative)
_RK4_STIFF = 0.05


def _held_sample(plant: Plant, tau: float, q: float, v: float, Ts: float, per: int, n_sub: int):
    """The exact plant over one sample under a held torque (sampled loop, fast path).

    Within a sample the load ``tau - offset`` is constant, so the motion is a sequence of
    at most a few smooth pieces: slip on one friction branch (classical RK4 on ``(q, v)``
    with ``n_sub`` steps per output interval, ``h |d acc/dv| <= 0.05``), ended by ``v``
    reaching zero (located on the RK4 step by regula falsi), after which the load decides
    between sticking for the rest of the sample and reversing. The event-driven path
    (:func:`simulate` with :class:`HeldTorque`) does the same with DOP853; a test checks
    that both agree.

    Returns
    -------
    qs, vs : list of float
        State at the ``per`` output times ``k Ts / per`` (``k = 0 .. per-1``).
    q, v : float
        State at the end of the sample.
    events : list of (time, kind)
    """
    f = plant.friction
    load = tau - float(f.offset)
    rest = _rest_direction(f, load)  # constant over the sample, as the load is
    qs, vs, events = [], [], []
    dt_out = Ts / per
    h = dt_out / n_sub
    t = 0.0
    d = 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)

    def acc(vv):
        return float(plant.acceleration(vv, tau, sign=d))

    def rk4(q0, v0, hh):
        k1 = acc(v0)
        k2 = acc(v0 + 0.5 * hh * k1)
        k3 = acc(v0 + 0.5 * hh * k2)
        k4 = acc(v0 + hh * k3)
        return (q0 + hh * (v0 + hh * (k1 + k2 + k3) / 6.0),
                v0 + hh * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0)

    for j in range(per):
        qs.append(q)
        vs.append(v)
        t_end = (j + 1) * dt_out
        while t < t_end - 1e-15 * Ts:
            if d == 0.0:  # at rest: stays for the whole sample, or breaks away now
                if rest == 0.0:
                    t = t_end
                    break
                d = rest
                events.append((t, "breakaway+" if d > 0 else "breakaway-"))
            hh = min(h, t_end - t)
            q1, v1 = rk4(q, v, hh)
            if v1 * d > 0:
                q, v, t = q1, v1, t + hh
                continue
            # v reaches 0 inside this step: regula falsi (Illinois) on the step length
            a, b, va, vb = 0.0, hh, v, v1
            side = 0
            for _ in range(60):
                c = b - vb * (b - a) / (vb - va) if vb != va else 0.5 * (a + b)
                qc, vc = rk4(q, v, c)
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
            events.append((t, "stick" if d == 0.0 else "reversal"))
    return qs, vs, q, v, events


def _n_substeps(plant: Plant, Ts: float, per: int):
    """RK4 substeps per output interval of a held-torque sample (None: DOP853 instead).

    The fast RK4 path needs the branch Jacobian bounded (``beta >= 1``)."""
    f = plant.friction
    slope = max(f.positive.max_slope() + float(f.positive.B), f.negative.max_slope() + float(f.negative.B))
    stiff = slope / float(plant.J)
    return max(2, int(np.ceil(Ts / per * stiff / _RK4_STIFF))) if np.isfinite(stiff) else None


def _plant_over_sample(plant: Plant, tau: float, q: float, v: float, Ts: float, per: int, n_sub, rtol, atol):
    """The exact plant over one sample of held torque ``tau`` (see :func:`_held_sample`).

    Returns the ``per`` output states of the sample, the state at its end and its events
    (times from the sample's start)."""
    f = plant.friction
    if v == 0 and _rest_direction(f, tau - float(f.offset)) == 0.0:
        # at rest under a held load inside the friction band: stays exactly at rest
        return np.full(per, q), np.zeros(per), q, v, []
    if n_sub is not None:
        return _held_sample(plant, tau, q, v, Ts, per, n_sub)
    seg = simulate(HeldTorque(tau), plant, qr=0.0, horizon=Ts, q0=q, v0=v, dt_out=Ts / per, rtol=rtol, atol=atol,
                   engine="reference")
    return seg.q[:-1], seg.v[:-1], float(seg.q[-1]), float(seg.v[-1]), seg.events


def simulate_held(plant: Plant, tau, Ts: float, q0: float = 0.0, v0: float = 0.0, per: int = 1,
                  rtol: float = 1e-9, atol: float = 1e-12, engine: str = "auto") -> SimulationResult:
    """Open-loop exact simulation under a piecewise-constant (held) torque sequence.

    Torque ``tau[k]`` is applied over ``[k Ts, (k+1) Ts)`` (zero-order hold, as a drive
    applies it); the plant with its set-valued friction (stick holds ``v = 0`` exactly,
    breakaway above ``Fs``, the offset as a constant load) is integrated exactly between
    samples, as in the sampled closed loop of :func:`simulate`.

    Parameters
    ----------
    plant : Plant
        Inertia and friction (scalars).
    tau : array_like (n,)
        Applied torque [N m], one value per sample.
    Ts : float
        Sample time [s].
    q0, v0 : float
        Initial position [rad] and velocity [rad/s].
    per : int
        Output points per sample (at ``k Ts + j Ts / per``).
    rtol, atol : float
        Tolerances of the general (DOP853) path, used when the friction slope is unbounded.
    engine : {"auto", "compiled", "reference"}
        As for :func:`simulate` (the same per-sample plant, compiled or in Python).

    Returns
    -------
    SimulationResult
        ``n per + 1`` points from 0 to ``n Ts``; ``tau`` is the held torque at each point
        (the last sample's at the end), ``ctrl`` has no columns, ``qr = q0``.
    """
    tau = np.asarray(tau, dtype=float).ravel()
    if tau.size == 0 or not np.all(np.isfinite(tau)):
        raise InputError("held torque sequence must be a non-empty array of finite values")
    if not (np.isfinite(Ts) and Ts > 0):
        raise InputError(f"sample time must be a positive number of seconds, got {Ts}")
    if not (float(per).is_integer() and per >= 1):
        raise InputError(f"output points per sample must be an integer >= 1, got {per}")
    if not (np.isfinite(q0) and np.isfinite(v0)):
        raise InputError("initial position and velocity must be finite")
    per = int(per)
    if engine not in ENGINES:
        raise InputError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    n_sub = _n_substeps(plant, Ts, per)
    n = tau.size
    if engine != "reference":
        from .engine import run_held

        qs, vs, events = run_held(plant, tau, Ts, q0, v0, per, n_sub, rtol, atol)
    else:
        q, v = float(q0), float(v0)
        qs, vs, events = np.empty(n * per + 1), np.empty(n * per + 1), []
        for k in range(n):
            qk, vk, q, v, ev = _plant_over_sample(plant, float(tau[k]), q, v, Ts, per, n_sub, rtol, atol)
            qs[k * per:(k + 1) * per], vs[k * per:(k + 1) * per] = qk, vk
            events += [(k * Ts + te, kind) for te, kind in ev]
        qs[-1], vs[-1] = q, v
    t = np.arange(n * per + 1) * (Ts / per)
    taus = np.append(np.repeat(tau, per), tau[-1])
    info = {"simulator": "event-driven, held torque", "J": float(plant.J), "Ts": float(Ts),
            "label": f"held torque, J={float(plant.J):.4g}, Ts = {Ts * 1e3:g} ms"}
    return SimulationResult(t, qs, vs, taus, np.empty((t.size, 0)), float(q0), float(q0), events, info)


def _simulate_sampled(sch, plant, sampling, qr, horizon, q0, v0, dt_out, rtol, atol, loop) -> SimulationResult:
    """Sampled controller + exact plant between samples (a held-torque piece per sample)."""
    Ts = sampling.Ts
    n_samples = int(round(horizon / Ts))
    per = max(1, int(round(Ts / dt_out)))
    n_sub = _n_substeps(plant, Ts, per)
    t = np.append((np.arange(n_samples)[:, None] * Ts + np.arange(per) * (Ts / per)).ravel(), n_samples * Ts)
    if loop is not None:
        q, v, tau, c, events = loop.run_sampled(sampling, q0, v0, n_samples, per, n_sub, rtol, atol)
    else:
        q, v, tau, c, events = _reference_sampled(sch, plant, sampling, qr, q0, v0, n_samples, per, n_sub, rtol, atol)
    info = {"simulator": "event-driven, sampled", "engine": "reference" if loop is None else "compiled",
            "scheme": sch.name, **{k_: float(v_) for k_, v_ in sch.gains().items()}, "J": float(plant.J),
            "sampling": sampling.to_dict(), "label": f"{sch}, J={float(plant.J):.4g}, {sampling.describe()}"}
    return SimulationResult(t, q, v, tau, c, float(qr), float(q0), events, info)


def _reference_sampled(sch, plant, sampling, qr, q0, v0, n_samples, per, n_sub, rtol, atol):
    """The reference sampled loop: :class:`SampledController` and :func:`_plant_over_sample`
    in Python. Returns ``q, v, tau, c`` at the output points and the events."""
    Ts = sampling.Ts
    ctrl = SampledController(sch, sampling, q0, qr)
    q, v = float(q0), float(v0)
    qs, vs, taus, cs, events = [], [], [], [], []
    for k in range(n_samples):
        tau = float(ctrl.sample(q))
        t0 = k * Ts
        qk, vk, q, v, ev = _plant_over_sample(plant, tau, q, v, Ts, per, n_sub, rtol, atol)
        qs.append(qk)
        vs.append(vk)
        taus.append(np.full(per, tau))
        cs.append(np.tile(np.ravel(ctrl.c), (per, 1)))
        events += [(t0 + te, kind) for te, kind in ev]
    qs.append([q]), vs.append([v]), taus.append([tau]), cs.append([np.ravel(ctrl.c)])
    return np.concatenate(qs), np.concatenate(vs), np.concatenate(taus), np.vstack(cs), events
