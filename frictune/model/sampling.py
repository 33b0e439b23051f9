"""Digital implementation of a controller: sampling, encoder quantisation, hold, delay.

A drive runs the control law every ``Ts`` seconds on encoder counts; the torque is held
constant between samples (zero-order hold), optionally one sample late (computation
delay). The plant and its set-valued friction stay continuous between samples.

At sample ``k`` (``t_k = k Ts``)::

    q_m[k] = floor(q(t_k) / res) * res                 encoder reading (res = 2 pi / counts)
    v_m[k] = (q_m[k] - q_m[k-1]) / Ts                  backward difference (Indri's velocity),
             optionally low-pass filtered (first order, cut-off ``velocity_filter`` Hz)
    tau[k] = torque(q_m[k], v_m[k], c[k])              the scheme's own equation (the command)
    tau_a  = clip(tau[k], -tau_max, tau_max)           the drive's current limit (the scheme's)
    c[k+1] = c[k] + phi * controller_rhs(q_m[k], v_m[k], c[k], excess = tau_a - tau[k])
    applied over [t_k, t_k+1): tau_a of sample k - delay          (0 before the first)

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

from ..errors import InputError

__all__ = ["Sampling", "SampledController", "check_velocity_filter", "checked_sampling_doc", "linear_matrix",
           "linear_poles", "char_poly3", "disk_conditions", "own_pole", "realisability", "POLE_LIMIT", "MAX_DELAY",
           "velocity_estimate", "hold", "angle_text"]


def angle_text(x: float, count: float = 0.0) -> str:
    """``"0.000192 rad (2 counts)"``: an angle [rad] for messages, in encoder counts too
    when ``count`` (one count [rad], :attr:`Sampling.step`) is positive."""
    return f"{x:.3g} rad" + (f" ({x / count:.3g} counts)" if count > 0 else "")

OBSERVERS = ("exact", "euler")
#: the longest computation delay a drive is modelled with [samples]
MAX_DELAY = 3
#: Largest encoder count per revolution accepted (a 32-bit counter).
MAX_COUNTS = 2**32


def check_velocity_filter(cutoff: float | None, Ts: float, filter_name: str = "--velocity-filter",
                          ts_name: str = "--sample-time") -> None:
    """The velocity filter's cut-off must lie below the Nyquist frequency ``0.5 / Ts`` (the
    one check of simulate, tune, study and export; the names say where each value came
    from)."""
    if cutoff is not None and Ts > 0 and cutoff >= 0.5 / Ts:
        raise InputError(f"{filter_name} {cutoff:g} Hz is at or above the Nyquist frequency {0.5 / Ts:g} Hz of "
                         f"{ts_name} {Ts:g} s; give a lower cut-off")


def checked_sampling_doc(doc, where: str) -> dict:
    """A ``task.sampling`` object of a GAINS.json checked key by key (``where``: e.g.
    ``"g.json: task.sampling"``); returns it with its numbers as ``float``/``int``."""
    from ..validate import describe, integer, real

    if not isinstance(doc, dict) or "Ts" not in doc:
        raise InputError(f"{where}: {describe(doc)} is not an object with Ts")
    out = dict(doc)
    out["Ts"] = real(doc["Ts"], f"{where}.Ts", positive=True, unit="s")
    if doc.get("counts") is not None:
        out["counts"] = integer(doc["counts"], f"{where}.counts", lo=2, hi=MAX_COUNTS)
    if doc.get("resolution") is not None:
        out["resolution"] = real(doc["resolution"], f"{where}.resolution", positive=True, unit="rad/count")
    if out.get("counts") is not None and out.get("resolution") is not None:
        raise InputError(f"{where}: has both counts and resolution; keep one (set the other to null)")
    if doc.get("delay") is not None:
        out["delay"] = integer(doc["delay"], f"{where}.delay", lo=0, hi=MAX_DELAY)
    if doc.get("velocity_filter") is not None:
        out["velocity_filter"] = real(doc["velocity_filter"], f"{where}.velocity_filter", positive=True, unit="Hz")
        check_velocity_filter(out["velocity_filter"], out["Ts"], f"{where}.velocity_filter", f"{where}.Ts")
    if doc.get("observer") is not None and doc["observer"] not in OBSERVERS:
        raise InputError(f"{where}.observer: {describe(doc['observer'])} is not a discretisation (use "
                         f"{' or '.join(OBSERVERS)})")
    if doc.get("pole_limit") is not None:
        out["pole_limit"] = real(doc["pole_limit"], f"{where}.pole_limit", positive=True)
    return out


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
        Computation delay in samples, 0 to :data:`MAX_DELAY` (0: torque applied at the
        sample; 1: one sample later, ...).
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
        from ..validate import integer

        object.__setattr__(self, "delay", integer(self.delay, "--delay", lo=0, hi=MAX_DELAY))
        if self.velocity_filter is not None and not (np.isfinite(self.velocity_filter) and self.velocity_filter > 0):
            raise InputError(f"--velocity-filter must be a positive cut-off in Hz, got {self.velocity_filter}")
        if self.observer not in OBSERVERS:
            raise InputError(f"--observer must be one of {', '.join(OBSERVERS)}, got {self.observer}")
        check_velocity_filter(self.velocity_filter, self.Ts)

    @property
    def step(self) -> float:
        """Encoder resolution [rad] (0: not quantised)."""
        if self.counts is not None:
            return 2 * math.pi / self.counts
        return float(self.resolution or 0.0)

    def output_step(self, dt: float) -> float:
        """The step nearest ``dt`` that divides ``Ts`` (outputs on every sample)."""
        return self.Ts / max(1, round(self.Ts / dt))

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


def velocity_estimate(qm, q_prev, v_f, Ts, alpha):
    """The drive's velocity: the backward difference of the encoder reading through a
    first-order low-pass (``alpha = 1``: no filter). Numbers, arrays, CasADi symbols; the
    compiled engine compiles it as it stands."""
    return v_f + alpha * ((qm - q_prev) / Ts - v_f)


def hold(tau, pending, delay):
    """The torque applied over this sample: ``tau`` itself (``delay`` 0), else the oldest
    of the ``delay`` torques waiting in ``pending`` (a list or array, shifted in place,
    ``tau`` joining at its end). Compiled as it stands by the engine."""
    if delay == 0:
        return tau
    out = pending[0]
    for i in range(delay - 1):
        pending[i] = pending[i + 1]
    pending[delay - 1] = tau
    return out


class SampledController:
    """The discrete-time controller of a scheme: one call per sample, any batch size.

    Holds the controller state, the last encoder reading, the filtered velocity and the
    torques waiting out the delay (``pending``, oldest first). The torque it returns is the
    one the plant receives: the command clipped at the scheme's ``tau_max``, the observer
    fed that clipped torque (:meth:`~frictune.model.schemes.Scheme.applied`).
    """

    def __init__(self, scheme, sampling: Sampling, q0, qr, n: int | None = None):
        self.sch, self.s, self.qr = scheme, sampling, qr
        shape = () if n is None else (n,)
        full = (lambda x: np.broadcast_to(np.asarray(x, float), shape).copy())
        self.c = tuple(full(x) for x in scheme.initial_state(q0, 0.0, qr))
        self.q_prev = sampling.measure(full(q0))
        self.v_f = full(0.0)
        self.pending = [full(0.0) for _ in range(sampling.delay)]  # before the first torque: 0
        Ts = sampling.Ts
        if sampling.observer == "euler":
            self.phi = full(Ts)
        else:
            a = full(own_pole(scheme, qr))
            with np.errstate(divide="ignore", invalid="ignore"):
                self.phi = np.where(np.abs(a * Ts) > 1e-12, np.expm1(a * Ts) / a, Ts)
        fc = sampling.velocity_filter
        self.alpha = 1.0 if fc is None else 1.0 - math.exp(-2 * math.pi * fc * Ts)

    def sample(self, q):
        """Read the encoder at ``q``, update, and return the torque to hold until the next sample."""
        with np.errstate(over="ignore", invalid="ignore"):  # unstable designs: flagged by the metrics
            return self._sample(q)

    def _sample(self, q):
        return self.step(self.s.measure(q))

    def step(self, qm):
        """One sample from the encoder reading ``qm`` [rad] (already quantised, as the drive
        reads it): update the state and return the torque to hold. Numbers, arrays or
        CasADi symbols: :mod:`frictune.codegen.export` generates the drive's C code from this."""
        self.v_f = velocity_estimate(qm, self.q_prev, self.v_f, self.s.Ts, self.alpha)
        self.q_prev = qm
        tau = self.sch.torque(qm, self.v_f, self.c, self.qr)
        applied = self.sch.applied(tau)
        excess = applied - tau if self.sch.saturates else 0.0
        dc = self.sch.controller_rhs(qm, self.v_f, self.c, self.qr, excess=excess)
        self.c = tuple(ci + self.phi * d for ci, d in zip(self.c, dc))
        return hold(applied, self.pending, self.s.delay)


