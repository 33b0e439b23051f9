"""Step-response metrics, computed once for one trajectory or a batch (time on the last axis).

Definitions (``e = q - qr``, ``step = qr - q0``):

- ``settling_time``: first time after which ``|e| <= band`` until the end (``None``/NaN
  when the last sample is outside the band). Default band: 2 % of ``|step|``.
- ``entry_time``: the first time ``|e| <= band`` (NaN if never); a run that enters its
  band and leaves it again settles later than it enters (stick-slip around the target).
- ``overshoot``: largest excursion past the target, in % of ``|step|`` (0 if none).
- ``final_error``: ``e`` at the end (signed) [rad].
- ``max_torque``: ``max |tau|`` [N m]. ``ise``: integral of ``e^2`` [rad^2 s];
  ``itae``: integral of ``t |e|`` [rad s^2].
- ``at_rest``: ``v == 0`` exactly over the last ``rest_window`` of the horizon (the exact
  simulators hold ``v = 0`` while stuck).
- ``stuck``: at rest and ``|final_error| > stuck_tol`` (default 1e-4 ``|step|``).
- ``diverged``: the error grew beyond 10 ``|step|`` or became non-finite (an unstable loop).
- ``limit_cycle`` (hunting): in the tail (last ``tail`` fraction of the horizon) the motion
  reverses direction at least twice, its peak-to-peak error exceeds ``stuck_tol``, and the
  amplitude does not decay: the second half of the tail keeps at least half of the first
  half's peak-to-peak. A decaying oscillation, a creep or a final stick are not cycles.
  Hunting slower than the tail (stick phases of seconds, a period of tens of seconds) is
  a cycle too: at least three rest phases after the start (``v == 0`` on two or more
  samples) outside ``stuck_tol`` on alternating sides of the target, not decaying (the
  last two at least half the first two), and the run does not end inside ``stuck_tol``.
- ``chatter`` and ``torque_rms``: the torque after settling, over the samples from the
  time the axis is in position for good (``|e| <= stuck_tol`` from then to the end, as
  a drive's in-position window) or, for a run that does not end in position, from the
  settling time; NaN when it never settles. The 2 % band alone would count the
  corrections of an approach that is still moving (an overshoot of 5 mrad reversing).
  ``chatter`` counts strict sign reversals of the torque between consecutive samples,
  per second of that window [1/s]; a torque within ``1e-6 max |tau|`` of zero has no
  sign and carries the last one, so round-off around an exact zero is no reversal. A
  sampled controller holds its torque between samples, so its reversals happen at
  sample instants and each is counted once. ``torque_rms`` is ``sqrt(sum tau_k^2 dt_k /
  window)`` over the same samples (left rectangles: exact for a held torque) [N m]. A
  design that has come to rest holding its position has ``chatter = 0``; Mallon's exact
  compensation at standstill toggles between about ``+Fs`` and ``-Fs`` (tens of
  reversals a second at 1 kHz, RMS about ``Fs``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Metrics", "step_metrics", "METRIC_NAMES"]

METRIC_NAMES = (
    "settling_time", "overshoot", "final_error", "max_torque", "ise", "itae",
    "at_rest", "stuck", "limit_cycle", "diverged", "chatter", "torque_rms", "entry_time",
)

#: A torque within this fraction of the run's largest |tau| has no sign (chatter count).
CHATTER_FLOOR = 1e-6


@dataclass(frozen=True)
class Metrics:
    """Metrics of one step response (see the module docstring for definitions)."""

    settling_time: float | None
    overshoot: float
    final_error: float
    max_torque: float
    ise: float
    itae: float
    at_rest: bool
    stuck: bool
    limit_cycle: bool
    diverged: bool
    band: float
    chatter: float = float("nan")
    torque_rms: float = float("nan")
    entry_time: float = float("nan")

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in (*METRIC_NAMES, "band")}

    def __str__(self) -> str:
        st = "never (within horizon)" if self.settling_time is None else f"{self.settling_time:.4g} s"
        rows = [
            ("settling time", f"{st} (band {self.band:.3g} rad)"),
            ("overshoot", f"{self.overshoot:.3g} %"),
            ("final error", f"{self.final_error:.3e} rad"),
            ("max |tau|", f"{self.max_torque:.4g} N m"),
            ("ISE", f"{self.ise:.4e} rad^2 s"),
            ("ITAE", f"{self.itae:.4e} rad s^2"),
            ("at rest at end", str(self.at_rest)),
            ("stuck with error", str(self.stuck)),
            ("limit cycle", str(self.limit_cycle)),
            ("diverged", str(self.diverged)),
            ("chatter", f"{self.chatter:.3g} sign changes/s after settling"),
            ("torque RMS", f"{self.torque_rms:.4g} N m after settling"),
        ]
        return "\n".join(f"{k:18} {v}" for k, v in rows)


def _trapz(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.sum(0.5 * (y[..., 1:] + y[..., :-1]) * np.diff(t), axis=-1)


def _reversals(v: np.ndarray, floor=0.0) -> np.ndarray:
    """Number of sign changes of ``v``, entries with ``|v| <= floor`` skipped (batch)."""
    s = np.where(np.abs(v) > floor, np.sign(v), 0.0)
    # carry the last non-zero direction across rest phases
    idx = np.where(s != 0, np.arange(s.shape[-1]), 0)
    idx = np.maximum.accumulate(idx, axis=-1)
    carried = np.take_along_axis(s, idx, axis=-1)
    changes = (carried[..., 1:] * carried[..., :-1]) < 0
    return changes.sum(axis=-1)


def step_metrics(
    t: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    tau: np.ndarray,
    qr,
    q0,
    band=None,
    stuck_tol=None,
    rest_window: float = 0.02,
    tail: float = 0.4,
) -> dict[str, np.ndarray]:
    """All metrics for trajectories ``q, v, tau`` of shape ``(T,)`` or ``(N, T)``.

    Parameters
    ----------
    t : ndarray, shape (T,)
        Sample times [s], increasing.
    q, v, tau : ndarray, shape (T,) or (N, T)
        Position [rad], velocity [rad/s] and applied torque [N m].
    qr, q0 : float or ndarray (N,)
        Target and initial position [rad].
    band : float or ndarray, optional
        Settling band [rad]; default 2 % of ``|qr - q0|``.
    stuck_tol : float or ndarray, optional
        Error [rad] above which a final rest counts as stuck; default 1e-4 ``|qr - q0|``.
    rest_window : float
        Fraction of the horizon that must be at rest for ``at_rest``.
    tail : float
        Fraction of the horizon examined for a limit cycle.

    Returns
    -------
    dict of ndarray, shape () or (N,)
    """
    with np.errstate(all="ignore"):  # diverged runs hold inf/NaN; they are flagged, not warned about
        return _step_metrics(t, q, v, tau, qr, q0, band, stuck_tol, rest_window, tail)


def _alternating_rests(v, e, tol) -> np.ndarray:
    """Per row: how many times the last run of consecutive rest phases (``v == 0`` on two
    or more samples, the one at the start excluded) outside ``tol`` changes side of the
    target, 0 when that run decays (its last two rests below half of its first two)."""
    out = np.zeros(v.shape[0], int)
    for i in range(v.shape[0]):
        idx = np.flatnonzero(v[i] == 0.0)
        if idx.size < 2:
            continue
        cut = np.flatnonzero(np.diff(idx) > 1)
        first, last = idx[np.r_[0, cut + 1]], idx[np.r_[cut, idx.size - 1]]
        keep = (last > first) & (first > 0)
        err = e[i, last[keep]]
        err = err[np.abs(err) > tol[i]]
        if err.size < 3:
            continue
        flips = np.flatnonzero(np.sign(err[1:]) == np.sign(err[:-1]))
        run = np.abs(err[(flips[-1] + 1 if flips.size else 0):])  # the last alternating run
        if run.size >= 3 and run[-2:].max() >= 0.5 * run[:2].max():
            out[i] = run.size - 1
    return out


def _step_metrics(t, q, v, tau, qr, q0, band, stuck_tol, rest_window, tail):
    t = np.asarray(t, float)
    q, v, tau = (np.atleast_2d(np.asarray(a, float)) for a in (q, v, tau))
    qr = np.broadcast_to(np.asarray(qr, float), q.shape[:1])
    q0 = np.broadcast_to(np.asarray(q0, float), q.shape[:1])
    step = qr - q0
    mag = np.abs(step)
    band = 0.02 * mag if band is None else np.broadcast_to(np.asarray(band, float), mag.shape)
    stuck_tol = 1e-4 * mag if stuck_tol is None else np.broadcast_to(np.asarray(stuck_tol, float), mag.shape)
    e = q - qr[:, None]
    ae = np.abs(e)
    T = t[-1] - t[0]

    outside = ~(ae <= band[:, None])  # NaN (a diverged run) is outside the band
    last_out = np.where(outside.any(axis=1), outside.shape[1] - 1 - np.argmax(outside[:, ::-1], axis=1), -1)
    settled = ~outside[:, -1]
    nxt = np.clip(last_out + 1, 0, t.size - 1)
    settling = np.where(settled, t[nxt] - t[0], np.nan)
    inside = ~outside
    entry = np.where(inside.any(axis=1), t[np.argmax(inside, axis=1)] - t[0], np.nan)

    direction = np.sign(step)
    past = np.max(direction[:, None] * e, axis=1)
    overshoot = np.where(mag > 0, np.maximum(past, 0.0) / np.where(mag > 0, mag, 1) * 100.0, 0.0)

    rest_mask = t >= t[-1] - rest_window * T
    at_rest = np.all(v[:, rest_mask] == 0.0, axis=1)
    final = e[:, -1]
    stuck = at_rest & (np.abs(final) > stuck_tol)

    tmask = t >= t[-1] - tail * T
    tt = t[tmask]
    half = tt[0] + 0.5 * (tt[-1] - tt[0])
    e_tail = e[:, tmask]
    first, second = e_tail[:, tt < half], e_tail[:, tt >= half]
    if first.shape[1] == 0 or second.shape[1] == 0:  # a run kept only up to its rest (compact)
        first = second = e_tail
    pp1 = first.max(axis=1) - first.min(axis=1)
    pp2 = second.max(axis=1) - second.min(axis=1)
    revs = _reversals(v[:, tmask])
    max_err = np.max(np.where(np.isfinite(e), ae, np.inf), axis=1)
    diverged = ~(max_err <= 10.0 * mag)
    slow = (_alternating_rests(v, e, stuck_tol) >= 2) & ~(ae[:, -1] <= stuck_tol)
    limit_cycle = (((revs >= 2) & (pp2 > stuck_tol) & (pp2 >= 0.5 * pp1)) | slow) & ~diverged
    stuck = stuck & ~diverged
    at_rest = at_rest & ~diverged

    # the torque after settling: from the in-position time (else the settling time) on
    off = ~(ae <= stuck_tol[:, None])
    last_off = np.where(off.any(axis=1), off.shape[1] - 1 - np.argmax(off[:, ::-1], axis=1), -1)
    start = np.where(~off[:, -1], np.clip(last_off + 1, 0, t.size - 1), nxt)
    after = (np.arange(t.size)[None, :] >= start[:, None]) & settled[:, None]
    floor = CHATTER_FLOOR * np.max(np.where(np.isfinite(tau), np.abs(tau), 0.0), axis=1, keepdims=True)
    flips = _reversals(np.where(after, tau, 0.0), floor)
    window = np.where(settled, t[-1] - t[start], np.nan)
    chatter = np.where(window > 0, flips / np.where(window > 0, window, 1.0), 0.0)
    dt = np.diff(t)
    sq = np.sum(np.where(after[:, :-1], tau[:, :-1] ** 2 * dt, 0.0), axis=1)
    rms = np.where(window > 0, np.sqrt(sq / np.where(window > 0, window, 1.0)), np.abs(tau[:, -1]))

    out = {
        "settling_time": settling,
        "overshoot": overshoot,
        "final_error": final,
        "max_torque": np.max(np.abs(tau), axis=1),
        "ise": _trapz(e**2, t),
        "itae": _trapz((t - t[0]) * ae, t),
        "at_rest": at_rest,
        "stuck": stuck,
        "limit_cycle": limit_cycle,
        "diverged": diverged,
        "band": band,
        "chatter": np.where(settled, chatter, np.nan),
        "torque_rms": np.where(settled, rms, np.nan),
        "entry_time": entry,
    }
    return out


def metrics_of(arrays: dict[str, np.ndarray], i: int = 0) -> Metrics:
    """The :class:`Metrics` of scenario ``i`` from :func:`step_metrics` output."""
    st = float(arrays["settling_time"][i])
    return Metrics(
        settling_time=None if np.isnan(st) else st,
        overshoot=float(arrays["overshoot"][i]),
        final_error=float(arrays["final_error"][i]),
        max_torque=float(arrays["max_torque"][i]),
        ise=float(arrays["ise"][i]),
        itae=float(arrays["itae"][i]),
        at_rest=bool(arrays["at_rest"][i]),
        stuck=bool(arrays["stuck"][i]),
        limit_cycle=bool(arrays["limit_cycle"][i]),
        diverged=bool(arrays["diverged"][i]),
        band=float(arrays["band"][i]),
        chatter=float(arrays["chatter"][i]),
        torque_rms=float(arrays["torque_rms"][i]),
        entry_time=float(arrays["entry_time"][i]),
    )
