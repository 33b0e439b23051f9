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

import math

import numpy as np
from ..errors import InputError
from ..model.sampling import SampledController, Sampling
from ..model.schemes import HeldTorque, Plant, Scheme
from . import held as _hd
from .held import BREAKAWAY_HYSTERESIS as _BREAKAWAY_HYSTERESIS, plant_array
from .held import DENSE_DQ as _DENSE_DQ, DENSE_N as _DENSE_N, DENSE_SPAN as _DENSE_SPAN, DENSE_TOL as _DENSE_TOL
from .results import SimulationResult

__all__ = ["simulate", "simulate_held", "check_task"]


def _rest_direction(friction, load: float, scale: float = 1.0) -> float:
    """:func:`frictune.simulation.held.breakaway` for a friction model."""
    return _hd.breakaway(load, float(friction.positive.Fs), float(friction.negative.Fs), scale)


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
    resonance=None,
    presliding=None,
) -> SimulationResult:
    """Simulate a step response of ``scheme`` on ``plant`` with exact stick-slip friction.

    Parameters
    ----------
    scheme : Indri or Mallon
        Controller with its gains (model parameters ``None`` take the plant's); a finite
        ``tau_max`` clips its torque there, the observer fed the clipped torque.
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
        Safety limit on mode changes: beyond it the run stops and says so
        (``SimulationResult.stopped``).
    sampling : Sampling, optional
        Run the controller as a drive does (:mod:`frictune.model.sampling`); the plant with its
        set-valued friction is integrated exactly between samples under the held torque.
        ``dt_out`` is rounded to divide ``Ts``.
    engine : {"auto", "compiled", "reference"}
        The compiled event-driven engine (:mod:`frictune.simulation.engine`, the default whenever the
        scheme has its affine-plus-compensation form) or the scipy/DOP853 reference with
        Python callbacks; both run the same algorithm and agree to the tolerances.
    resonance : Resonance, optional
        A two-mass axis of total inertia ``plant.J`` (:class:`~frictune.model.resonance.Resonance`;
        friction on the motor, the controller reading the encoder where the resonance says).
        With ``sampling`` each sample's held-torque pieces of
        :func:`frictune.simulation.held.two_mass_sample` (both engines); without, the
        continuous loop's DOP853 segments (the reference engine only). The result's ``q``
        is the encoder's position, ``v`` the motor's velocity.
    presliding : Presliding, optional
        LuGre presliding (:class:`~frictune.model.lugre.Presliding`) on the (motor's)
        contact instead of the set-valued law, with or without ``resonance``. With
        ``sampling`` each sample's held torque by
        :func:`frictune.simulation.held.lugre_sample` (a Rosenbrock method with error
        control at ``rtol``, ``atol``); without, the continuous loop on the rigid axis by
        scipy's Radau (reference engine, a scheme without a switching compensation).

    Returns
    -------
    SimulationResult
        Trajectories on the output grid (``tau`` is the torque the plant receives), the
        list of events and the metrics. A run that stopped before the horizon (an
        accumulation of events that could not be resolved) holds the trajectory up to the
        stop and the reason in ``stopped``.
    """
    check_task(horizon, dt_out, qr, q0)
    if engine not in ENGINES:
        raise InputError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if presliding is not None and sampling is None and (resonance is not None or engine == "compiled"):
        raise InputError("the exact simulator runs LuGre presliding in the continuous loop on the rigid axis with the "
                         "reference engine only: give a sampling (a drive's sample time) for the two-mass axis or the "
                         "compiled engine, or use the batch simulator")
    if resonance is not None and sampling is None and engine == "compiled":
        raise InputError("the compiled engine runs the two-mass axis in the sampled loop only: the continuous loop "
                         "runs on the reference engine (engine='reference' or 'auto')")
    sch = scheme.for_plant(plant)
    if presliding is not None and sampling is None:
        return _simulate_continuous_lugre(sch, plant, presliding, qr, horizon, q0, v0, dt_out, rtol, atol)
    if resonance is not None and sampling is None:
        return _simulate_continuous_two_mass(sch, plant, resonance, qr, horizon, q0, v0, dt_out, rtol, atol,
                                             max_events)
    loop = _compiled_loop(sch, plant, qr, engine)
    if presliding is not None:
        return _simulate_lugre(sch, plant, presliding, resonance, sampling, qr, horizon, q0, v0, dt_out, rtol, atol,
                               loop)
    if resonance is not None:
        return _simulate_two_mass(sch, plant, resonance, sampling, qr, horizon, q0, v0, dt_out, loop)
    if sampling is not None:
        return _simulate_sampled(sch, plant, sampling, qr, horizon, q0, v0, dt_out, rtol, atol, loop)
    t_grid = np.arange(0.0, horizon + 0.5 * dt_out, dt_out)
    t_grid[-1] = min(t_grid[-1], horizon)
    y = np.concatenate(([q0, v0], np.ravel(sch.initial_state(q0, v0, qr)))).astype(float)
    if loop is not None:
        out, events, stopped = loop.run_continuous(y, t_grid, horizon, rtol, atol, max_events)
    else:
        out, events, stopped = _reference_continuous(sch, plant, qr, t_grid, y, horizon, rtol, atol, max_events)
    if stopped:  # the trajectory up to the stop (the kernels leave NaN after it)
        keep = np.isfinite(out[:, 0])
        t_grid, out = t_grid[keep], out[keep]
    q, v = out[:, 0], out[:, 1]
    c = out[:, 2:]
    tau = _applied_torque(sch, q, v, c, qr)
    extra = {}
    if sch.switches:
        extra["vhat"] = np.asarray(sch.switching_signal(q, tuple(c.T)), dtype=float)
    info = _run_info(sch, plant, horizon, "event-driven", loop, "", stopped)
    return SimulationResult(t_grid, q, v, tau, c, float(qr), float(q0), events, info, extra)


