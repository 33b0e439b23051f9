"""The robust tuning task: plant uncertainty set, step, limits, objective, spec, gain bounds.

This module only *describes* the problem (validated at the boundary, before any solve);
:mod:`frictune.tune.transcription.nlp` transcribes it, :mod:`frictune.tune.verify` checks the answer.

Scenarios are the product ``inertias x friction scales x step directions x move sizes``.
The plant's ``J`` (and optionally its friction level) varies per scenario; the
controller's model (``Jhat``, ``bhat`` and, for Mallon's compensation, the friction model)
is the nominal one and is the same in every scenario. Every move is judged against its
in-position window (:meth:`TuneProblem.window`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import InputError, VerificationError
from ..model.friction import Friction
from ..model.lugre import Presliding
from ..model.resonance import Resonance
from ..model.sampling import POLE_LIMIT, Sampling
from ..model.schemes import SCHEMES, Plant, Scheme, make_scheme
from ..verification.verdict import Criteria
from ..validate import (MAX_MAGNITUDE, MAX_SET_SIZE, check_simulation, check_window_floor,
                        list_items, parse_pairs, real, real_text)

__all__ = [
    "parse_inertia_set",
    "parse_scale_set",
    "parse_moves",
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
    return real(x, what)  # also refuses magnitudes no drive has (1e300)


def _set_values(s: str, what: str, noun: str, example: str, count: int | None = None) -> list[float]:
    """The values of a set written ``lo:hi:n`` (``n`` geometric values; ``lo:hi`` takes
    ``count`` when given) or ``a,b,c``: the range checked before its values are made."""
    if ":" not in s:
        return [_float(tok, what) for tok in list_items(s, what, example.replace(":", ",").rsplit(",", 1)[0])]
    parts = s.split(":")
    if len(parts) not in ((2, 3) if count is not None else (3,)):
        raise InputError(f"{what} '{s}': a range is lo:hi:n (e.g. {example})")
    lo, hi = _float(parts[0], what), _float(parts[1], what)
    n = count if len(parts) == 2 else _float(parts[2], what)
    if n != int(n) or n < 1:
        raise InputError(f"{what} '{s}': the count n must be a positive integer")
    if n > MAX_SET_SIZE:  # refused before the values are made
        raise InputError(f"{what} '{s}': {int(n):,} {noun}; a set holds at most {MAX_SET_SIZE} (each one is "
                         "an exact simulation and, when tuning, an NLP scenario); give a smaller n")
    if lo <= 0 or hi <= 0:
        raise InputError(f"{what} '{s}': {noun} must be > 0")
    if hi < lo:
        raise InputError(f"{what} '{s}': the range is empty (hi < lo); give lo:hi:n with lo <= hi")
    if (n == 1) != (lo == hi):  # one value from two ends, or n copies of one: not what was meant
        raise InputError(f"{what} '{s}': " + ("n = 1 keeps lo and drops hi" if n == 1 else f"lo = hi gives {int(n)} "
                         "equal values") + f"; give lo < hi with n >= 2, or the one value alone")
    return list(np.geomspace(lo, hi, int(n))) if n > 1 else [lo]


def parse_inertia_set(text: "str | float | list | np.ndarray", option: str | None = None) -> np.ndarray:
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
    what = option or "inertia set"
    if isinstance(text, (int, float, np.floating)):
        vals = [float(text)]
    elif isinstance(text, (list, tuple, np.ndarray)):
        vals = [_float(str(x), what) for x in np.ravel(np.asarray(text, dtype=object))]
    else:
        s = str(text).strip()
        p = Path(s)
        if s and not any(ch in s for ch in ":,") and p.is_file():
            try:
                text_ = p.read_text(encoding="utf-8-sig") if p.stat().st_size <= 2**20 else None
            except (OSError, UnicodeDecodeError):
                text_ = None
            if text_ is None:
                raise InputError(f"inertia file {p}: not a text file of at most 1 MiB with one inertia a line")
            lines = [ln.split("#", 1)[0] for ln in text_.splitlines()]
            s = ",".join(tok for ln in lines for tok in ln.replace(";", ",").split(",") if tok.strip())
            what = f"inertia file {p}" + (f" ({option})" if option else "")
        elif s and not any(ch in s for ch in ":,") and _looks_like_a_file(s):
            raise InputError(f"{what} {s}: no such inertia file, and not a number; give a range lo:hi:n, a list "
                             "a,b,c or a file of inertias")
        if not s:
            raise InputError(f"{what} is empty: give a range lo:hi:n, a list a,b,c or a file")
        vals = _set_values(s, what, "inertias", "0.013:0.052:5", count=5)
    if not vals:
        raise InputError(f"{what} is empty: give a range lo:hi:n, a list a,b,c or a file")
    if len(vals) > MAX_SET_SIZE:
        raise InputError(f"{what}: {len(vals):,} inertias; a set holds at most {MAX_SET_SIZE}")
    arr = np.unique(np.asarray(vals, float))
    if np.any(arr <= 0):
        raise InputError(f"{what}: inertias must be > 0 (got {arr.min():g})")
    return arr


def _looks_like_a_file(text: str) -> bool:
    """A word that is meant as a file name, not a number (``inertias.txt``, ``./J``)."""
    try:
        float(text)
        return False
    except ValueError:
        return any(ch in text for ch in "/\\") or "." in text.strip(".") and not text.replace(".", "").isdigit()


def parse_scale_set(text: "str | float | None", option: str = "friction uncertainty") -> np.ndarray:
    """Friction-level set: ``"0.1"`` or ``"10%"`` means ``{0.9, 1.0, 1.1}`` (a +-10 %
    uncertainty on Fs and Fc), a list ``"0.9,1,1.1"`` (factors) is taken as given;
    ``None``: ``{1}``. ``option`` names the source in messages (``"--friction-uncertainty"``)."""
    if text is None or str(text).strip() in ("", "0", "0%"):
        return np.array([1.0])
    s = str(text).strip()
    if "," in s:
        arr = np.unique([_float(t, f"{option} {s}: factor") for t in list_items(s, option, "0.9,1,1.1")])
        if arr.size == 0:
            raise InputError(f"{option} {s}: no factors; give a list of factors such as 0.9,1,1.1 or a percentage")
        if np.any(arr <= 0):
            raise InputError(f"{option} {s}: the factors on Fs and Fc must be > 0 (got {arr.min():g}), e.g. 0.9,1,1.1")
    else:
        pct = s.endswith("%")
        d = _float(s.removesuffix("%"), f"{option} {s}") / (100.0 if pct else 1.0)
        if not 0 < d < 1:
            raise InputError(f"{option} {s}: an uncertainty must be between 0 and 100 % (e.g. 10% for the factors "
                             "0.9, 1, 1.1), or give a list of factors")
        arr = np.array([1.0 - d, 1.0, 1.0 + d])
    return arr


def parse_moves(text: "str | float | list | tuple | np.ndarray | None", largest: float = 1.0) -> np.ndarray:
    """Move sizes [rad] from ``"1e-3:1:4"`` (``n`` geometric sizes from ``lo`` to ``hi``), a
    list ``"0.001,0.1,1"`` or numbers; ``None``: :data:`DEFAULT_MOVES` sizes from ``1e-3 x
    largest`` to ``largest``. Sizes are magnitudes (the directions are their own set).

    Examples
    --------
    >>> parse_moves(None).tolist()
    [0.001, 0.01, 0.1, 1.0]
    """
    what = "--moves"
    if text is None:
        lo, hi = 1e-3 * abs(float(largest)), abs(float(largest))
        vals = list(np.geomspace(lo, hi, DEFAULT_MOVES))
    elif isinstance(text, (int, float, np.floating)) and not isinstance(text, bool):
        vals = [_float(str(text), what)]
    elif isinstance(text, (list, tuple, np.ndarray)):
        vals = [_float(str(x), what) for x in np.ravel(np.asarray(text, dtype=object))]
    else:
        s = str(text).strip()
        if not s:
            raise InputError(f"{what} is empty: give lo:hi:n (geometric sizes) or a list a,b,c in rad")
        vals = _set_values(s, what, "move sizes", "0.001:1:4")
    if not vals:
        raise InputError(f"{what} is empty: give lo:hi:n (geometric sizes) or a list a,b,c in rad")
    if len(vals) > MAX_SET_SIZE:
        raise InputError(f"{what}: {len(vals):,} moves; a set holds at most {MAX_SET_SIZE}")
    arr = np.unique(np.round(np.asarray(vals, float), 15))
    if np.any(arr <= 0):
        raise InputError(f"{what}: move sizes must be > 0 rad (got {arr.min():g}); the directions are --direction")
    return arr


#: sizes of the default move set, from 1e-3 x the largest move to the largest
DEFAULT_MOVES = 4


# --------------------------------------------------------------------------- bounds
def check_verify_horizon(verify_horizon: float, horizon: float) -> None:
    """The exact verification runs at least as long as the tuning horizon (the CLI's check and
    :meth:`TuneProblem.resolve`'s)."""
    if verify_horizon < horizon:
        raise InputError(f"the verification horizon {verify_horizon:g} s (--verify-horizon) must not be shorter than "
                         f"the tuning horizon {horizon:g} s (--horizon)")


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
    if scheme not in SCHEMES:
        raise InputError(f"unknown scheme '{scheme}': use one of {', '.join(SCHEMES)}")
    return SCHEMES[scheme].gain_bounds(float(Jhat), fs)


def parse_bounds(text: str | None, scheme: str, base: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """Override bounds: ``"L=1:500,n1=0.01:5"``."""
    def bound(rng: str, where: str) -> tuple[float, float]:
        lo, sep, hi = rng.partition(":")
        if not sep:
            raise ValueError(rng)
        lo, hi = real_text(lo, where), real_text(hi, where)
        if not 0 < lo <= hi:
            raise InputError(f"{where}={rng}: need 0 < lo <= hi")
        return lo, hi

    given = parse_pairs(text, "--bounds", SCHEMES[scheme].gain_names, bound,
                        unknown=f"is not a gain of the {scheme} scheme", form="NAME=LO:HI", example="L=1:500")
    return {**base, **given}


# --------------------------------------------------------------------------- spec
@dataclass(frozen=True)
class Spec:
    """What verification demands of every scenario.

    Settling means entering the move's in-position window and staying in it until the end
    of the verification horizon: the window is ``max(band x |move|, in_position)``
    (:meth:`TuneProblem.window`).

    Parameters
    ----------
    settle : float
        Settling time limit [s] into the in-position window.
    final_error : float or None
        An additional bound on |q - qr| at the end [rad] (None: the window is the bound).
    band : float
        The window's part that scales with the move, as a fraction of |move| (default 2 %).
    in_position : float or None
        The window's floor [rad] (None: 2 encoder counts on a drive with an encoder, else a
        tenth of the smallest move, at most the largest move's band; see :meth:`TuneProblem.window`).
    max_sensitivity : float or None
        Largest sensitivity peak ``Ms`` of the linearised loop at every inertia, with the
        hold and the delay for a drive (:mod:`frictune.model.frequency`; None: not
        bounded).
    overshoot : float or None
        Largest overshoot [%] (None: not checked).
    chatter : float or None
        Largest torque chatter after settling [sign changes/s] (:mod:`frictune.simulation.metrics`;
        None: not checked), judged on the sampled loop: the held torque is what the motor
        gets, while in continuous time the exact law's sliding mode at ``vhat = 0`` toggles
        as often as the simulator's output grid. Mallon's exact law at standstill flips
        tens of times a second on a quantised drive; its standstill band brings it to 0.
    tau_tol : float
        Relative tolerance on |tau| <= tau_max (the NLP enforces it on its nodes only).
    gap_tol : float
        Largest relative difference between the NLP's predicted cost and the exact
        simulation's (per scenario, at the final eps), beyond which the prediction is
        reported as a failure.
    """

    settle: float = 0.5
    final_error: float | None = None
    band: float = 0.02
    overshoot: float | None = None
    chatter: float | None = None
    tau_tol: float = 0.02
    gap_tol: float = 0.15
    in_position: float | None = None
    max_sensitivity: float | None = 2.0

    def __post_init__(self) -> None:
        for k in ("settle", "band", "tau_tol", "gap_tol", "final_error", "in_position"):
            v = getattr(self, k)
            if v is None and k in ("final_error", "in_position"):
                continue
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise InputError(f"spec {k}={v!r} must be a positive number")
        if self.max_sensitivity is not None and not (isinstance(self.max_sensitivity, (int, float))
                                                     and math.isfinite(self.max_sensitivity)
                                                     and 1 < self.max_sensitivity <= MAX_MAGNITUDE):
            raise InputError(f"--max-sensitivity {self.max_sensitivity!r} must be a number above 1 and at most "
                             f"{MAX_MAGNITUDE:g} (the sensitivity peak is at least 1 for any loop with a finite "
                             "bandwidth), or inf for no bound")
        if self.overshoot is not None and not (math.isfinite(self.overshoot) and self.overshoot >= 0):
            raise InputError(f"spec overshoot={self.overshoot!r} must be >= 0")
        if self.chatter is not None and not (isinstance(self.chatter, (int, float)) and self.chatter >= 0
                                             and math.isfinite(self.chatter)):
            raise InputError(f"spec chatter={self.chatter!r} must be a number of sign changes per second >= 0")

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in (f.name for f in fields(self))}


# --------------------------------------------------------------------------- problem

#: the verification's horizon [s]: long enough to see hunting (a limit cycle of a period over
#: 10 s shows two reversals) and a creep that a 5 s run calls converged; rest phases cost
#: little (the simulator advances them in closed form)
VERIFY_HORIZON = 30.0


def default_verify_horizon(horizon: float) -> float:
    """Simulated time of the exact verification for a tuning horizon [s]: long enough to
    see a slow stick or a limit cycle after the NLP's horizon."""
    return max(VERIFY_HORIZON, 2.5 * float(horizon))


def check_verification_size(verify_horizon: float, sampling: Sampling | None, horizon: float | None = None) -> None:
    """Refuse a sampled verification too long to run (``verify_horizon / Ts`` controller
    samples a scenario), before any work: at 1 ns it ran until killed; and a sample time
    longer than the tuning ``horizon`` (the controller would not run once in the NLP's
    horizon; the 30 s verification alone no longer refuses 10 s)."""
    if sampling is None:  # the continuous loop's output step is at most 1 ms
        check_simulation(float(verify_horizon), min(1e-3, float(verify_horizon)), horizon_option="--verify-horizon",
                         dt_option="the verification's output step")
    if sampling is not None:
        check_simulation(float(verify_horizon), float(sampling.Ts), sampling=sampling,
                         horizon_option="--verify-horizon", dt_option="--sample-time")
        if horizon is not None:
            check_simulation(float(horizon), float(sampling.Ts), sampling=sampling, horizon_option="--horizon",
                             dt_option="--sample-time")


@dataclass(frozen=True)
class TuneProblem:
    """A robust tuning problem: a frozen specification.

    Fields left ``None`` take their defaults in :meth:`resolve`, which validates the whole
    task (construction runs it once, so bad input fails here, before any solve) and returns
    the problem with every derived value filled in; the NLP, the verification and the
    reports work on that. :meth:`with_` changes fields of the *specification* and resolves
    again, so derived defaults (``Jhat``, ``verify_horizon``, ...) follow the change.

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
    r : float, optional
        Mallon's compensation scale (1: exact). Default: 1 for one friction level; with
        friction uncertainty the lowest level, so that no plant of the set is
        over-compensated (over-compensation has no equilibrium and cycles; under-compensation
        leaves a stuck band: docs/design.md).
    step : float
        The largest move [rad] (> 0); ``directions`` (+1, -1) gives the signs tuned for.
    moves : array-like, optional
        Move sizes [rad] (see :func:`parse_moves`); default :data:`DEFAULT_MOVES` sizes
        from ``1e-3 step`` to ``step``.
    horizon : float
        Tuning horizon [s].
    tau_max : float, optional
        Actuator limit [N m]; default ``5 max(Fs)``. Must exceed the static friction.
    saturation : {"clip", "avoid"}
        ``clip`` (the default, a drive's current limit): the plant receives the command
        clipped at ``tau_max`` and each observer the clipped torque (anti-windup;
        :meth:`frictune.model.schemes.Scheme.applied`); ``avoid``: the design keeps
        ``|tau| <= tau_max`` on its own (a constraint of the NLP, no clip in the loop).
    cost : {"ise", "itae"}
        Tracking cost (defined as in :mod:`frictune.simulation.metrics`).
    objective : {"worst", "mean"}
        Worst case over scenarios (epigraph) or mean.
    effort : float
        Weight of the effort term ``int (tau/tau_max)^2 dt`` added to each scenario cost.
    friction_scales : array-like
        Plant friction levels (Fs and Fc multiplied) in the set; ``[1]`` by default.
    friction_corners : bool
        With more than one level, also tune for the corners where Fs and Fc move apart
        (Fs at the lowest level with Fc at the highest, capped at Fs, and the reverse): a
        Monte Carlo study draws the two factors independently.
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
        Impose the settling spec in the NLP: ``|q - qr| <= settle_constraint x window`` (the
        scenario's in-position window) at every node after ``spec.settle`` (must be in (0, 1]).
    verify_horizon : float, optional
        Horizon of the exact verification; default ``max(VERIFY_HORIZON, 2.5 horizon)`` (30 s: long enough to see hunting).
    dense_factor : int
        Verification grid size as a multiple of the tuning inertias (>= 4).
    sampling : Sampling, optional
        The drive's digital implementation (:mod:`frictune.model.sampling`). The NLP then keeps
        every pole of the linearised closed loop of every tuning inertia, and the
        observer's own pole, inside ``|s| <= pole_limit / Ts``; the gains are verified in
        the sampled, quantised loop besides the continuous one.
    pole_limit : float
        ``|pole| Ts`` allowed with ``sampling`` (default :data:`frictune.model.sampling.POLE_LIMIT`).
    standstill : float or "auto"
        Mallon's standstill band [rad/s] (0: the exact switching law;
        :meth:`frictune.model.schemes.Mallon.with_standstill`). ``"auto"`` ties it to the gains,
        ``w = (e - resolution)/2 * n1 / (bhat + n2 + Jhat L)`` with ``e`` the smallest move's
        in-position window (:attr:`standstill_error`), evaluated on the NLP's symbols as on
        numbers: tuned with the other gains, its stuck band stays inside every window.
    resonance : Resonance, optional
        The axis's first resonance (:class:`frictune.model.resonance.Resonance`): the NLP
        bounds the sensitivity peak of the two-mass loop, the verification's Ms and margins
        are of that loop, and every verified move also runs on the two-mass axis (the drive's
        loop without a friction compensation on the exact sampled simulator, the others on
        the batch one: :func:`frictune.tune.verify.exact_variant`).
    presliding : Presliding, optional
        LuGre presliding (:class:`frictune.model.lugre.Presliding`) the verification also
        runs every move with (the batch simulator: the exact one's stiff runs are slower;
        the NLP keeps the set-valued law, its limit).
    """

    scheme: str
    friction: Friction
    inertias: Any
    Jhat: float | None = None
    bhat: float | None = None
    r: float | None = None
    step: float = 1.0
    moves: Any = None
    directions: tuple = (1.0, -1.0)
    horizon: float = 2.0
    tau_max: float | None = None
    saturation: str = "clip"
    cost: str = "ise"
    objective: str = "worst"
    effort: float = 1e-3
    friction_scales: Any = (1.0,)
    friction_corners: bool = False
    bounds: dict | None = None
    drive_rate: float | None = None
    rule_margin: float = 1.2
    stribeck_rule: bool = True
    spec: Spec = field(default_factory=Spec)
    settle_constraint: float = 0.8
    verify_horizon: float | None = None
    dense_factor: int = 4
    sampling: Sampling | None = None
    pole_limit: float = POLE_LIMIT
    standstill: Any = 0.0
    resonance: Any = None
    presliding: Any = None
    _source: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self._source is None:
            self.resolve()  # a specification: validated once, here

    # ------------------------------------------------------------------ resolution
    def resolve(self) -> "TuneProblem":
        """The problem with every default filled in, validated (idempotent, cached)."""
        if self._source is not None:
            return self
        cached = self.__dict__.get("_resolved")
        if cached is None:
            cached = self._resolve()
            object.__setattr__(self, "_resolved", cached)
        return cached

    def with_(self, **changes: Any) -> "TuneProblem":
        """The resolved problem of this specification with some fields changed."""
        spec = self._source if self._source is not None else self
        return replace(spec, **changes).resolve()

    @property
    def is_resolved(self) -> bool:
        return self._source is not None

    def _resolve(self) -> "TuneProblem":
        if self.scheme not in SCHEMES:
            raise InputError(f"unknown scheme '{self.scheme}': use one of {', '.join(SCHEMES)}")
        if not isinstance(self.friction, Friction):
            raise InputError("friction must be a Friction model (see frictune.load_friction)")
        if not isinstance(self.spec, Spec):
            raise InputError("spec must be a frictune.tune.Spec")
        d = {}
        d["inertias"] = parse_inertia_set(self.inertias)
        scales = np.unique(np.asarray(self.friction_scales, float))
        if scales.size == 0 or not np.all(np.isfinite(scales)) or np.any(scales <= 0):
            raise InputError("friction scales must be a non-empty set of positive numbers")
        d["friction_scales"] = scales
        _check_positive("step", self.step, "a step of zero (or negative size) has nothing to tune; give --step > 0")
        d["moves"] = parse_moves(self.moves, self.step)
        d["step"] = float(d["moves"][-1])
        check_window_floor(getattr(self.spec, "in_position", None), d["moves"])
        if self.saturation not in SATURATION:
            raise InputError(f"--saturation {self.saturation!r}: use one of {', '.join(SATURATION)}")
        if self.resonance is not None and not isinstance(self.resonance, Resonance):
            raise InputError("resonance must be a frictune.model.resonance.Resonance (--resonance 100Hz)")
        if self.presliding is not None and not isinstance(self.presliding, Presliding):
            raise InputError("presliding must be a frictune.model.lugre.Presliding (--presliding 10counts)")
        _check_positive("horizon", self.horizon)
        dirs = tuple(float(np.sign(x)) for x in self.directions)
        if not dirs or 0.0 in dirs:
            raise InputError("step directions must be +1 and/or -1")
        d["directions"] = tuple(dict.fromkeys(dirs))
        Js = d["inertias"]
        Jhat = float(np.sqrt(Js[0] * Js[-1])) if self.Jhat is None else self.Jhat
        _check_positive("Jhat", Jhat)
        d["Jhat"] = float(Jhat)
        f = self.friction
        bhat = 0.5 * (float(f.positive.B) + float(f.negative.B)) if self.bhat is None else self.bhat
        if not (_is_real(bhat) and bhat >= 0):
            raise InputError(f"bhat={bhat!r} must be a number >= 0")
        d["bhat"] = float(bhat)
        r = (1.0 if scales.size == 1 else float(min(scales.min(), 1.0))) if self.r is None else self.r
        if not (_is_real(r) and r >= 0):
            raise InputError(f"compensation scale r={r!r} must be a number >= 0")
        d["r"] = float(r)
        fs_max = _static_friction(f) * float(scales.max())
        tau_max = round(5.0 * fs_max, 3) if self.tau_max is None else self.tau_max
        _check_positive("tau_max", tau_max)
        if tau_max <= fs_max:
            raise InputError(
                f"tau_max={tau_max:g} N m is not above the static friction max(Fs)={fs_max:.4g} N m "
                f"(+ offset): the axis could never break away"
            )
        d["tau_max"] = float(tau_max)
        if self.cost not in ("ise", "itae"):
            raise InputError(f"cost '{self.cost}' must be 'ise' or 'itae'")
        if self.objective not in ("worst", "mean"):
            raise InputError(f"objective '{self.objective}' must be 'worst' or 'mean'")
        if not (_is_real(self.effort) and self.effort >= 0):
            raise InputError(f"effort weight {self.effort!r} must be a number >= 0")
        if self.sampling is not None and not isinstance(self.sampling, Sampling):
            raise InputError("sampling must be a frictune.model.sampling.Sampling")
        res = 0.0 if self.sampling is None else self.sampling.step
        for what, x in (("--final-error", self.spec.final_error), ("--in-position", self.spec.in_position)):
            if x is not None and res > x:
                raise InputError(
                    f"{what} {x:g} rad is finer than one encoder count ({res:.3g} rad): the controller cannot see "
                    f"the error it is asked to remove; relax {what} to >= {res:.3g} rad or use an encoder with more "
                    f"than {2 * math.pi / x:.0f} counts/rev"
                )
        if not (_is_real(self.pole_limit) and 0 < self.pole_limit <= POLE_LIMIT * 2):
            raise InputError(f"pole limit {self.pole_limit!r} must be in (0, {2 * POLE_LIMIT:g}]")
        rate = (1000.0 if self.sampling is None else 1.0 / self.sampling.Ts) if self.drive_rate is None else self.drive_rate
        d["drive_rate"] = float(rate)
        base = default_bounds(self.scheme, d["Jhat"], d["drive_rate"])
        if self.bounds:
            for k, (lo, hi) in self.bounds.items():
                if k not in base:
                    raise InputError(f"bounds: '{k}' is not a gain of the {self.scheme} scheme")
                if not (_is_real(lo) and _is_real(hi) and 0 < lo <= hi):
                    raise InputError(f"bounds {k}=({lo}, {hi}): need 0 < lo <= hi")
            base.update({k: (float(lo), float(hi)) for k, (lo, hi) in self.bounds.items()})
        d["bounds"] = base
        if not (_is_real(self.rule_margin) and self.rule_margin >= 1):
            raise InputError(f"rule margin {self.rule_margin!r} must be >= 1")
        if not (_is_real(self.settle_constraint) and 0 < self.settle_constraint <= 1):
            raise InputError(f"settle_constraint={self.settle_constraint!r} must be in (0, 1]")
        if self.spec.settle >= 0.9 * self.horizon:
            raise InputError(f"the settling spec {self.spec.settle:g} s must be shorter than 0.9 x the tuning horizon "
                             f"{self.horizon:g} s: raise --horizon to at least {self.spec.settle / 0.8:.3g} s")
        vh = default_verify_horizon(self.horizon) if self.verify_horizon is None else self.verify_horizon
        _check_positive("verify_horizon", vh)
        check_verify_horizon(vh, self.horizon)
        d["verify_horizon"] = float(vh)
        check_verification_size(vh, self.sampling, self.horizon)
        if not (_is_real(self.dense_factor) and int(self.dense_factor) >= 4):
            raise InputError("the dense verification grid must have at least 4x the tuning inertias")
        out = replace(self, **d, _source=self)
        out.make_scheme({k: 1.0 for k in SCHEMES[out.scheme].gain_names})  # checks the standstill band
        for k, (lo_rule, rule) in out.rule_bounds().items():
            need = out.rule_margin * lo_rule
            if need > out.bounds[k][1]:
                raise InputError(
                    f"the {rule} needs {k} >= {need:.4g} (margin {out.rule_margin:g}) but the bound is "
                    f"{k} <= {out.bounds[k][1]:g}: raise --drive-rate or --bounds {k}=..., or lower --rule-margin"
                )
            if out.sampling is not None and k == SCHEMES[out.scheme].observer_gain and need > out.pole_radius:
                Ts = out.sampling.Ts
                raise InputError(
                    f"not realisable at Ts = {Ts * 1e3:g} ms: the {rule} needs {k} >= {need:.4g} 1/s, so an "
                    f"observer pole at least that fast, but |pole| Ts <= {out.pole_limit:g} allows only "
                    f"{out.pole_radius:.4g} 1/s; it needs Ts <= {out.pole_limit / need:.3g} s (a "
                    f"{need / out.pole_limit:.0f} Hz sampling rate)"
                )
        return out

    def check_reachable(self) -> None:
        """Raise :class:`VerificationError` when no gains at all can meet the settling spec.

        A rigorous physical bound, cheap, before any solve: while moving towards the
        target the acceleration is at most ``(tau_max - Fc_min)/J`` (sliding friction is at
        least Fc), so covering the largest move up to its window, ``|step| - window``,
        from rest takes at least ``sqrt(2 (|step| - window) J / (tau_max - Fc_min))``.
        """
        t_min = self.settle_bound()
        pr = self.resolve()
        if t_min > pr.spec.settle:
            J = float(pr.inertias[-1])
            raise VerificationError(
                f"no gains can settle within {pr.spec.settle:g} s over this inertia set: at J={J:.4g} even full "
                f"torque tau_max={pr.tau_max:g} N m needs {t_min:.3g} s to cover {pr.step - pr.window(pr.step):.3g} "
                f"rad; narrow --inertia, raise --tau-max or relax --settle"
            )

    def settle_bound(self, tau_max: float | None = None) -> float:
        """The physical lower bound on the worst settling time [s] (:meth:`check_reachable`)."""
        pr = self.resolve()
        f = pr.friction
        fc = min(float(f.positive.Fc), float(f.negative.Fc)) * float(pr.friction_scales.min())
        fc = max(fc - abs(float(f.offset)), 0.0)
        J = float(pr.inertias[-1])
        d = max(float(pr.step) - float(pr.window(pr.step)), 0.0)
        tm = pr.tau_max if tau_max is None else tau_max
        return math.sqrt(2.0 * d * J / max(float(tm) - fc, 1e-300))

    # ------------------------------------------------------------------ derived
    @property
    def pole_radius(self) -> float:
        """Fastest pole the sampled controller may have, ``pole_limit / Ts`` [1/s] (inf: continuous)."""
        return math.inf if self.sampling is None else self.pole_limit / self.sampling.Ts

    @property
    def static_friction(self) -> float:
        """Largest breakaway load of the nominal friction, offset included [N m]."""
        return _static_friction(self.friction)

    def rule_bounds(self) -> dict[str, tuple[float, str]]:
        """The scheme's design-rule lower bounds on gains for the nominal model,
        ``{gain: (value, rule)}`` (without the margin): e.g. Mallon's observer rule."""
        pr = self.resolve()
        return pr.make_scheme({k: 1.0 for k in SCHEMES[pr.scheme].gain_names}).design_rule_bounds()

    def plant(self, J: float, scale: float = 1.0, fc_scale: float | None = None) -> Plant:
        """The plant of one scenario (inertia ``J``, friction factors on Fs and Fc)."""
        fc = scale if fc_scale is None else fc_scale
        f = self.friction if scale == 1.0 and fc == 1.0 else self.friction.scaled(Fs=scale, Fc=fc)
        return Plant(J, f)

    def make_scheme(self, gains: dict[str, Any]) -> Scheme:
        """The scheme with ``gains`` (numbers or symbols) and the nominal controller model."""
        pr = self.resolve()
        res = 0.0 if pr.sampling is None else pr.sampling.step
        limit = pr.tau_max if pr.saturation == "clip" else None
        sch = make_scheme(pr.scheme, gains, Jhat=pr.Jhat, bhat=pr.bhat, r=pr.r, model_friction=pr.friction,
                          tau_max=limit)
        return sch.with_standstill(pr.standstill, pr.standstill_error, res)

    def friction_levels(self) -> list[tuple[float, float]]:
        """``(Fs factor, Fc factor)`` of every plant friction level in the set."""
        pr = self.resolve()
        levels = [(float(s), float(s)) for s in pr.friction_scales]
        if pr.friction_corners and pr.friction_scales.size > 1:
            lo, hi = float(pr.friction_scales.min()), float(pr.friction_scales.max())
            f = pr.friction
            cap = min(float(f.positive.Fs) / float(f.positive.Fc) if float(f.positive.Fc) else math.inf,
                      float(f.negative.Fs) / float(f.negative.Fc) if float(f.negative.Fc) else math.inf)
            levels += [(hi, lo), (lo, min(hi, lo * cap * (1 - 1e-12)))]
        return list(dict.fromkeys(levels))

    @property
    def window_floor(self) -> float:
        """The in-position window's floor [rad]: ``spec.in_position``, else 2 encoder counts
        (a drive with an encoder), else a tenth of the smallest move but no more than the
        largest move's band (one 1 rad move keeps its 2 % window, not 10 %)."""
        pr = self.resolve()
        if pr.spec.in_position is not None:
            return float(pr.spec.in_position)
        if pr.sampling is not None and pr.sampling.step > 0:
            return 2.0 * pr.sampling.step
        return min(0.1 * float(pr.moves[0]), pr.spec.band * float(pr.moves[-1]))

    def window(self, move) -> Any:
        """The in-position window [rad] of a move (a number or an array of sizes):
        ``max(band x |move|, window_floor)``, the criteria's (:meth:`criteria`)."""
        return self.criteria().window(move)

    def error_bound(self, window) -> Any:
        """What a scenario's error at rest must meet [rad]: its ``window``, or the
        final-error spec where that is tighter."""
        fe = self.resolve().spec.final_error
        return window if fe is None else np.minimum(window, fe)

    def criteria(self, sampled: bool = True) -> Criteria:
        """The verdict of a verified move (:class:`~frictune.verification.verdict.Criteria`)
        under this problem's :class:`Spec`: every symptom, the settle time, the final error,
        the overshoot, the sensitivity peak, the torque limit where the design must avoid it
        (within ``tau_tol``) and the chatter on the ``sampled`` loop (the held torque is what
        the motor gets), each move in its window (:meth:`window`, a row's ``band``)."""
        sp = self.resolve().spec
        tau = self.tau_max * (1 + sp.tau_tol) if self.saturation == "avoid" else None
        return Criteria(max_settling_time=sp.settle, max_overshoot=sp.overshoot, max_torque=tau,
                        max_final_error=sp.final_error, band=sp.band, in_position=self.window_floor,
                        max_chatter=sp.chatter if sampled else None, max_sensitivity=sp.max_sensitivity)

    def with_windows(self, table: pd.DataFrame) -> pd.DataFrame:
        """A copy of a scenario table with ``fc_scale`` (the Fs factor), ``move`` (``|qr|``)
        and ``window`` (:meth:`window`) added where it has none."""
        add = {}
        if "fc_scale" not in table:
            add["fc_scale"] = table["scale"]
        move = table["move"] if "move" in table else table["qr"].abs()
        if "move" not in table:
            add["move"] = move
        if "window" not in table:
            add["window"] = self.window(move.to_numpy(float))
        return table.assign(**add)

    @property
    def standstill_error(self) -> float:
        """The error [rad] Mallon's automatic standstill band may leave at rest: the
        smallest move's window (or ``spec.final_error`` when smaller)."""
        pr = self.resolve()
        e = float(pr.window(pr.moves[0]))
        return e if pr.spec.final_error is None else min(e, float(pr.spec.final_error))

    def scenarios(self, inertias: Any = None) -> pd.DataFrame:
        """One row per scenario: ``J``, friction factors ``scale`` (Fs) and ``fc_scale``
        (Fc), target ``qr`` (from ``q0 = 0``), its ``move`` size and in-position ``window``.

        Given ``inertias`` (a verification grid): every level and move at every inertia.
        The tuning set (no argument): the nominal level and the largest move at every
        inertia of the set, the other levels and moves at its two ends only, which keeps
        the NLP small (its KKT factorisation grows faster than the scenario count); the
        dense verification and the interval search check every level and move everywhere,
        and verification in the loop adds what fails.
        """
        pr = self.resolve()
        tuning = inertias is None
        Js = pr.inertias if tuning else np.asarray(inertias, float)
        ends = {float(pr.inertias[0]), float(pr.inertias[-1])}
        levels = pr.friction_levels()
        nominal = min(levels, key=lambda lv: abs(lv[0] - 1.0) + abs(lv[1] - 1.0))
        largest = float(pr.moves[-1])
        rows = [
            {"J": float(J), "scale": fs, "fc_scale": fc, "qr": d * float(m), "move": float(m),
             "window": float(pr.window(m))}
            for J in Js for fs, fc in levels for m in pr.moves[::-1] for d in pr.directions
            if not tuning or ((fs, fc) == nominal and float(m) == largest) or float(J) in ends
        ]
        return pd.DataFrame(rows)

    def dense_inertias(self) -> np.ndarray:
        """Verification inertias: ``dense_factor`` x as many, geometric, ends included."""
        pr = self.resolve()
        lo, hi = float(pr.inertias[0]), float(pr.inertias[-1])
        n = max(int(pr.dense_factor) * pr.inertias.size, 4)
        if lo == hi:
            return np.array([lo])
        return np.unique(np.concatenate([np.geomspace(lo, hi, n), pr.inertias]))

    def linear_design(self) -> dict[str, float]:
        """Starting gains from the scheme's linear design (friction-free loop at ``Jhat``,
        :meth:`Scheme.linear_design <frictune.model.schemes.Scheme.linear_design>`), the observer
        gain kept inside half a sampled drive's pole bound, clipped into the bounds.

        The design move is the largest with ``saturation="avoid"`` (its torque must stay
        below the limit) and the geometric mean of the move set when the drive clips (the
        large moves saturate; the small ones want the gains)."""
        pr = self.resolve()
        lower = {k: pr.rule_margin * v for k, (v, _) in pr.rule_bounds().items()}
        cls = SCHEMES[pr.scheme]
        move = float(pr.step) if pr.saturation == "avoid" else float(np.sqrt(pr.moves[0] * pr.moves[-1]))
        g = cls.linear_design(float(pr.Jhat), move, float(pr.tau_max), pr.static_friction, float(pr.bhat), lower)
        if pr.sampling is not None:  # start well inside the sampled pole bound
            g[cls.observer_gain] = min(g[cls.observer_gain], 0.5 * pr.pole_radius)
        return {k: float(np.clip(v, *pr.bounds[k])) for k, v in g.items()}

    def reference_gains(self) -> tuple[dict[str, float], str]:
        """Gains to compare against: the seed's (Mallon) or the hand-tuned set (Indri).

        The hand set for Indri (:data:`frictune.model.schemes.DEFAULT_GAINS`: critically damped
        PD at ``w`` = 30 rad/s, observer at ``5 w/3``) needs ``Jhat w^2 |step|`` of torque at
        the step; when that exceeds ``tau_max`` the same rule is used at the largest
        ``w`` the limit allows, so the comparison is between admissible designs.
        """
        pr = self.resolve()
        limit = float(pr.tau_max) if pr.saturation == "avoid" else math.inf  # a drive that clips admits any
        return SCHEMES[pr.scheme].reference_gains(float(pr.Jhat), float(pr.step), limit)

    def to_dict(self) -> dict[str, Any]:
        """The task, for GAINS.json."""
        pr = self.resolve()
        return {
            "scheme": pr.scheme, "inertias": pr.inertias.tolist(), "Jhat": pr.Jhat, "bhat": pr.bhat,
            "r": pr.r, "step": pr.step, "moves": pr.moves.tolist(), "directions": list(pr.directions),
            "horizon": pr.horizon, "tau_max": pr.tau_max, "saturation": pr.saturation,
            "window_floor": pr.window_floor, "cost": pr.cost, "objective": pr.objective, "effort": pr.effort,
            "friction_scales": pr.friction_scales.tolist(), "friction_corners": pr.friction_corners,
            "bounds": {k: list(v) for k, v in pr.bounds.items()}, "drive_rate": pr.drive_rate,
            "rule_margin": pr.rule_margin, "stribeck_rule": pr.stribeck_rule,
            "settle_constraint": pr.settle_constraint,
            "verify_horizon": pr.verify_horizon,
            "spec": pr.spec.to_dict(),
            "sampling": None if pr.sampling is None else {**pr.sampling.to_dict(), "pole_limit": pr.pole_limit},
            "standstill": pr.standstill,
            "resonance": None if pr.resonance is None else pr.resonance.to_dict(),
            "presliding": None if pr.presliding is None else pr.presliding.to_dict(),
        }

    def __repr__(self) -> str:
        pr = self.resolve()
        return (f"TuneProblem({pr.scheme}, J in [{pr.inertias[0]:.4g}, {pr.inertias[-1]:.4g}] ({pr.inertias.size}), "
                f"{len(pr.friction_levels())} friction level(s), moves {moves_text(pr.moves)}, tau_max "
                f"{pr.tau_max:g} N m ({pr.saturation}), settle <= {pr.spec.settle:g} s into max({100 * pr.spec.band:g} % "
                f"of the move, {pr.window_floor:.3g} rad)"
                + ("" if pr.sampling is None else f", {pr.sampling.describe()}")
                + ("" if pr.resonance is None else f", {pr.resonance.describe()}")
                + ("" if pr.presliding is None else f", {pr.presliding.describe()}") + ")")


#: how the torque limit is modelled (TuneProblem.saturation)
SATURATION = ("clip", "avoid")


def moves_text(moves) -> str:
    """``1, 0.1, 0.01, 0.001 rad``: a move set for messages."""
    return ", ".join(f"{m:.3g}" for m in np.asarray(moves)[::-1]) + " rad"


def _is_real(x: Any) -> bool:
    """A real, finite number (not a bool)."""
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and math.isfinite(x)


def _check_positive(name: str, val: Any, msg: str | None = None) -> None:
    if not (_is_real(val) and val > 0):
        raise InputError(msg or f"{name}={val!r} must be a positive number")


def _static_friction(f: Friction) -> float:
    off = float(f.offset)
    return max(float(f.positive.Fs) + off, float(f.negative.Fs) - off)