#: A pole faster than this fraction of the sampling rate (|lambda| Ts) is not realisable:
#: about a tenth of the sampling frequency, the usual rule for a digital loop.
POLE_LIMIT = 0.6


def own_pole(scheme, qr=0.0):
    """The controller state's own coefficient ``a`` in ``c' = a c + ...`` [1/s].

    Both schemes are affine in their one controller state, so ``a`` is the difference of
    :meth:`~frictune.model.schemes.Scheme.controller_rhs` at ``c = 1`` and ``c = 0`` (exact, and
    valid for numbers, arrays and CasADi symbols alike).
    """
    z, o = 0.0 * qr, 1.0 + 0.0 * qr
    n = scheme.n_ctrl
    return scheme.controller_rhs(z, z, (o,) * n, qr)[0] - scheme.controller_rhs(z, z, (z,) * n, qr)[0]


def linear_matrix(scheme, plant) -> list:
    """System matrix ``A`` (rows of lists) of the closed loop linearised without the
    Coulomb/Stribeck terms; the state is ``(q, v, c)``.

    Friction keeps only its viscous part (mean of the two directions) and Mallon's
    compensation its linear part (``r = 0``). Both loops are then affine in the state, so
    column ``j`` is exactly ``f(e_j) - f(0)``: no finite differences, and the gains may be
    CasADi symbols (the tuning NLP bounds these poles with :func:`disk_conditions`).
    """
    sch = scheme.for_plant(plant).linear_part()
    J = plant.J
    B = 0.5 * (plant.friction.positive.B + plant.friction.negative.B)
    n = 2 + sch.n_ctrl

    def f(x):
        c = tuple(x[2:])
        tau = sch.torque(x[0], x[1], c, 0.0, eps=1.0)  # smooth, so r = 0 removes it exactly
        return [x[1], (tau - B * x[1]) / J, *sch.controller_rhs(x[0], x[1], c, 0.0)]

    f0 = f([0.0] * n)
    cols = [f([1.0 if i == j else 0.0 for i in range(n)]) for j in range(n)]
    return [[cols[j][i] - f0[i] for j in range(n)] for i in range(n)]