def _applied_torque(sch, q, v, c, qr) -> np.ndarray:
    """The torque the plant got along a continuous run's outputs (the command, limited)."""
    return np.asarray(sch.applied(np.asarray(sch.torque(q, v, tuple(c.T), qr), dtype=float)), float) * np.ones_like(q)


def _run_info(sch, plant, horizon, simulator: str, loop, what: str, stopped, **variant) -> dict:
    """A run's ``info``: the simulator and engine (``loop`` None: the reference one), the
    scheme and its gains, ``J``, the axis's ``variant`` fields, the label (``what`` after
    the scheme and ``J``), the horizon, the torque limit and why it stopped early."""
    J = float(plant.J)
    info = {"simulator": simulator, "engine": "reference" if loop is None else "compiled", "scheme": sch.name,
            **{k_: float(v_) for k_, v_ in sch.gains().items()}, "J": J, **variant, "label": f"{sch}, J={J:.4g}{what}",
            "horizon": float(horizon), "tau_max": float(getattr(sch, "tau_max", math.inf))}
    if stopped:
        info["stopped"] = stopped
    return info


class _RigidAxis:
    """The rigid axis in the reference event loop: state ``(q, v)``, the encoder on it."""

    nx = 2

    def __init__(self, plant: Plant):
        self.plant = plant

    def encoder(self, y):
        return y[0], y[1]

    def shaft(self, y) -> float:
        return 0.0

    def rates(self, y, tau: float, d: float, stuck: bool) -> list:
        return [y[1], 0.0 if stuck else float(self.plant.acceleration(y[1], tau, sign=d))]


class _TwoMassAxis:
    """The two-mass axis in the reference event loop: state ``(qm, vm, ql, vl)``, the
    friction on the motor, the shaft's torque between them, the encoder where the resonance
    says."""

    nx = 4

    def __init__(self, plant: Plant, resonance):
        J = float(plant.J)
        Jm, self.Jl = resonance.inertias(J)
        self.k, self.c = (float(x) for x in resonance.coupling(J))
        self.motor = Plant(Jm, plant.friction)
        self.on_load = resonance.encoder == "load"

    def encoder(self, y):
        return (y[2], y[3]) if self.on_load else (y[0], y[1])

    def shaft(self, y) -> float:
        from ..model.resonance import shaft_torque

        return shaft_torque(self.k, self.c, y[0], y[1], y[2], y[3])

    def rates(self, y, tau: float, d: float, stuck: bool) -> list:
        S = self.shaft(y)
        am = 0.0 if stuck else float(self.motor.acceleration(y[1], tau - S, sign=d))
        return [y[1], am, y[3], S / self.Jl]


