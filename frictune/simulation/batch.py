"""Vectorised fixed-step simulation of many closed loops at once (numpy).

Every scenario is one entry of the arrays; gains, inertias, friction parameters, steps
may all differ. The scheme (friction impulse, time-stepping) is first order and exact in
the stick phase:

- The friction torque ``lambda`` is taken implicitly (the set-valued law at the *new*
  velocity, Moreau-style; the Stribeck curve at the old speed), together with the viscous
  term and the scheme's own velocity feedback (both torques are affine in ``v``)::

      J (v+ - v) = dt (tau0 + a1 v+ - offset - lambda),   lambda in F_f(v+)

  so ``v+ = 0`` exactly whenever the load over the step fits inside the friction band:
  a stuck mass stays exactly at rest, and breakaway needs ``|load| > Fs``.
- ``q+ = q + dt v+`` (semi-implicit Euler).
- The controller state (affine in itself: ``c' = a c + f``) is advanced with the exact
  exponential factor ``(e^{a dt} - 1)/a``, so fast observers (large ``L``) stay stable.
- A scheme with a torque limit (``tau_max``) applies the clipped torque, its observer fed
  the clip; on a step where the command is beyond the limit the applied torque does not
  depend on ``v``, so the implicit slope is 0 there.

- With a first resonance (:class:`~frictune.model.resonance.Resonance`, a two-mass axis)
  the friction step above is the motor's (inertia ``Jm``, the shaft torque of the step's
  start), the load's velocity takes the same shaft torque, then both positions move
  (symplectic Euler: a shaft updated after the motor moved is anti-damped). The step must
  resolve the resonance (``w_r dt <= 0.2``). The result's ``q`` is the encoder's
  position, ``v`` the motor's velocity (zero exactly while its friction holds it).

- With presliding (:class:`~frictune.model.lugre.Presliding`, LuGre friction) the friction
  is the bristles' ``sigma0 z + sigma1 z'``, ``z`` advanced exactly at the step's speed
  (:meth:`~frictune.model.lugre.Presliding.bristle_step`), and the viscous term and the
  velocity feedback implicit as above; the step must resolve the bristle spring
  (``sqrt(sigma0 / J) dt <= 0.2``).

Global error is O(dt); the tests show the rate against the event-driven simulator (rigid)
and against accurate integrations of the same equations (two-mass without friction: DOP853;
presliding: Radau).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import InputError
from ..model.lugre import Presliding
from ..model.resonance import Resonance
from ..model.sampling import SampledController, Sampling, own_pole
from ..model.schemes import Plant, Scheme
from .results import BatchResult
from .simulate import check_task

__all__ = ["simulate_batch", "step_note"]


def _torque_slope(sch: Scheme, qr, n: int):
    """Constant slope of the torque in ``v`` (both schemes are affine in ``v``)."""
    q = np.zeros(n)
    c0 = (np.zeros(n),) * sch.n_ctrl
    t0 = np.asarray(sch.torque(q, np.zeros(n), c0, qr), float)
    return np.asarray(sch.torque(q, np.ones(n), c0, qr), float) - t0


def step_note(scheme: Scheme, plants, dt: float) -> str | None:
    """A note when ``dt`` is long for the continuous loop on any of ``plants`` (the fastest
    linear pole ``w`` with ``w dt > 1``): the first-order step, not the loop, may be what
    blows up. None when the step is short enough."""
    from ..model.sampling import linear_poles

    w = max(float(np.max(np.abs(linear_poles(scheme.for_plant(p), p)))) for p in plants)
    if w * dt <= 1.0:
        return None
    return (f"note: the batch step --dt {dt:g} s is long for this loop (its fastest linear pole is {w:.3g} rad/s, "
            f"dt x pole = {w * dt:.3g}): rerun with --dt {0.2 / w:.2g} or --simulator exact before calling it unstable")


def simulate_batch(
    scheme: Scheme,
    plant: Plant,
    qr=1.0,
    q0=0.0,
    horizon: float = 2.0,
    dt: float = 1e-3,
    scenarios: pd.DataFrame | None = None,
    sampling: Sampling | None = None,
    resonance: Resonance | None = None,
    dt_out: float | None = None,
    presliding: Presliding | None = None,
) -> BatchResult:
    """Simulate N step responses at once on a fixed grid ``t = 0, dt, ..., horizon``.

    Parameters
    ----------
    scheme : Indri or Mallon
        Gains (and model parameters) may be arrays of shape (N,).
    plant : Plant
        ``J`` may be an array (N,); ``plant.friction`` may be a stacked model
        (:meth:`frictune.Friction.stack`).
    qr, q0 : float or ndarray (N,)
        Targets and initial positions [rad] (start at rest).
    horizon, dt : float
        Simulated time and step [s].
    scenarios : DataFrame, optional
        Table describing the scenarios (one row each), kept in the result.
    sampling : Sampling, optional
        Run the controller as a drive does (:mod:`frictune.model.sampling`): every ``Ts`` on
        the encoder reading, torque held in between; ``dt`` is then the plant's substep
        and must divide ``Ts``. Default: continuous-time controller.
    resonance : Resonance, optional
        A two-mass axis of total inertia ``plant.J`` (friction on the motor, the encoder
        where the resonance says); default: the rigid axis.
    dt_out : float, optional
        Output step [s], a multiple of ``dt`` (default ``dt``): a fine plant step over a
        long horizon without holding every step of every scenario.
    presliding : Presliding, optional
        LuGre friction on the (motor's) contact instead of the set-valued law.

    Returns
    -------
    BatchResult
    """
    check_task(horizon, dt, qr, q0)
    sch = scheme.for_plant(plant)
    f = plant.friction
    params = [plant.J, qr, q0, f.offset, f.positive.Fs, f.negative.Fs, *sch.gains().values(),
              *(v for v in sch._model_params().values() if v is not None)]
    n = max(np.size(p) for p in params)

    def full(x):
        return np.broadcast_to(np.asarray(x, float), (n,)).copy()

    J, qr_, q0_, off = full(plant.J), full(qr), full(q0), full(f.offset)
    Jm, Jl = (J, None) if resonance is None else (full(x) for x in resonance.inertias(J))
    if resonance is not None and resonance.frequency * dt > 0.2:
        raise InputError(f"step dt = {dt:g} s does not resolve the {resonance.frequency / (2 * np.pi):.4g} Hz "
                         f"resonance: give dt <= {0.2 / resonance.frequency:.3g} s")
    on_load = resonance is not None and resonance.encoder == "load"
    shaft_torque = None if resonance is None else resonance.shaft(J)
    if presliding is not None:
        s0, s1, wb = presliding.sigma0(f), full(presliding.sigma1(f, Jm)), presliding.frequency(f, Jm)
        if wb * dt > 0.2:
            raise InputError(f"step dt = {dt:g} s does not resolve the presliding of {presliding.displacement:.3g} rad: "
                             f"give dt <= {0.2 / wb:.3g} s")
    pos, neg = f.positive, f.negative
    steps = int(round(horizon / dt))
    keep = 1 if dt_out is None else int(round(dt_out / dt))
    if keep < 1 or abs(keep * dt - (dt_out or dt)) > 1e-9 * dt * keep or steps % keep:
        raise InputError(f"output step dt_out = {dt_out:g} s must be a multiple of dt = {dt:g} s dividing the "
                         f"horizon {horizon:g} s")
    a1, ac = full(_torque_slope(sch, qr_, n)), full(own_pole(sch, qr_))
    ctrl, every = None, 1
    if sampling is not None:
        every = int(round(sampling.Ts / dt))
        if every < 1 or abs(every * dt - sampling.Ts) > 1e-9 * sampling.Ts:
            raise InputError(f"plant step dt = {dt:g} s must divide the sample time Ts = {sampling.Ts:g} s")
        ctrl = SampledController(sch, sampling, q0_, qr_, n)
        a1 = np.zeros(n)  # the held torque does not depend on the plant's velocity
    if on_load:
        a1 = np.zeros(n)  # the torque follows the load's velocity: explicit in the motor's step
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(np.abs(ac * dt) > 1e-12, np.expm1(ac * dt) / ac, dt)

    q, v = q0_.copy(), np.zeros(n)
    z = np.zeros(n)  # bristle deflection (presliding)
    ql, vl = q0_.copy(), np.zeros(n)  # the load (two-mass axis): at rest with the motor, the shaft relaxed
    c = tuple(full(x) for x in sch.initial_state(q0_, 0.0, qr_))
    # time-major storage: each step writes contiguous rows (transposed once at the end)
    rows = steps // keep + 1
    Q = np.empty((rows, n))
    V = np.empty((rows, n))
    TAU = np.empty((rows, n))
    C = np.empty((rows, sch.n_ctrl, n))
    zero = np.zeros(n)
    # an unstable design overflows to inf/NaN: the metrics flag it as diverged
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(steps + 1):
            qe, ve = (ql, vl) if on_load else (q, v)  # what the encoder (and the controller) sees
            if ctrl is None:
                cmd = np.asarray(sch.torque(qe, ve, c, qr_), float)
                tau = np.asarray(sch.applied(cmd), float)
                slope = np.where(tau == cmd, a1, 0.0)  # beyond the limit the torque is constant
            elif k % every == 0:
                tau = ctrl.sample(qe)
                c = ctrl.c
                slope = a1
            if k % keep == 0:
                Q[k // keep], V[k // keep], TAU[k // keep] = qe, v, tau
                for i, ci in enumerate(c):
                    C[k // keep, i] = ci
            if k == steps:
                break
            shaft = 0.0 if resonance is None else shaft_torque(q, v, ql, vl)
            p = Jm * v + dt * (tau - slope * v - off - shaft)
            if presliding is None:
                vp = (p - dt * pos.curve(np.maximum(v, zero))) / (Jm + dt * (pos.B - slope))
                vn = (p + dt * neg.curve(np.maximum(-v, zero))) / (Jm + dt * (neg.B - slope))
                v_new = np.where(vp > 0, vp, np.where(vn < 0, vn, 0.0))
            else:  # the bristles at the step's speed, on the curve of the side it moves to
                ahead = v >= 0
                g = np.where(ahead, pos.curve(np.abs(v)), neg.curve(np.abs(v)))
                z_new = Presliding.bristle_step(z, v, g, s0, dt)
                p = p - dt * Presliding.force(z, z_new, v, s0, s1, dt)
                v_new = p / (Jm + dt * (np.where(ahead, pos.B, neg.B) - slope))
                z = z_new
            if ctrl is None:
                excess = tau - cmd if sch.saturates else 0.0
                dc = sch.controller_rhs(qe, ve, c, qr_, excess=excess)
                c = tuple(ci + phi * np.asarray(d, float) for ci, d in zip(c, dc))
            q = q + dt * v_new
            v = v_new
            if resonance is not None:  # the load: the same shaft torque, then its position (symplectic Euler)
                vl = vl + dt * shaft / Jl
                ql = ql + dt * vl
    t = np.linspace(0.0, steps * dt, rows)
    if scenarios is None:
        scenarios = pd.DataFrame({"J": J, **{k: full(val) for k, val in sch.gains().items()}, "qr": qr_})
    info = {"simulator": "batch", "scheme": sch.name, "dt": dt, "label": f"{sch.name}, {n} scenarios",
            "sampling": None if sampling is None else sampling.to_dict(),
            "resonance": None if resonance is None else resonance.to_dict(),
            "presliding": None if presliding is None else presliding.to_dict()}
    Q, V, TAU = Q.T, V.T, TAU.T  # (N, T) views, no copy
    C = C.transpose(2, 1, 0)
    return BatchResult(t, Q, V, TAU, C, qr_, q0_, scenarios, info)
