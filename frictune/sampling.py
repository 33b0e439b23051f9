"""Digital implementation of a controller: sampling, encoder quantisation, hold, delay.

A drive runs the control law every ``Ts`` seconds on encoder counts; the torque is held
constant between samples (zero-order hold), optionally one sample late (computation
delay). The plant and its set-valued friction stay continuous between samples.

At sample ``k`` (``t_k = k Ts``)::

    q_m[k] = floor(q(t_k) / res) * res                 encoder reading (res = 2 pi / counts)
    v_m[k] = (q_m[k] - q_m[k-1]) / Ts                  backward difference (Indri's velocity),
             optionally low-pass filtered (first order, cut-off ``velocity_filter`` Hz)
    tau[k] = torque(q_m[k], v_m[k], c[k])              the scheme's own equation
    c[k+1] = c[k] + phi * controller_rhs(q_m[k], v_m[k], c[k])

``phi = Ts`` is forward Euler; ``phi = (e^{a Ts} - 1)/a`` (``a`` the controller state's own
coefficient, both schemes being affine in it) is the exact discretisation of the
controller/observer with its inputs held over the sample ("exact", the default). Indri's
observer is a pure integrator (``a = 0``): both choices coincide for it. Mallon's observer
has ``a = -(bhat/Jhat + L) - n2/Jhat``: forward Euler is unstable once ``|a| Ts > 2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = ["Sampling", "SampledController", "linear_poles", "realisability", "POLE_LIMIT"]

OBSERVERS = ("exact", "euler")


@dataclass(frozen=True)
class Sampling:
    """How the controller is implemented on the drive.

    Parameters
    ----------
    Ts : float
        Sample time [s].
    counts : int, optional
        Encoder counts per revolution (resolution ``2 pi / counts`` rad).
    resolution : float, optional
        Encoder resolution [rad/count] (instead of ``counts``); neither: no quantisation.
    delay : int
        Computation delay in samples (0: torque applied at the sample; 1: one sample later).
    velocity_filter : float, optional
        Cut-off [Hz] of a first-order low-pass on the differenced velocity.
    observer : {"exact", "euler"}
        Discretisation of the controller/observer state.
    """

    Ts: float
    counts: int | None = None
    resolution: float | None = None
    delay: int = 0
    velocity_filter: float | None = None
    observer: str = "exact"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.Ts) and self.Ts > 0):
            raise InputError(f"--sample-time must be a positive number of seconds, got {self.Ts}")
        if self.counts is not None and self.resolution is not None:
            raise InputError("give --encoder-counts or --encoder-resolution, not both")
        if self.counts is not None and not (float(self.counts).is_integer() and self.counts >= 2):
            raise InputError(f"--encoder-counts must be an integer >= 2, got {self.counts}")
        if self.resolution is not None and not (np.isfinite(self.resolution) and self.resolution > 0):
            raise InputError(f"--encoder-resolution must be a positive angle in rad, got {self.resolution}")
        if self.delay not in (0, 1):
            raise InputError(f"--delay must be 0 or 1 sample, got {self.delay}")
        if self.velocity_filter is not None and not (np.isfinite(self.velocity_filter) and self.velocity_filter > 0):
            raise InputError(f"--velocity-filter must be a positive cut-off in Hz, got {self.velocity_filter}")
        if self.observer not in OBSERVERS:
            raise InputError(f"--observer must be one of {', '.join(OBSERVERS)}, got {self.observer}")

    @property
    def step(self) -> float:
        """Encoder resolution [rad] (0: not quantised)."""
        if self.counts is not None:
            return 2 * math.pi / self.counts
        return float(self.resolution or 0.0)

    def measure(self, q):
        """Encoder reading of the position ``q`` (an incremental count: floor)."""
        res = self.step
        return q if res == 0 else np.floor(np.asarray(q) / res) * res

    def describe(self) -> str:
        enc = f"{self.counts} counts/rev" if self.counts else (f"{self.resolution:g} rad/count" if self.resolution else "ideal")
        filt = f", velocity filter {self.velocity_filter:g} Hz" if self.velocity_filter else ""
        return f"Ts = {self.Ts * 1e3:g} ms, encoder {enc}, delay {self.delay}, {self.observer} observer{filt}"

    def to_dict(self) -> dict:
        return {"Ts": self.Ts, "counts": self.counts, "resolution": self.resolution, "delay": self.delay,
                "velocity_filter": self.velocity_filter, "observer": self.observer}


class SampledController:
    """The discrete-time controller of a scheme: one call per sample, any batch size.

    Holds the controller state, the last encoder reading, the filtered velocity and the
    torque waiting out the delay.
    """

    def __init__(self, scheme, sampling: Sampling, q0, qr, n: int | None = None):
        self.sch, self.s, self.qr = scheme, sampling, qr
        shape = () if n is None else (n,)
        full = (lambda x: np.broadcast_to(np.asarray(x, float), shape).copy())
        self.c = tuple(full(x) for x in scheme.initial_state(q0, 0.0, qr))
        self.q_prev = sampling.measure(full(q0))
        self.v_f = full(0.0)
        self.pending = None
        Ts = sampling.Ts
        if sampling.observer == "euler":
            self.phi = full(Ts)
        else:
            z, o = full(0.0), full(1.0)
            a = np.asarray(scheme.controller_rhs(z, z, (o,) * scheme.n_ctrl, qr)[0], float) - \
                np.asarray(scheme.controller_rhs(z, z, (z,) * scheme.n_ctrl, qr)[0], float)
            with np.errstate(divide="ignore", invalid="ignore"):
                self.phi = np.where(np.abs(a * Ts) > 1e-12, np.expm1(a * Ts) / a, Ts)
        fc = sampling.velocity_filter
        self.alpha = 1.0 if fc is None else 1.0 - math.exp(-2 * math.pi * fc * Ts)

    def sample(self, q):
        """Read the encoder at ``q``, update, and return the torque to hold until the next sample."""
        with np.errstate(over="ignore", invalid="ignore"):  # unstable designs: flagged by the metrics
            return self._sample(q)

    def _sample(self, q):
        qm = self.s.measure(q)
        v_raw = (qm - self.q_prev) / self.s.Ts
        self.v_f = self.v_f + self.alpha * (v_raw - self.v_f)
        self.q_prev = qm
        tau = np.asarray(self.sch.torque(qm, self.v_f, self.c, self.qr), float)
        dc = self.sch.controller_rhs(qm, self.v_f, self.c, self.qr)
        self.c = tuple(ci + self.phi * np.asarray(d, float) for ci, d in zip(self.c, dc))
        if self.s.delay:
            out = tau * 0.0 if self.pending is None else self.pending
            self.pending = tau
            return out
        return tau


#: A pole faster than this fraction of the sampling rate (|lambda| Ts) is not realisable:
#: about a tenth of the sampling frequency, the usual rule for a digital loop.
POLE_LIMIT = 0.6


def linear_poles(scheme, plant) -> np.ndarray:
    """Poles [1/s] of the continuous closed loop linearised without Coulomb/Stribeck terms.

    The state is ``(q, v, c)``; friction keeps only its viscous part (mean of the two
    directions). The Jacobian is taken from the scheme's own equations (both are affine,
    so central differences are exact up to round-off).
    """
    sch = scheme.for_plant(plant)
    J = float(plant.J)
    B = 0.5 * (float(plant.friction.positive.B) + float(plant.friction.negative.B))
    n = 2 + sch.n_ctrl

    def f(x):
        c = tuple(x[2:])
        # the compensation's sign term is not linear: take it out (r = 0 for the linear part)
        tau = sch.torque(x[0], x[1], c, 0.0) - _sign_part(sch, x[0], c)
        return np.concatenate(([x[1], (tau - B * x[1]) / J], np.ravel(sch.controller_rhs(x[0], x[1], c, 0.0))))

    A = np.empty((n, n))
    h = 1e-6
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        A[:, j] = (f(e) - f(-e)) / (2 * h)
    return np.linalg.eigvals(A)


def _sign_part(sch, q, c):
    if not sch.switches:
        return 0.0
    return sch.r * sch.model_friction.coulomb_stribeck(sch.switching_signal(q, c))


def realisability(scheme, plant, sampling: Sampling) -> list[str]:
    """Why gains cannot run at ``sampling.Ts`` (empty when they can): which pole, how fast,
    what rate it would need; and forward-Euler observer instability."""
    Ts = sampling.Ts
    msgs = []
    for lam in sorted(linear_poles(scheme, plant), key=lambda x: -abs(x)):
        if abs(lam) * Ts > POLE_LIMIT:
            need = abs(lam) / POLE_LIMIT
            msgs.append(
                f"closed-loop pole at {lam.real:.4g}{lam.imag:+.4g}j 1/s is too fast for Ts = {Ts * 1e3:g} ms "
                f"(|pole| Ts = {abs(lam) * Ts:.3g} > {POLE_LIMIT}): it needs Ts <= {1 / need:.3g} s "
                f"(a {need:.0f} Hz sampling rate) or slower gains"
            )
    if sampling.observer == "euler":
        sch = scheme.for_plant(plant)
        z, o = 0.0, 1.0
        a = float(sch.controller_rhs(z, z, (o,) * sch.n_ctrl, 0.0)[0] - sch.controller_rhs(z, z, (z,) * sch.n_ctrl, 0.0)[0])
        if abs(1 + a * Ts) > 1:
            msgs.append(f"forward-Euler observer is unstable: its own pole {a:.4g} 1/s gives |1 + a Ts| = "
                        f"{abs(1 + a * Ts):.3g} > 1 at Ts = {Ts * 1e3:g} ms (needs Ts < {2 / abs(a):.3g} s, "
                        f"or the exact discretisation)")
    return msgs