def _reference_continuous(sch, plant, qr, t_grid, y, horizon, rtol, atol, max_events, axis=None):
    """The reference engine: scipy ``solve_ivp`` (DOP853) per segment, Python callbacks.

    Modes, friction on the (motor's) axis: *slip* on the branch of ``d``, ended by ``v =
    0``; *stick*, ``v = 0`` and ``q`` fixed (a two-mass load swinging on), ended by the net
    load ``tau - offset - shaft`` reaching the breakaway threshold of a side; the torque
    limit's side and Mallon's sign of ``vhat`` held per segment and flipped at their
    located crossings; the dense-switching rule. ``axis`` (default the rigid one) says the
    plant's state, its rates and what the encoder reads. Returns the output rows ``(plant
    state, c...)`` on ``t_grid``, the events and why it stopped early (None)."""
    from scipy.integrate import solve_ivp

    ax = axis or _RigidAxis(plant)
    nx = ax.nx
    f = plant.friction
    off = float(f.offset)
    Fs_pos, Fs_neg = float(f.positive.Fs), float(f.negative.Fs)
    nc = sch.n_ctrl
    tol_F = _BREAKAWAY_HYSTERESIS * max(Fs_pos, Fs_neg)  # the breakaway events of _rest_direction
    tmax = float(getattr(sch, "tau_max", math.inf))
    limited = math.isfinite(tmax)
    mode = {"sat": 0.0, "tol": 1.0}  # the held side of the torque limit; the breakaway tolerance factor

    def command(y, sigma):
        qe, ve = ax.encoder(y)
        return float(sch.torque(qe, ve, tuple(y[nx:]), qr, switch=sigma))

    def torques(y, sigma):
        """(applied, command) at ``y`` under the held limit side."""
        tau = command(y, sigma)
        return (mode["sat"] * tmax if mode["sat"] else tau), tau

    def at_rest(y):
        yy = np.array(y, float)
        yy[1] = 0.0
        return yy

    def net_load(y, sigma):
        """What the friction holds while the (motor's) axis is at rest."""
        yy = at_rest(y)
        return torques(yy, sigma)[0] - off - ax.shaft(yy)

    def rhs(kind, d, sigma):
        stuck = kind == "stick"

        def fun(t, y):
            yy = at_rest(y) if stuck else y
            ta, tau = torques(yy, sigma)
            qe, ve = ax.encoder(yy)
            dc = sch.controller_rhs(qe, ve, tuple(y[nx:]), qr, excess=ta - tau)
            return np.concatenate((ax.rates(yy, ta, d, stuck), np.ravel(dc)))

        return fun

    def sat_side(y, sigma):
        if not limited:
            return 0.0
        tau = command(y, sigma)
        return 1.0 if tau > tmax else (-1.0 if tau < -tmax else 0.0)

    def sigma_from(y):
        """Sign of vhat, or of its rate when vhat is exactly zero (Mallon only)."""
        if not sch.switches:
            return None
        qe, ve = ax.encoder(y)
        s = sch.switching_signal(qe, tuple(y[nx:]))
        if s != 0:
            return float(np.sign(s))
        ta, tau = torques(y, None)
        ds = np.ravel(sch.controller_rhs(qe, ve, tuple(y[nx:]), qr, excess=ta - tau))[0] + float(sch.L) * ve
        return float(np.sign(ds)) if ds != 0 else None

    def mode_at_rest(y, sigma):
        d = _rest_direction(f, net_load(y, sigma), mode["tol"])
        return ("stick", 0.0) if d == 0.0 else ("slip", d)

    out = np.empty((t_grid.size, nx + nc))
    out[0] = y
    v0 = y[1]
    mode["sat"] = sat_side(y, None)
    sigma = sigma_from(y)
    mode["sat"] = sat_side(y, sigma)
    if v0 != 0:
        kind_, d = "slip", float(np.sign(v0))
    else:
        kind_, d = mode_at_rest(y, sigma)
    t, k, events = 0.0, 1, []
    if kind_ == "slip" and v0 == 0:
        events.append((0.0, "breakaway+" if d > 0 else "breakaway-"))
    repeats = 0  # zero-length segments in a row: a switch that keeps re-triggering
    marks = []  # (time, q) of the mode changes, for the dense-switching rule

    while t < horizon and k < t_grid.size:
        if len(events) > max_events:
            out[k:] = np.nan
            return out, events, _hd.stop_reason(1, t, max_events)
        if kind_ == "slip" and y[1] * d < 0:
            # the last segment (ended by a switch of vhat) stopped just past v = 0: the v = 0
            # event of this branch can no longer fire, so it is taken here (seen with v ~ 1e-11
            # hovering at zero: the wrong branch then drove the mass away from the target)
            y[1] = 0.0
            kind_, d = mode_at_rest(y, sigma)
            events.append((t, "stick" if kind_ == "stick" else "reversal"))
        evs, kinds = [], []
        if kind_ == "stick":
            def brk_pos(tt, yy, s=sigma):
                return net_load(yy, s) - Fs_pos - mode["tol"] * tol_F

            def brk_neg(tt, yy, s=sigma):
                return net_load(yy, s) + Fs_neg + mode["tol"] * tol_F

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
        if limited:
            sat = mode["sat"]
            for side in ((1.0,) if sat > 0 else (-1.0,) if sat < 0 else (1.0, -1.0)):
                def lim(tt, yy, s=sigma, side=side):
                    return command(yy, s) - side * tmax

                lim.terminal = True
                lim.direction = side if sat == 0 else -side
                evs.append(lim)
                kinds.append("limit+" if side > 0 else "limit-")
        if sigma is not None:
            def switch(tt, yy):
                return float(sch.switching_signal(ax.encoder(yy)[0], tuple(yy[nx:])))

            switch.terminal, switch.direction = True, -sigma
            evs.append(switch)
            kinds.append("switch")

        sol = solve_ivp(rhs(kind_, d, sigma), (t, horizon), y, method="DOP853", events=evs,
                        rtol=rtol, atol=atol, dense_output=True)
        if sol.status < 0:
            out[k:] = np.nan
            return out, events, f"integration failed at t={t:.6g} s: {sol.message}"
        t_end = sol.t[-1]
        j = np.searchsorted(t_grid, t_end, side="right")
        if j > k:
            out[k:j] = sol.sol(t_grid[k:j]).T
            if kind_ == "stick":
                out[k:j, 0], out[k:j, 1] = y[0], 0.0
            k = j
        y = sol.y[:, -1].copy()
        if kind_ == "stick":
            y[1] = 0.0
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
            mode["sat"] = sat_side(y, sigma)  # the compensation jumps
            if kind_ == "stick":
                kind_, d = mode_at_rest(y, sigma)
        elif kind == "v=0":
            y[1] = 0.0
            kind_, d = mode_at_rest(y, sigma)
            kind = "stick" if kind_ == "stick" else "reversal"
        elif kind in ("limit+", "limit-"):
            side = 1.0 if kind == "limit+" else -1.0
            mode["sat"] = side if mode["sat"] == 0.0 else 0.0
            kind = kind if mode["sat"] else "limit off"
        else:  # breakaway
            kind_, d = "slip", (1.0 if kind == "breakaway+" else -1.0)
        if sigma is None and repeats < 3:
            sigma = sigma_from(y)
        events.append((t, kind))
        marks.append((t, float(y[0])))
        # a dense switching sequence at the breakaway threshold: resolved as sticking once
        if len(marks) > _DENSE_N and t - marks[-1 - _DENSE_N][0] < _DENSE_SPAN \
                and abs(y[0] - marks[-1 - _DENSE_N][1]) < _DENSE_DQ:
            if mode["tol"] > 1.0:
                out[k:] = np.nan
                return out, events, _hd.stop_reason(2, t, max_events)
            mode["tol"] = _DENSE_TOL
            y[1] = 0.0
            kind_, d = mode_at_rest(y, sigma)
            events.append((t, "dense switching"))
    return out, events, None