def linear_poles(scheme, plant) -> np.ndarray:
    """Poles [1/s] of the continuous closed loop of :func:`linear_matrix`."""
    A = np.array(linear_matrix(scheme, plant), dtype=float)
    return np.linalg.eigvals(A)


def char_poly3(A) -> tuple:
    """Coefficients ``(a2, a1, a0)`` of ``det(s I - A) = s^3 + a2 s^2 + a1 s + a0`` of a
    3 x 3 matrix (lists of numbers or CasADi symbols)."""
    tr = A[0][0] + A[1][1] + A[2][2]
    minors = (A[0][0] * A[1][1] - A[0][1] * A[1][0]) + (A[0][0] * A[2][2] - A[0][2] * A[2][0]) \
        + (A[1][1] * A[2][2] - A[1][2] * A[2][1])
    det = A[0][0] * (A[1][1] * A[2][2] - A[1][2] * A[2][1]) - A[0][1] * (A[1][0] * A[2][2] - A[1][2] * A[2][0]) \
        + A[0][2] * (A[1][0] * A[2][1] - A[1][1] * A[2][0])
    return -tr, minors, -det


def disk_conditions(coeffs, radius) -> list:
    """Expressions that are all > 0 exactly when every root of ``s^3 + a2 s^2 + a1 s + a0``
    lies inside ``|s| < radius``.

    The roots of ``p`` lie in that disk iff ``p(radius z)/radius^3 = z^3 + b2 z^2 + b1 z +
    b0`` is Schur stable; Jury's test for a monic cubic: ``P(1) > 0``, ``-P(-1) > 0`` and
    ``1 - b0^2 > |b0 b2 - b1|`` (which implies ``|b0| < 1``); the last is split in two so
    every expression is smooth. Works on numbers and CasADi symbols.
    """
    a2, a1, a0 = coeffs
    b2, b1, b0 = a2 / radius, a1 / radius**2, a0 / radius**3
    m = b0 * b2 - b1
    return [1 + b2 + b1 + b0, 1 - b2 + b1 - b0, 1 - b0 * b0 - m, 1 - b0 * b0 + m]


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
        a = float(own_pole(scheme.for_plant(plant)))
        if abs(1 + a * Ts) > 1:
            msgs.append(f"forward-Euler observer is unstable: its own pole {a:.4g} 1/s gives |1 + a Ts| = "
                        f"{abs(1 + a * Ts):.3g} > 1 at Ts = {Ts * 1e3:g} ms (needs Ts < {2 / abs(a):.3g} s, "
                        f"or the exact discretisation)")
    return msgs
