"""The robust tuning task: plant uncertainty set, step, limits, objective, spec, gain bounds.

This module only *describes* the problem (validated at the boundary, before any solve);
:mod:`frictune.tune.nlp` transcribes it, :mod:`frictune.tune.verify` checks the answer.

Scenarios are the product ``inertias x friction scales x step directions``. The plant's
``J`` (and optionally its friction level) varies per scenario; the controller's model
(``Jhat``, ``bhat`` and, for Mallon's compensation, the friction model) is the nominal one
and is the same in every scenario.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import InputError, VerificationError
from ..friction import Friction
from ..sampling import POLE_LIMIT, Sampling
from ..schemes import DEFAULT_GAINS, SCHEMES, Indri, Mallon, Plant, Scheme

__all__ = [
    "parse_inertia_set",
    "parse_scale_set",
    "Spec",
    "TuneProblem",
    "default_bounds",
    "parse_bounds",
]


# --------------------------------------------------------------------------- inputs
def _float(text: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise InputError(f"{what}: '{text}' is not a number") from None
    if not math.isfinite(x):
        raise InputError(f"{what}: '{text}' must be finite")
    return x


def parse_inertia_set(text: "str | float | list | np.ndarray") -> np.ndarray:
    """Inertia set from ``"0.013:0.052:5"`` (range with a count, geometric spacing), a
    list ``"0.02,0.03"``, a file (one value a line, or comma separated; ``#`` comments)
    or a number/sequence.

    Parameters
    ----------
    text : str, float or sequence of float
        The set. A range ``lo:hi:n`` gives ``n`` values from ``lo`` to ``hi`` inclusive,
        geometrically spaced (an inertia ratio is what matters); ``lo:hi`` means
        ``lo:hi:5``.

    Returns
    -------
    ndarray
        Sorted unique positive inertias.

    Raises
    ------
    InputError
        Empty set, non-positive, non-finite or malformed values.

    Examples
    --------
    >>> parse_inertia_set("0.013:0.052:3").round(4).tolist()
    [0.013, 0.026, 0.052]
    """
    what = "inertia set"
    if isinstance(text, (int, float, np.floating)):
        vals = [float(text)]
    elif isinstance(text, (list, tuple, np.ndarray)):
        vals = [_float(str(x), what) for x in np.ravel(np.asarray(text, dtype=object))]
    else:
        s = str(text).strip()
        p = Path(s)
        if s and not any(ch in s for ch in ":,") and p.is_file():
            lines = [ln.split("#", 1)[0] for ln in p.read_text().splitlines()]
            s = ",".join(tok for ln in lines for tok in ln.replace(";", ",").split(",") if tok.strip())
            what = f"inertia file {p}"
        if not s:
            raise InputError(f"{what} is empty: give a range lo:hi:n, a list a,b,c or a file")
        if ":" in s:
            parts = s.split(":")
            if len(parts) not in (2, 3):
                raise InputError(f"{what} '{s}': a range is lo:hi:n (e.g. 0.013:0.052:5)")
            lo, hi = _float(parts[0], what), _float(parts[1], what)
            n = 5 if len(parts) == 2 else _float(parts[2], what)
            if n != int(n) or n < 1:
                raise InputError(f"{what} '{s}': the count n must be a positive integer")
            if lo <= 0 or hi <= 0:
                raise InputError(f"{what} '{s}': inertias must be > 0")
            if hi < lo:
                raise InputError(f"{what} '{s}': the range is empty (hi < lo)")
            vals = list(np.geomspace(lo, hi, int(n))) if n > 1 else [lo]
        else:
            vals = [_float(tok.strip(), what) for tok in s.split(",") if tok.strip()]
    if not vals:
        raise InputError(f"{what} is empty: give a range lo:hi:n, a list a,b,c or a file")
    arr = np.unique(np.asarray(vals, float))
    if np.any(arr <= 0):
        raise InputError(f"{what}: inertias must be > 0 (got {arr.min():g})")
    return arr


def parse_scale_set(text: "str | float | None") -> np.ndarray:
    """Friction-level set: ``"0.1"`` or ``"10%"`` means ``{0.9, 1.0, 1.1}`` (a +-10 %
    uncertainty on Fs and Fc), a list ``"0.9,1,1.1"`` is taken as given; ``None``: ``{1}``."""
    if text is None or str(text).strip() in ("", "0", "0%"):
        return np.array([1.0])
    s = str(text).strip()
    if "," in s:
        arr = np.unique([_float(t, "friction scale set") for t in s.split(",") if t.strip()])
    else:
        pct = s.endswith("%")
        d = _float(s.rstrip("%"), "friction uncertainty") / (100.0 if pct else 1.0)
        if not 0 < d < 1:
            raise InputError(f"friction uncertainty '{s}' must be between 0 and 100 %")
        arr = np.array([1.0 - d, 1.0, 1.0 + d])
    if np.any(arr <= 0):
        raise InputError("friction scales must be > 0")
    return arr


# --------------------------------------------------------------------------- bounds
def default_bounds(scheme: str, Jhat: float, drive_rate: float = 1000.0) -> dict[str, tuple[float, float]]:
    """Gain bounds a digital drive sampling at ``drive_rate`` Hz can realise.

    Observer poles (Indri's ``mu``, Mallon's ``L``) are kept below ``drive_rate`` rad/s
    (``|s| T <= 1`` at the sampling period ``T``), the PD poles below a fifth of that:
    ``sqrt(Kp) <= 0.2 fs``, ``Kv <= 0.4 fs`` (Indri), ``n1 <= Jhat (0.2 fs)^2``,
    ``n2 <= 0.4 fs Jhat`` (Mallon). Lower bounds are three decades lower.
    """
    fs = float(drive_rate)
    if not (math.isfinite(fs) and fs > 0):
        raise InputError(f"drive rate must be a positive number of Hz, got {drive_rate}")
    w = 0.2 * fs
    if scheme == "indri":
        ub = {"Kp": w**2, "Kv": 2 * w, "mu": fs}
    elif scheme == "mallon":
        ub = {"n1": Jhat * w**2, "n2": 2 * w * Jhat, "L": fs}
    else:
        raise InputError(f"unknown scheme '{scheme}': use one of {', '.join(SCHEMES)}")
    return {k: (u * 1e-3 if k != "Kp" and k != "n1" else u * 1e-6, u) for k, u in ub.items()}


def parse_bounds(text: str | None, scheme: str, base: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """Override bounds: ``"L=1:500,n1=0.01:5"``."""
    out = dict(base)
    if not text:
        return out
    for item in text.split(","):
        if not item.strip():
            continue
        if "=" not in item or ":" not in item:
            raise InputError(f"--bounds item '{item}' is not NAME=LO:HI (e.g. L=1:500)")
        k, rng = (s.strip() for s in item.split("=", 1))
        if k not in SCHEMES[scheme].gain_names:
            raise InputError(f"--bounds: '{k}' is not a gain of the {scheme} scheme")
        lo, hi = (_float(x, f"--bounds {k}") for x in rng.split(":", 1))
        if not 0 < lo <= hi:
            raise InputError(f"--bounds {k}={rng}: need 0 < lo <= hi")
        out[k] = (lo, hi)
    return out


# --------------------------------------------------------------------------- spec
@dataclass(frozen=True)
class Spec:
    """What verification demands of every scenario.

    Parameters
    ----------
    settle : float
        Settling time limit [s] (band: ``band`` x |step|).
    final_error : float
        Largest |q - qr| at the end of the verification horizon [rad]; a final rest
        with a larger error is "stuck".
    band : float
        Settling band as a fraction of |step| (default 2 %).
    overshoot : float or None
        Largest overshoot [%] (None: not checked).
    tau_tol : float
        Relative tolerance on |tau| <= tau_max (the NLP enforces it on its nodes only).
    gap_tol : float
        Largest relative difference between the NLP's predicted cost and the exact
        simulation's (per scenario, at the final eps), beyond which the prediction is
        reported as a failure.
    """

    settle: float = 0.5
    final_error: float = 1e-3
    band: float = 0.02
    overshoot: float | None = None
    tau_tol: float = 0.02
    gap_tol: float = 0.15

    def __post_init__(self) -> None:
        for k in ("settle", "final_error", "band", "tau_tol", "gap_tol"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"spec {k}={v!r} must be a positive number")
        if self.overshoot is not None and not (math.isfinite(self.overshoot) and self.overshoot >= 0):
            raise InputError(f"spec overshoot={self.overshoot!r} must be >= 0")


# --------------------------------------------------------------------------- problem
@dataclass
class TuneProblem:
    """A robust tuning problem (validated on construction).

    Parameters
    ----------
    scheme : {"indri", "mallon"}
        Control scheme.
    friction : Friction
        Nominal (identified) friction; the controller's model.
    inertias : array-like
        Plant inertias of the uncertainty set [kg m^2/rad].
    Jhat : float, optional
        The controller's model inertia; default: the geometric mean of the set's ends.
    bhat : float, optional
        Mallon's observer viscous coefficient; default: the mean of ``B+`` and ``B-``.
    r : float
        Mallon's compensation scale (1: exact).
    step : float
        Step size [rad] (> 0); ``directions`` (+1, -1) gives the signs tuned for.
    horizon : float
        Tuning horizon [s].
    tau_max : float, optional
        Actuator limit [N m]; default ``5 max(Fs)``. Must exceed the static friction.
    cost : {"ise", "itae"}
        Tracking cost (defined as in :mod:`frictune.metrics`).
    objective : {"worst", "mean"}
        Worst case over scenarios (epigraph) or mean.
    effort : float
        Weight of the effort term ``int (tau/tau_max)^2 dt`` added to each scenario cost.
    friction_scales : array-like
        Plant friction levels (Fs and Fc multiplied) in the set; ``[1]`` by default.
    bounds : dict, optional
        Gain bounds ``{name: (lo, hi)}``; default :func:`default_bounds`.
    drive_rate : float, optional
        Sampling rate of the drive [Hz] used for the default bounds; default ``1/Ts``
        with ``sampling``, else 1000 Hz.
    rule_margin : float
        Margin on the design rules (Mallon: ``L >= margin * L_rule``; Indri: Routh-Hurwitz
        ``a2 a1 >= margin a0``).
    stribeck_rule : bool
        Indri: also require the frozen-coefficient polynomial to be stable on the steepest
        Stribeck slope of every scenario (not only at ``d = 0``).
    spec : Spec
        Verification requirements.
    settle_constraint : float
        Impose the settling spec in the NLP: ``|q - qr| <= settle_constraint * band *
        |step|`` at every node after ``spec.settle`` (0 switches it off).
    intervals : int
        Shooting intervals over the horizon.
    eps : tuple of float
        Homotopy of smoothing widths [rad/s], large to small (last one is final).
    verify_horizon : float, optional
        Horizon of the exact verification; default ``max(5 s, 2.5 horizon)``.
    dense_factor : int
        Verification grid size as a multiple of the tuning inertias (>= 4).
    sampling : Sampling, optional
        The drive's digital implementation (:mod:`frictune.sampling`). The NLP then keeps
        every pole of the linearised closed loop of every tuning inertia, and the
        observer's own pole, inside ``|s| <= POLE_LIMIT / Ts``; the gains are verified in
        the sampled, quantised loop besides the continuous one.
    """

    scheme: str
    friction: Friction
    inertias: Any
    Jhat: float | None = None
    bhat: float | None = None
    r: float = 1.0
    step: float = 1.0
    directions: tuple = (1.0, -1.0)
    horizon: float = 2.0
    tau_max: float | None = None
    cost: str = "ise"
    objective: str = "worst"
    effort: float = 1e-3
    friction_scales: Any = (1.0,)
    bounds: dict | None = None
    drive_rate: float | None = None
    rule_margin: float = 1.2
    stribeck_rule: bool = True
    spec: Spec = field(default_factory=Spec)
    settle_constraint: float = 0.8
    intervals: int = 60
    eps: tuple = (0.05, 0.02, 0.01)
    verify_horizon: float | None = None
    dense_factor: int = 4
    sampling: Sampling | None = None

    def __post_init__(self) -> None:
        if self.scheme not in SCHEMES:
            raise InputError(f"unknown scheme '{self.scheme}': use one of {', '.join(SCHEMES)}")
        if not isinstance(self.friction, Friction):
            raise InputError("friction must be a Friction model (see frictune.load_friction)")
        self.inertias = parse_inertia_set(self.inertias)
        self.friction_scales = np.unique(np.asarray(self.friction_scales, float))
        if self.friction_scales.size == 0 or np.any(self.friction_scales <= 0):
            raise InputError("friction scales must be a non-empty set of positive numbers")
        self._check_positive("step", self.step, "a step of zero (or negative size) has nothing to tune; give --step > 0")
        self._check_positive("horizon", self.horizon)
        dirs = tuple(float(np.sign(d)) for d in self.directions)
        if not dirs or 0.0 in dirs:
            raise InputError("step directions must be +1 and/or -1")
        self.directions = tuple(dict.fromkeys(dirs))
        if self.Jhat is None:
            self.Jhat = float(np.sqrt(self.inertias[0] * self.inertias[-1]))
        self._check_positive("Jhat", self.Jhat)
        f = self.friction
        if self.bhat is None:
            self.bhat = 0.5 * (float(f.positive.B) + float(f.negative.B))
        if not (math.isfinite(self.bhat) and self.bhat >= 0):
            raise InputError(f"bhat={self.bhat} must be >= 0")
        if not (math.isfinite(self.r) and self.r >= 0):
            raise InputError(f"compensation scale r={self.r} must be >= 0")
        fs_max = self.static_friction * float(self.friction_scales.max())
        if self.tau_max is None:
            self.tau_max = round(5.0 * fs_max, 3)
        self._check_positive("tau_max", self.tau_max)
        if self.tau_max <= fs_max:
            raise InputError(
                f"tau_max={self.tau_max:g} N m is not above the static friction max(Fs)={fs_max:.4g} N m "
                f"(+ offset): the axis could never break away"
            )
        if self.cost not in ("ise", "itae"):
            raise InputError(f"cost '{self.cost}' must be 'ise' or 'itae'")
        if self.objective not in ("worst", "mean"):
            raise InputError(f"objective '{self.objective}' must be 'worst' or 'mean'")
        if not (math.isfinite(self.effort) and self.effort >= 0):
            raise InputError(f"effort weight {self.effort} must be >= 0")
        if self.sampling is not None and not isinstance(self.sampling, Sampling):
            raise InputError("sampling must be a frictune.sampling.Sampling")
        if self.sampling is not None and self.sampling.step > self.spec.final_error:
            res = self.sampling.step
            raise InputError(
                f"--final-error {self.spec.final_error:g} rad is finer than one encoder count ({res:.3g} rad): the "
                f"controller cannot see the error it is asked to remove; relax --final-error to >= {res:.3g} or use "
                f"an encoder with more than {2 * math.pi / self.spec.final_error:.0f} counts/rev"
            )
        if self.drive_rate is None:
            self.drive_rate = 1000.0 if self.sampling is None else 1.0 / self.sampling.Ts
        base = default_bounds(self.scheme, self.Jhat, self.drive_rate)
        if self.bounds:
            for k, (lo, hi) in self.bounds.items():
                if k not in base:
                    raise InputError(f"bounds: '{k}' is not a gain of the {self.scheme} scheme")
                if not 0 < lo <= hi:
                    raise InputError(f"bounds {k}=({lo}, {hi}): need 0 < lo <= hi")
            base.update(self.bounds)
        self.bounds = base
        if self.rule_margin < 1:
            raise InputError(f"rule margin {self.rule_margin} must be >= 1")
        if not (0 <= self.settle_constraint <= 1):
            raise InputError(f"settle_constraint={self.settle_constraint} must be in [0, 1]")
        if self.settle_constraint and self.spec.settle >= self.horizon:
            raise InputError(f"the settling spec {self.spec.settle:g} s must be shorter than the tuning horizon {self.horizon:g} s")
        if int(self.intervals) != self.intervals or self.intervals < 10:
            raise InputError(f"intervals={self.intervals} must be an integer >= 10")
        self.intervals = int(self.intervals)
        eps = tuple(float(e) for e in np.atleast_1d(self.eps))
        if not eps or any(not (math.isfinite(e) and e > 0) for e in eps):
            raise InputError(f"eps homotopy {self.eps} must be positive numbers")
        self.eps = eps
        if self.verify_horizon is None:
            self.verify_horizon = max(5.0, 2.5 * self.horizon)
        self._check_positive("verify_horizon", self.verify_horizon)
        if self.verify_horizon < self.horizon:
            raise InputError("the verification horizon must not be shorter than the tuning horizon")
        if int(self.dense_factor) < 4:
            raise InputError("the dense verification grid must have at least 4x the tuning inertias")
        if self.scheme == "mallon" and self.r == 1.0:
            lo, hi = self.bounds["L"]
            need = self.rule_margin * self.observer_rule()
            if need > hi:
                raise InputError(
                    f"Mallon's observer rule needs L >= {need:.4g} 1/s (margin {self.rule_margin:g}) but the "
                    f"bound is L <= {hi:g}: raise --drive-rate or --bounds L=..., or lower --rule-margin"
                )
            if self.sampling is not None and need > self.pole_radius:
                Ts = self.sampling.Ts
                raise InputError(
                    f"not realisable at Ts = {Ts * 1e3:g} ms: Mallon's observer rule needs L >= {need:.4g} 1/s, so an "
                    f"observer pole at least that fast, but |pole| Ts <= {POLE_LIMIT} allows only {self.pole_radius:.4g} "
                    f"1/s; it needs Ts <= {POLE_LIMIT / need:.3g} s (a {need / POLE_LIMIT:.0f} Hz sampling rate)"
                )

    @staticmethod
    def _check_positive(name: str, val: Any, msg: str | None = None) -> None:
        try:
            ok = math.isfinite(float(val)) and float(val) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError(msg or f"{name}={val!r} must be a positive number")

    def check_reachable(self) -> None:
        """Raise :class:`VerificationError` when no gains at all can meet the settling spec.

        A rigorous physical bound, cheap, before any solve: while moving towards the
        target the acceleration is at most ``(tau_max - Fc_min)/J`` (sliding friction is at
        least Fc), so covering ``(1 - band) |step|`` from rest takes at least
        ``sqrt(2 (1 - band) |step| J / (tau_max - Fc_min))``.
        """
        f = self.friction
        fc = min(float(f.positive.Fc), float(f.negative.Fc)) * float(self.friction_scales.min())
        fc = max(fc - abs(float(f.offset)), 0.0)
        J = float(self.inertias[-1])
        d = (1.0 - self.spec.band) * float(self.step)
        t_min = math.sqrt(2.0 * d * J / (float(self.tau_max) - fc))
        if t_min > self.spec.settle:
            raise VerificationError(
                f"no gains can settle within {self.spec.settle:g} s over this inertia set: at J={J:.4g} even full "
                f"torque tau_max={self.tau_max:g} N m needs {t_min:.3g} s to cover {d:.3g} rad; narrow --inertia, "
                f"raise --tau-max or relax --settle"
            )

    # ------------------------------------------------------------------ derived
    @property
    def pole_radius(self) -> float:
        """Fastest pole the sampled controller may have, ``POLE_LIMIT / Ts`` [1/s] (inf: continuous)."""
        return math.inf if self.sampling is None else POLE_LIMIT / self.sampling.Ts

    @property
    def static_friction(self) -> float:
        """Largest breakaway load of the nominal friction, offset included [N m]."""
        f = self.friction
        off = float(f.offset)
        return max(float(f.positive.Fs) + off, float(f.negative.Fs) - off)

    def observer_rule(self) -> float:
        """Mallon: the smallest ``L`` with ``Jhat L + bhat > max |g'|`` [1/s]."""
        return Mallon(1.0, 1.0, 1.0, Jhat=self.Jhat, bhat=self.bhat).observer_gain_rule(self.friction, self.Jhat)

    def plant(self, J: float, scale: float = 1.0) -> Plant:
        """The plant of one scenario (inertia ``J``, friction level ``scale``)."""
        f = self.friction if scale == 1.0 else self.friction.scaled(Fs=scale, Fc=scale)
        return Plant(J, f)

    def make_scheme(self, gains: dict[str, Any]) -> Scheme:
        """The scheme with ``gains`` (numbers or symbols) and the nominal controller model."""
        if self.scheme == "indri":
            return Indri(**gains, Jhat=self.Jhat)
        return Mallon(**gains, r=self.r, Jhat=self.Jhat, bhat=self.bhat, model_friction=self.friction)

    def scenarios(self, inertias: Any = None) -> pd.DataFrame:
        """One row per scenario: ``J``, friction ``scale``, target ``qr`` (from ``q0 = 0``)."""
        Js = self.inertias if inertias is None else np.asarray(inertias, float)
        rows = [
            {"J": float(J), "scale": float(s), "qr": d * float(self.step)}
            for J in Js for s in self.friction_scales for d in self.directions
        ]
        return pd.DataFrame(rows)

    def dense_inertias(self) -> np.ndarray:
        """Verification inertias: ``dense_factor`` x as many, geometric, ends included."""
        lo, hi = float(self.inertias[0]), float(self.inertias[-1])
        n = max(int(self.dense_factor) * self.inertias.size, 4)
        if lo == hi:
            return np.array([lo])
        return np.unique(np.concatenate([np.geomspace(lo, hi, n), self.inertias]))

    def linear_design(self) -> dict[str, float]:
        """Starting gains from a linear design (friction-free loop at ``Jhat``).

        The bandwidth ``w`` puts the initial step torque at half the limit: Indri
        ``Jhat Kp |step| = tau_max/2`` with ``Kp = w^2``, ``Kv = 2 w`` (critically damped)
        and the observer ``mu = 2 w``; Mallon ``n1 |step| + max(Fs) = tau_max/2`` with
        ``n1 = Jhat w^2``, ``n2 = 2 Jhat w - bhat`` and ``L`` the larger of ``5 w`` and
        the observer rule with its margin. Clipped into the bounds.
        """
        J, step, tmax = float(self.Jhat), float(self.step), float(self.tau_max)
        if self.scheme == "indri":
            w = math.sqrt(0.5 * tmax / (J * step))
            g = {"Kp": w * w, "Kv": 2 * w, "mu": 2 * w}
        else:
            avail = max(0.5 * tmax - self.static_friction, 0.1 * tmax)
            w = math.sqrt(avail / (J * step))
            n2 = max(2 * J * w - self.bhat, 0.2 * J * w)
            L = max(5 * w, 1.5 * self.rule_margin * self.observer_rule() if self.r == 1.0 else 0.0)
            g = {"n1": J * w * w, "n2": n2, "L": L}
        if self.sampling is not None:  # start well inside the sampled pole bound
            cap = 0.5 * self.pole_radius
            for k in ("mu", "L"):
                if k in g:
                    g[k] = min(g[k], cap)
        return {k: float(np.clip(v, *self.bounds[k])) for k, v in g.items()}

    def reference_gains(self) -> tuple[dict[str, float], str]:
        """Gains to compare against: the seed's (Mallon) or the hand-tuned set (Indri).

        The hand set for Indri (:data:`frictune.schemes.DEFAULT_GAINS`: critically damped
        PD at ``w`` = 30 rad/s, observer at ``5 w/3``) needs ``Jhat w^2 |step|`` of torque at
        the step; when that exceeds ``tau_max`` the same rule is used at the largest
        ``w`` the limit allows, so the comparison is between admissible designs.
        """
        g = dict(DEFAULT_GAINS[self.scheme])
        if self.scheme == "mallon":
            return g, "seed (n1=0.4, n2=0.02, L=80)"
        w = math.sqrt(g["Kp"])
        w_lim = math.sqrt(float(self.tau_max) / (float(self.Jhat) * float(self.step)))
        if w <= w_lim:
            return g, "hand-tuned (Kp=900, Kv=60, mu=50)"
        w = w_lim
        g = {"Kp": w * w, "Kv": 2 * w, "mu": 5 * w / 3}
        return g, f"hand rule at w={w:.3g} rad/s (Kp=w^2, Kv=2w, mu=5w/3; 900/60/50 exceeds tau_max)"

    def to_dict(self) -> dict[str, Any]:
        """The task, for GAINS.json."""
        return {
            "scheme": self.scheme, "inertias": self.inertias.tolist(), "Jhat": self.Jhat, "bhat": self.bhat,
            "r": self.r, "step": self.step, "directions": list(self.directions), "horizon": self.horizon,
            "tau_max": self.tau_max, "cost": self.cost, "objective": self.objective, "effort": self.effort,
            "friction_scales": self.friction_scales.tolist(),
            "bounds": {k: list(v) for k, v in self.bounds.items()}, "drive_rate": self.drive_rate,
            "rule_margin": self.rule_margin, "stribeck_rule": self.stribeck_rule,
            "settle_constraint": self.settle_constraint,
            "intervals": self.intervals, "eps": list(self.eps), "verify_horizon": self.verify_horizon,
            "spec": {k: getattr(self.spec, k) for k in ("settle", "final_error", "band", "overshoot", "tau_tol", "gap_tol")},
            "sampling": None if self.sampling is None else {**self.sampling.to_dict(), "pole_limit": POLE_LIMIT},
        }

    def with_(self, **changes: Any) -> "TuneProblem":
        """A copy with some fields changed (re-validated)."""
        return replace(self, **changes)