def _simulate_continuous_lugre(sch, plant, presliding, qr, horizon, q0, v0, dt_out, rtol, atol) -> SimulationResult:
    """The continuous loop with LuGre presliding on the rigid axis (reference engine).

    The bristles make the plant smooth: no set-valued part, so no modes. At ``v = 0`` the
    contact changes side, and the friction torque is continuous there (``z' = 0`` and
    ``B v = 0`` on either side). The stiff bristle spring wants an implicit integrator:
    scipy's Radau with error control (the plant's equations :func:`~.held.lugre_rhs`,
    written once). Mallon's compensation switches on ``sign(vhat)``, a discontinuous right-hand
    side that Radau's error control cannot locate (a chattering sign at rest): refused here
    (its sampled loop runs it exactly)."""
    from scipy.integrate import solve_ivp

    if sch.switches:
        raise InputError("the continuous loop with presliding runs without a switching compensation (Indri) on the "
                         "exact simulator: give a sampling (a drive's sample time) for Mallon's, or use the batch "
                         "simulator")
    try:
        P = _hd.lugre_array(plant, presliding, None, dt_out, rtol, atol)
    except TypeError:
        raise InputError("the exact simulator runs one plant (scalar J and friction)") from None
    y0 = np.concatenate([_hd.lugre_state(P, q0, v0), np.ravel(sch.initial_state(q0, v0, qr))]).astype(float)
    n = 3
    t_grid = np.arange(0.0, horizon + 0.5 * dt_out, dt_out)
    t_grid[-1] = min(t_grid[-1], horizon)

    def fun(_, y):
        c = tuple(y[n:])
        cmd = float(sch.torque(y[0], y[1], c, qr))
        tau = float(sch.applied(cmd))
        out = np.empty(n)
        _hd.lugre_rhs(P, tau, 1.0 if y[1] >= 0.0 else -1.0, y, out)
        dc = sch.controller_rhs(y[0], y[1], c, qr, excess=tau - cmd if sch.saturates else 0.0)
        return np.concatenate([out, np.ravel(np.asarray(dc, float))])

    def reversal(_, y):
        return y[1]

    sol = solve_ivp(fun, (0.0, float(t_grid[-1])), y0, method="Radau", t_eval=t_grid, rtol=rtol,
                    atol=np.r_[atol, atol, atol * presliding.displacement, np.full(y0.size - n, atol)],
                    events=reversal)
    out = sol.y.T
    events = sorted((float(t), "reversal") for t in sol.t_events[0] if t > 0.0)
    stopped = None if sol.status == 0 else f"the integration stopped at t={sol.t[-1]:.6g} s: {sol.message}"
    t_out = t_grid[: out.shape[0]]
    q, v, c = out[:, 0], out[:, 1], out[:, n:]
    info = _run_info(sch, plant, horizon, "Radau (LuGre, continuous)", None, ", LuGre", stopped,
                     presliding=presliding.to_dict())
    return SimulationResult(t_out, q.copy(), v.copy(), _applied_torque(sch, q, v, c, qr), c, float(qr), float(q0),
                            events, info)


