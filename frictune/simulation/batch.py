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

Global error is O(dt); the tests show the rate against the event-driven simulator.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..errors import InputError
from ..model.sampling import SampledController, Sampling, own_pole
from ..model.schemes import Plant, Scheme
from .results import BatchResult
from .simulate import check_task

__all__ = ["simulate_batch"]


def _torque_slope(sch: Scheme, qr, n: int):
    """Constant slope of the torque in ``v`` (both schemes are affine in ``v``)."""
    q = np.zeros(n)
    c0 = (np.zeros(n),) * sch.n_ctrl
    t0 = np.asarray(sch.torque(q, np.zeros(n), c0, qr), float)
    return np.asarray(sch.torque(q, np.ones(n), c0, qr), float) - t0


def simulate_batch(
    scheme: Scheme,
    plant: Plant,
    qr=1.0,
    q0=0.0,
    horizon: float = 2.0,
    dt: float = 1e-3,
    scenarios: pd.DataFrame | None = None,
    sampling: Sampling | None = None,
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
    pos, neg = f.positive, f.negative
    steps = int(round(horizon / dt))
    a1, ac = full(_torque_slope(sch, qr_, n)), full(own_pole(sch, qr_))
    ctrl, every = None, 1
    if sampling is not None:
        every = int(round(sampling.Ts / dt))
        if every < 1 or abs(every * dt - sampling.Ts) > 1e-9 * sampling.Ts:
            raise InputError(f"plant step dt = {dt:g} s must divide the sample time Ts = {sampling.Ts:g} s")
        ctrl = SampledController(sch, sampling, q0_, qr_, n)
        a1 = np.zeros(n)  # the held torque does not depend on the plant's velocity
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(np.abs(ac * dt) > 1e-12, np.expm1(ac * dt) / ac, dt)

    q, v = q0_.copy(), np.zeros(n)
    c = tuple(full(x) for x in sch.initial_state(q0_, 0.0, qr_))
    # time-major storage: each step writes contiguous rows (transposed once at the end)
    Q = np.empty((steps + 1, n))
    V = np.empty((steps + 1, n))
    TAU = np.empty((steps + 1, n))
    C = np.empty((steps + 1, sch.n_ctrl, n))
    zero = np.zeros(n)
    # an unstable design overflows to inf/NaN: the metrics flag it as diverged
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(steps + 1):
            if ctrl is None:
                cmd = np.asarray(sch.torque(q, v, c, qr_), float)
                tau = np.asarray(sch.applied(cmd), float)
                slope = np.where(tau == cmd, a1, 0.0)  # beyond the limit the torque is constant
            elif k % every == 0:
                tau = ctrl.sample(q)
                c = ctrl.c
                slope = a1
            Q[k], V[k], TAU[k] = q, v, tau
            for i, ci in enumerate(c):
                C[k, i] = ci
            if k == steps:
                break
            p = J * v + dt * (tau - slope * v - off)
            vp = (p - dt * pos.curve(np.maximum(v, zero))) / (J + dt * (pos.B - slope))
            vn = (p + dt * neg.curve(np.maximum(-v, zero))) / (J + dt * (neg.B - slope))
            v_new = np.where(vp > 0, vp, np.where(vn < 0, vn, 0.0))
            if ctrl is None:
                excess = tau - cmd if sch.saturates else 0.0
                dc = sch.controller_rhs(q, v, c, qr_, excess=excess)
                c = tuple(ci + phi * np.asarray(d, float) for ci, d in zip(c, dc))
            q = q + dt * v_new
            v = v_new
    t = np.linspace(0.0, steps * dt, steps + 1)
    if scenarios is None:
        scenarios = pd.DataFrame({"J": J, **{k: full(val) for k, val in sch.gains().items()}, "qr": qr_})
    info = {"simulator": "batch", "scheme": sch.name, "dt": dt, "label": f"{sch.name}, {n} scenarios",
            "sampling": None if sampling is None else sampling.to_dict()}
    Q, V, TAU = Q.T, V.T, TAU.T  # (N, T) views, no copy
    C = C.transpose(2, 1, 0)
    return BatchResult(t, Q, V, TAU, C, qr_, q0_, scenarios, info)