def _simulate_continuous_two_mass(sch, plant, resonance, qr, horizon, q0, v0, dt_out, rtol, atol,
                                  max_events) -> SimulationResult:
    """The continuous loop on the two-mass axis: the reference engine's event loop
    (:func:`_reference_continuous`) on :class:`_TwoMassAxis`, the load's state beside the
    motor's. The controller reads the encoder where the resonance says."""
    ax = _TwoMassAxis(plant, resonance)
    t_grid = np.arange(0.0, horizon + 0.5 * dt_out, dt_out)
    t_grid[-1] = min(t_grid[-1], horizon)
    y = np.concatenate(([q0, v0, q0, v0], np.ravel(sch.initial_state(q0, v0, qr)))).astype(float)
    out, events, stopped = _reference_continuous(sch, plant, qr, t_grid, y, horizon, rtol, atol, max_events, ax)
    if stopped:
        keep = np.isfinite(out[:, 0])
        t_grid, out = t_grid[keep], out[keep]
    qe, ve = ax.encoder(out.T)
    c = out[:, ax.nx:]
    info = _run_info(sch, plant, horizon, "event-driven", None, ", two-mass", stopped, resonance=resonance.to_dict())
    return SimulationResult(t_grid, np.array(qe, float), out[:, 1].copy(), _applied_torque(sch, qe, ve, c, qr), c,
                            float(qr), float(q0), events, info)


def _plant_over_sample(plant: Plant, P, tau: float, q: float, v: float, Ts: float, per: int, n_sub: int, rtol, atol):
    """The exact plant over one sample of held torque ``tau``: the at-rest shortcut and the
    RK4 pieces of :mod:`frictune.simulation.held` (the compiled engine's code, run in
    Python), or, for an unbounded friction slope (``n_sub`` 0), this module's DOP853 event
    loop on a :class:`HeldTorque`.

    Returns the ``per`` output states of the sample, the state at its end and its events
    (times from the sample's start)."""
    qs, vs = np.empty(per), np.empty(per)
    if _hd.rest_sample(P, tau, q, v, per, qs, vs, 0):
        return qs, vs, q, v, []
    if n_sub:
        ev_t, ev_k = np.empty(64), np.empty(64, np.int64)
        q, v, ne = _hd.held_sample(P, tau, q, v, Ts, per, n_sub, qs, vs, 0, 0.0, ev_t, ev_k, 0)
        return qs, vs, q, v, [(float(ev_t[i]), _hd.EVENT_KINDS[ev_k[i]]) for i in range(min(ne, 64))]
    seg = simulate(HeldTorque(tau), plant, qr=0.0, horizon=Ts, q0=q, v0=v, dt_out=Ts / per, rtol=rtol, atol=atol,
                   engine="reference")
    if seg.stopped:  # a cut sample has no end state: as the compiled engine's run_held, raise
        raise RuntimeError(seg.stopped)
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
    n_sub = _hd.n_substeps(plant, Ts, per)
    n = tau.size
    if engine != "reference":
        from .engine import run_held

        qs, vs, events = run_held(plant, tau, Ts, q0, v0, per, n_sub, rtol, atol)
    else:
        P = plant_array(plant)
        q, v = float(q0), float(v0)
        qs, vs, events = np.empty(n * per + 1), np.empty(n * per + 1), []
        for k in range(n):
            qk, vk, q, v, ev = _plant_over_sample(plant, P, float(tau[k]), q, v, Ts, per, n_sub, rtol, atol)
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
    n_sub = _hd.n_substeps(plant, Ts, per)
    t = np.append((np.arange(n_samples)[:, None] * Ts + np.arange(per) * (Ts / per)).ravel(), n_samples * Ts)
    if loop is not None:
        q, v, tau, c, events, stopped = loop.run_sampled(sampling, q0, v0, n_samples, per, n_sub, rtol, atol)
    else:
        q, v, tau, c, events, stopped = _reference_sampled(sch, plant, sampling, qr, q0, v0, n_samples, per, n_sub,
                                                           rtol, atol)
    return _sampled_result(sch, plant, sampling, qr, q0, horizon, loop, "", {}, t, q, v, tau, c, events, stopped)


def _sampled_result(sch, plant, sampling, qr, q0, horizon, loop, what: str, extra: dict, t, q, v, tau, c, events,
                    stopped) -> SimulationResult:
    """A sampled run's result: its info (``what`` named in the label, ``extra`` the axis's
    variants) and, when it stopped early, the trajectory up to the stop."""
    info = _run_info(sch, plant, horizon, "event-driven, sampled", loop, f", {sampling.describe()}{what}", stopped,
                     sampling=sampling.to_dict(), **extra)
    if stopped:
        keep = np.isfinite(q)
        t, q, v, tau, c = t[keep], q[keep], v[keep], tau[keep], c[keep]
    return SimulationResult(t, q, v, tau, c, float(qr), float(q0), events, info)


def _simulate_two_mass(sch, plant, resonance, sampling, qr, horizon, q0, v0, dt_out, loop) -> SimulationResult:
    """Sampled controller + the exact two-mass plant between samples."""
    Ts = sampling.Ts
    n_samples = int(round(horizon / Ts))
    per = max(1, int(round(Ts / dt_out)))
    try:
        P = _hd.two_mass_array(plant, resonance, Ts / per)
    except TypeError:
        raise InputError("the exact simulator runs one plant (scalar J and friction)") from None
    n_sub = _hd.two_mass_substeps(plant, resonance, Ts, per)
    if not n_sub:
        raise InputError("the exact two-mass axis needs a bounded friction slope (Stribeck beta >= 1)")
    t = np.append((np.arange(n_samples)[:, None] * Ts + np.arange(per) * (Ts / per)).ravel(), n_samples * Ts)
    if loop is not None:
        q, v, tau, c, events, stopped = loop.run_sampled_two_mass(sampling, P, q0, v0, n_samples, per, n_sub)
    else:
        q, v, tau, c, events, stopped = _reference_two_mass(sch, P, sampling, qr, q0, v0, n_samples, per, n_sub)
    return _sampled_result(sch, plant, sampling, qr, q0, horizon, loop, ", two-mass",
                           {"resonance": resonance.to_dict()}, t, q, v, tau, c, events, stopped)


def _simulate_lugre(sch, plant, presliding, resonance, sampling, qr, horizon, q0, v0, dt_out, rtol, atol,
                    loop) -> SimulationResult:
    """Sampled controller + the LuGre plant (rigid or two-mass) between samples."""
    Ts = sampling.Ts
    n_samples = int(round(horizon / Ts))
    per = max(1, int(round(Ts / dt_out)))
    try:
        P = _hd.lugre_array(plant, presliding, resonance, Ts / per, rtol, atol)
    except TypeError:
        raise InputError("the exact simulator runs one plant (scalar J and friction)") from None
    t = np.append((np.arange(n_samples)[:, None] * Ts + np.arange(per) * (Ts / per)).ravel(), n_samples * Ts)
    if loop is not None:
        q, v, tau, c, events, stopped = loop.run_sampled_lugre(sampling, P, q0, v0, n_samples, per)
    else:
        q, v, tau, c, events, stopped = _reference_lugre(sch, P, sampling, qr, q0, v0, n_samples, per)
    return _sampled_result(sch, plant, sampling, qr, q0, horizon, loop, ", LuGre",
                           {"presliding": presliding.to_dict(),
                            "resonance": None if resonance is None else resonance.to_dict()},
                           t, q, v, tau, c, events, stopped)


def _reference_lugre(sch, P, sampling, qr, q0, v0, n_samples, per):
    """The reference sampled loop with LuGre presliding: :class:`SampledController` and
    :func:`frictune.simulation.held.lugre_sample` in Python."""
    Ts = sampling.Ts
    ctrl = SampledController(sch, sampling, q0, qr)
    y = _hd.lugre_state(P, q0, v0)
    n = y.size
    enc = 3 if P[_hd.TWO] != 0.0 and P[_hd.ENC] != 0.0 else 0
    size = n_samples * per + 1
    qs, vs, taus = np.empty(size), np.empty(size), np.empty(size)
    cs = np.empty((size, np.size(ctrl.c)))
    ev_t, ev_k = np.empty(4096), np.empty(4096, np.int64)
    Wk, M, piv, hs = np.empty((9, n)), np.empty((n, n)), np.empty(n, np.int64), np.zeros(1)
    events, tau = [], 0.0
    for k in range(n_samples):
        tau = float(ctrl.sample(y[enc]))
        status, ne = _hd.lugre_sample(P, tau, y, hs, Ts, per, qs, vs, k * per, k * Ts, ev_t, ev_k, 0, Wk, M, piv)
        events += [(float(ev_t[i]), _hd.EVENT_KINDS[ev_k[i]]) for i in range(min(ne, ev_t.size))]
        taus[k * per:(k + 1) * per] = tau
        cs[k * per:(k + 1) * per] = np.ravel(ctrl.c)
        if status:
            for a in (qs, vs, taus, cs):
                a[k * per:] = np.nan
            return qs, vs, taus, cs, events, _hd.stop_reason(status, k * Ts, 0)
    qs[-1], vs[-1], taus[-1], cs[-1] = y[enc], y[1], tau, np.ravel(ctrl.c)
    return qs, vs, taus, cs, events, None


def _reference_two_mass(sch, P, sampling, qr, q0, v0, n_samples, per, n_sub):
    """The reference sampled loop on the two-mass axis: :class:`SampledController` and
    :func:`frictune.simulation.held.two_mass_sample` in Python. Returns ``q, v, tau, c``
    at the output points, the events and why it stopped early (None)."""
    Ts = sampling.Ts
    ctrl = SampledController(sch, sampling, q0, qr)
    x = np.array([q0, v0, q0, v0], float)
    enc = 2 if P[_hd.ENC] != 0.0 else 0
    size = n_samples * per + 1
    qs, vs, taus = np.empty(size), np.empty(size), np.empty(size)
    cs = np.empty((size, np.size(ctrl.c)))
    cap = _hd.TWO_MASS_MAX_EVENTS + 2
    ev_t, ev_k = np.empty(cap), np.empty(cap, np.int64)
    events, tau = [], 0.0
    for k in range(n_samples):
        tau = float(ctrl.sample(x[enc]))
        status, ne = _hd.two_mass_sample(P, tau, x, Ts, per, n_sub, qs, vs, k * per, k * Ts, ev_t, ev_k, 0)
        events += [(float(ev_t[i]), _hd.EVENT_KINDS[ev_k[i]]) for i in range(min(ne, cap))]
        taus[k * per:(k + 1) * per] = tau
        cs[k * per:(k + 1) * per] = np.ravel(ctrl.c)
        if status:
            for a in (qs, vs, taus, cs):
                a[k * per:] = np.nan
            return qs, vs, taus, cs, events, _hd.stop_reason(status, (k + 1) * Ts, _hd.TWO_MASS_MAX_EVENTS)
    qs[-1], vs[-1], taus[-1], cs[-1] = x[enc], x[1], tau, np.ravel(ctrl.c)
    return qs, vs, taus, cs, events, None


def _reference_sampled(sch, plant, sampling, qr, q0, v0, n_samples, per, n_sub, rtol, atol):
    """The reference sampled loop: :class:`SampledController` and :func:`_plant_over_sample`
    in Python, every sample stepped. Returns ``q, v, tau, c`` at the output points, the
    events and why it stopped early (None)."""
    Ts = sampling.Ts
    P = plant_array(plant)
    ctrl = SampledController(sch, sampling, q0, qr)
    q, v = float(q0), float(v0)
    qs, vs, taus, cs, events = [], [], [], [], []
    for k in range(n_samples):
        tau = float(ctrl.sample(q))
        t0 = k * Ts
        try:
            qk, vk, q, v, ev = _plant_over_sample(plant, P, tau, q, v, Ts, per, n_sub, rtol, atol)
        except RuntimeError as e:  # a sample's DOP853 run stopped: the rest of the output NaN, as the kernel's
            n = (n_samples - k) * per + 1
            nan = np.full(n, np.nan)
            return (np.concatenate([*qs, nan]), np.concatenate([*vs, nan]), np.concatenate([*taus, nan]),
                    np.vstack([*cs, np.full((n, np.size(ctrl.c)), np.nan)]), events, f"{e} (in the sample at {t0:.6g} s)")
        qs.append(qk)
        vs.append(vk)
        taus.append(np.full(per, tau))
        cs.append(np.tile(np.ravel(ctrl.c), (per, 1)))
        events += [(t0 + te, kind) for te, kind in ev]
    qs.append([q]), vs.append([v]), taus.append([tau]), cs.append([np.ravel(ctrl.c)])
    return np.concatenate(qs), np.concatenate(vs), np.concatenate(taus), np.vstack(cs), events, None
