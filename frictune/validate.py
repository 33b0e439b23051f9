"""The boundary: every value from a file or an option is checked here, once, before any work.

Three kinds of checks, each a one-line :class:`~frictune.errors.InputError` that names
where the value came from (file and key path, column, or option) and what to do:

* **numbers** (:func:`real`, :func:`integer`, :func:`real_array`): real, finite, of the
  kind the key needs. JSON ``true``/``false``, ``null``, strings, lists, objects and
  complex values are refused, never coerced (``true`` is not 1.0, ``[0.5]`` is not 0.5);
* **options** (:func:`option`): a command-line value inside its range before a solver or
  simulator sees it (``--max-iter 0`` is refused, not reported as "did not converge");
* **resources** (:func:`check_memory`, :func:`check_simulation`, :func:`check_count`,
  :func:`check_disk`): sizes and counts with upper limits derived from this machine's
  free memory and from the cost of the work, refused with the size it would need before
  anything is allocated.

Output paths are checked by :class:`frictune.outputs.OutputPlan`.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .errors import InputError

__all__ = [
    "MAX_MAGNITUDE",
    "MAX_CONTROL_SAMPLES",
    "MAX_FIXED_STEPS",
    "MAX_SET_SIZE",
    "describe",
    "real",
    "integer",
    "number",
    "real_array",
    "option",
    "real_text",
    "parse_pairs",
    "parse_beta",
    "available_memory",
    "memory_budget",
    "check_memory",
    "check_count",
    "check_disk",
    "check_simulation",
    "check_tuning_size",
    "check_band",
    "format_bytes",
    "MIN_INTERVALS",
    "MAX_INTERVALS",
]

#: Largest magnitude accepted for any quantity in SI units. No torque [N m], inertia,
#: gain, speed or time of a servo drive comes near 1e12; beyond it the simulators' products
#: of gains and states (mu^2 v, Kp mu Kv, (s/vs)^beta) overflow long before a result
#: (1e300 ends in overflow warnings, then an integration failure).
MAX_MAGNITUDE = 1e12
#: Smallest accepted value of a quantity that must be positive (a Stribeck velocity, a
#: time, an inertia): below it the same products overflow from the other side.
MIN_POSITIVE = 1e-12
#: Largest number of controller samples of one sampled simulation, and of fixed steps of
#: one batch simulation: a few minutes each, the longest run a command-line call should
#: start without being split (the costs per sample and per step: docs/performance.md,
#: "resource guards of the boundary layer").
MAX_CONTROL_SAMPLES = 300_000_000
MAX_FIXED_STEPS = 5_000_000
#: Largest number of values in a set given by a count (``lo:hi:n`` inertias or gains):
#: every value is at least one exact simulation (tuning: one NLP scenario each), so a
#: thousand is already hours of work.
MAX_SET_SIZE = 1000
#: Fraction of the memory available now that one command may plan to use.
MEMORY_FRACTION = 0.5
#: Largest tuning NLP, in scenarios x shooting intervals: 24,000 (400 scenarios of 60
#: intervals) is a few minutes of tuning and verification (the cost per scenario:
#: docs/performance.md, "resource guards of the boundary layer").
MAX_TUNING_NODES = 24_000
#: Planned memory per scenario-interval of the tuning NLP: about twice the measured one
#: (docs/performance.md, "resource guards of the boundary layer").
TUNING_NODE_BYTES = 150_000
#: Shooting intervals per tuning scenario (``--intervals``, ``TuneMethod.intervals``): below
#: 20 the RK4 steps of a 2 s horizon are too coarse for the loop's fastest poles; above
#: 2000 one scenario alone is a large NLP. The one definition the option check and the
#: problem both use.
MIN_INTERVALS, MAX_INTERVALS = 20, 2000


# --------------------------------------------------------------------------- numbers
def describe(value: Any) -> str:
    """How ``value`` looks in the user's file or command line: ``true``, ``null``, ``'abc'``."""
    if value is None:
        return "null"
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, str):
        text = value if len(value) <= 40 else value[:37] + "..."
        return repr(text)
    if isinstance(value, (list, tuple, dict)):
        try:
            text = json.dumps(value)
        except (TypeError, ValueError):
            text = repr(value)
        return text if len(text) <= 40 else text[:37] + "..."
    if isinstance(value, (complex, np.complexfloating)):
        return f"{complex(value)}".strip("()")
    if isinstance(value, (float, np.floating)):
        return f"{float(value):g}"
    if isinstance(value, (int, np.integer)) and abs(int(value)) > 10**15:  # a 400-digit JSON literal: its size
        return f"an integer of {len(str(abs(int(value))))} digits"
    return repr(value)


def _kind_error(value: Any) -> str | None:
    """Why ``value`` is not a real number at all (None when it is one)."""
    if isinstance(value, (bool, np.bool_)):
        return "is a boolean, not a number"
    if value is None:
        return "is null, not a number"
    if isinstance(value, str):
        return "is text, not a number"
    if isinstance(value, (list, tuple)):
        return "is a list, not a single number"
    if isinstance(value, dict):
        return "is an object, not a number"
    if isinstance(value, (complex, np.complexfloating)):
        return "is complex; only real numbers are accepted"
    if isinstance(value, np.ndarray):
        if value.ndim != 0:
            return "is an array, not a single number"
        return _kind_error(value[()])
    if not isinstance(value, (int, float, np.integer, np.floating)):
        return f"is a {type(value).__name__}, not a number"
    return None


def _range_text(positive: bool, nonnegative: bool, lo: float | None, hi: float | None) -> str:
    parts = []
    if positive:
        parts.append("> 0")
    elif nonnegative:
        parts.append(">= 0")
    if lo is not None:
        parts.append(f">= {lo:g}")
    if hi is not None:
        parts.append(f"<= {hi:g}")
    return " and ".join(parts)


def real(value: Any, where: str, *, positive: bool = False, nonnegative: bool = False,
         lo: float | None = None, hi: float | None = None, unit: str = "") -> float:
    """One real, finite number from a file, or a one-line :class:`InputError`.

    Parameters
    ----------
    value : any
        What the file holds (a JSON value, a cell, a MATLAB scalar).
    where : str
        Where it came from, e.g. ``"friction.json: positive.Fs"``; the message is
        ``"<where>: <value> <what is wrong> (<what to give>)"``.
    positive, nonnegative : bool
        Require ``> 0`` (and at least :data:`MIN_POSITIVE`) or ``>= 0``.
    lo, hi : float, optional
        Further inclusive bounds.
    unit : str
        Unit named in the hint (``"N m"``).

    Returns
    -------
    float
    """
    u = f" in {unit}" if unit else ""
    want = _range_text(positive, nonnegative, lo, hi)
    hint = f"give a number{u}" + (f" {want}" if want else "")
    why = _kind_error(value)
    if why:
        raise InputError(f"{where}: {describe(value)} {why} ({hint})")
    x = _as_float(value)
    if not math.isfinite(x):
        raise InputError(f"{where}: {describe(value)} is not a finite number (NaN or inf; {hint})")
    if abs(x) > MAX_MAGNITUDE:
        raise InputError(f"{where}: {x:g} is beyond {MAX_MAGNITUDE:g}, no servo-drive quantity is that large "
                         f"(check the unit or a typo; {hint})")
    if positive and not x >= MIN_POSITIVE:
        raise InputError(f"{where}: {x:g} must be > 0" + (f" (at least {MIN_POSITIVE:g}{u})" if x > 0 else f" ({hint})"))
    if nonnegative and x < 0:
        raise InputError(f"{where}: {x:g} must be >= 0 ({hint})")
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise InputError(f"{where}: {x:g} is out of range ({hint})")
    return x


def integer(value: Any, where: str, *, lo: int | None = None, hi: int | None = None) -> int:
    """One whole number (``5`` or ``5.0``, not ``5.5``, ``true`` or ``'5'``) within ``[lo, hi]``."""
    want = _range_text(False, False, lo, hi)
    hint = "give a whole number" + (f" {want}" if want else "")
    why = _kind_error(value)
    if why:
        raise InputError(f"{where}: {describe(value)} {why} ({hint})")
    x = _as_float(value)
    if not (math.isfinite(x) and x == int(x)):
        raise InputError(f"{where}: {describe(value)} is not a whole number ({hint})")
    if abs(x) > MAX_MAGNITUDE:  # said as a number, not its 300 digits
        raise InputError(f"{where}: {x:g} is out of range ({hint})")
    n = int(x)
    if (lo is not None and n < lo) or (hi is not None and n > hi):
        raise InputError(f"{where}: {n} is out of range ({hint})")
    return n


def _as_float(value: Any) -> float:
    """``float(value)``, an integer too large for a float (a JSON literal of 400 digits)
    as inf."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def number(label: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> Any:
    """A library argument: a number or an array of numbers (a batch), finite, and > 0 or
    >= 0 if asked. ``None`` and CasADi symbols are refused here like any non-number;
    :func:`frictune.model.friction.check_number` lets them pass before it calls this (an
    NLP's bounds handle them).

    The model classes (friction sides, gains, plant) validate their fields with this;
    values from files go through :func:`real` first, which is stricter (no booleans, no
    lists). ``label`` names the quantity in the one-line error, e.g. ``"gain Kp"``.
    """
    if isinstance(value, (bool, np.bool_, str, complex, np.complexfloating)):
        raise InputError(f"{label}={describe(value)} is not a real number")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{label}={value!r} is not a number") from None
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{label}={value!r} must be finite (got NaN or inf)")
    if positive and not np.all(arr > 0):
        raise InputError(f"{label}={value!r} must be > 0")
    if nonnegative and not np.all(arr >= 0):
        raise InputError(f"{label}={value!r} must be >= 0")
    return float(arr) if arr.ndim == 0 else arr


def real_array(value: Any, where: str, *, min_size: int = 1) -> np.ndarray:
    """A flat array of real, finite numbers (a column of a file, a MATLAB variable).

    Refuses complex data (the imaginary part is never dropped silently), text, cells and
    structs, fewer than ``min_size`` values, NaN/inf and magnitudes beyond
    :data:`MAX_MAGNITUDE`, naming the first bad element.
    """
    arr = np.asarray(value)
    if np.iscomplexobj(arr):
        imag = np.abs(np.imag(arr)).max() if arr.size else 0.0
        raise InputError(f"{where}: complex values (largest imaginary part {imag:.3g}); only real data are "
                         "accepted: export the real signal")
    if arr.dtype.kind in "USO" or arr.dtype.names:
        raise InputError(f"{where}: holds {'text' if arr.dtype.kind in 'US' else 'cells or structs'}, not numbers; "
                         "give a numeric array")
    if arr.dtype.kind == "b":
        raise InputError(f"{where}: holds booleans, not numbers; give a numeric array")
    try:
        arr = arr.astype(float).ravel()
    except (TypeError, ValueError):
        raise InputError(f"{where}: not numeric; give a numeric array") from None
    if arr.size < min_size:
        raise InputError(f"{where}: " + ("empty" if arr.size == 0 else f"only {arr.size} value(s)")
                         + (f"; it needs at least {min_size}" if min_size > 1 else "; it needs a value"))
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise InputError(f"{where}: element {bad[0] + 1} is {arr[bad[0]]:g} ({bad.size} NaN/inf values); "
                         "remove or interpolate them")
    big = np.flatnonzero(np.abs(arr) > MAX_MAGNITUDE)
    if big.size:
        raise InputError(f"{where}: element {big[0] + 1} is {arr[big[0]]:g}, beyond {MAX_MAGNITUDE:g}: no servo-drive "
                         "signal is that large (check the unit or the export)")
    return arr


def option(name: str, value: Any, *, positive: bool = False, nonnegative: bool = False,
           lo: float | None = None, hi: float | None = None, integer_: bool = False, what: str = "",
           hint: str = "") -> Any:
    """A command-line option's value inside its range (``None``, not given, passes).

    Parameters
    ----------
    name : str
        The option, e.g. ``"--max-iter"``.
    value : int or float or None
        Its value as click converted it.
    positive, nonnegative, lo, hi : see :func:`real`.
    integer_ : bool
        A whole number.
    what : str
        What the option is, for the message (``"IPOPT iterations"``).
    hint : str
        What to do instead (``"leave it out for automatic"``).

    Returns
    -------
    The value (an ``int`` when ``integer_``).
    """
    if value is None:
        return None
    rng = _range_text(positive, nonnegative, lo, hi)
    kind = "a whole number" if integer_ else "a number"
    tail = "".join(f"; {s}" for s in (hint,) if s)
    about = f" ({what})" if what else ""
    bad = _kind_error(value)
    x = float("nan") if bad else float(value)
    ok = not bad and math.isfinite(x) and abs(x) <= MAX_MAGNITUDE
    ok = ok and (not integer_ or x == int(x))
    ok = ok and (not positive or x >= MIN_POSITIVE) and (not nonnegative or x >= 0)
    ok = ok and (lo is None or x >= lo) and (hi is None or x <= hi)
    if not ok:
        shown = describe(value) if bad else (f"{int(x)}" if integer_ and math.isfinite(x) and x == int(x) else f"{x:g}")
        must = f"{kind} {rng}" if rng else kind
        if not bad and math.isfinite(x) and abs(x) > MAX_MAGNITUDE and not (hi is not None and hi > MAX_MAGNITUDE):
            must += f" of magnitude <= {MAX_MAGNITUDE:g}"
        elif positive and not bad and 0 < x < MIN_POSITIVE:
            must += f" (at least {MIN_POSITIVE:g})"
        raise InputError(f"{name} {shown}: must be {must}{about}{tail}")
    return int(x) if integer_ else value


# --------------------------------------------------------------------------- option text
def real_text(text: str, where: str, **bounds: Any) -> float:
    """A number written in an option's text (``"1e-3"``), checked by :func:`real` with
    ``bounds`` (``positive=True``, ``lo=...``, ``unit=...``); ``where`` names it in the message."""
    try:
        x = float(str(text).strip())
    except ValueError:
        x = str(text).strip()  # real() says what it is: text, not a number
    return real(x, where, **bounds)


def parse_pairs(text: "str | Sequence[str] | None", option: str, keys: "Sequence[str] | None" = None,
                value: "Callable[[str, str], Any] | None" = None, *, unknown: str = "is not a valid name",
                form: str = "KEY=VALUE", example: str = "") -> dict[str, Any]:
    """``KEY=VALUE`` pairs of a command-line option -> ``{key: value}``, in the given order.

    The one parser of the project's ``KEY=VALUE`` options (``--gains``, ``--start``,
    ``--bounds``, ``--friction-spread``, ``--gain-grid``, ``--fix``); every message is one
    line that names the option and the bad item.

    Parameters
    ----------
    text : str, sequence of str or None
        ``"Kp=900,Kv=60"`` (pairs separated by commas), or the values of a repeatable
        option, one pair each (``("Kp=100:4000:8", "mu=10,50")``: a value may then hold
        commas). None or empty: no pairs.
    option : str
        The option, e.g. ``"--gains"``.
    keys : sequence of str, optional
        The accepted keys; any key when None.
    value : callable, optional
        ``value(raw, where) -> object`` converts one value; ``where`` (``"--gains Kp"``) is
        for its messages. It raises :class:`InputError` with its own message, or
        ``ValueError`` for "item ... is not ``form``". Default: a real, finite number
        (:func:`real_text`).
    unknown : str
        What an unknown key is, completing ``"<option>: '<key>' <unknown> (use <keys>)"``
        (``"is not a gain of the indri scheme"``).
    form : str
        The shape of one item for messages (``"NAME=LO:HI"``).
    example : str
        A valid item for messages (default ``<first key>=1``).

    Returns
    -------
    dict
    """
    if not text:
        return {}
    example = example or f"{keys[0] if keys else 'name'}=1"
    items = list_items(text, option, example) if isinstance(text, str) else [str(t) for t in text]
    convert = value or real_text
    out: dict[str, Any] = {}
    for item in items:
        if not item.strip():
            continue
        key, eq, raw = (s.strip() for s in item.partition("="))
        if not eq or not key:
            raise InputError(f"{option} item '{item.strip()}' is not {form} (e.g. {example})")
        if keys is not None and key not in keys:
            raise InputError(f"{option}: '{key}' {unknown} (use {', '.join(keys)})")
        if key in out:
            raise InputError(f"{option}: '{key}' is given twice; give each once")
        try:
            out[key] = convert(raw, f"{option} {key}")
        except InputError:
            raise
        except ValueError:
            raise InputError(f"{option} item '{item.strip()}' is not {form} (e.g. {example})") from None
    return out


#: Largest fixed Stribeck exponent: beyond it the curve is a step and ``(v/vs)^beta``
#: overflows for speeds a few ``vs`` away.
MAX_BETA = 10.0


def parse_beta(text: "str | float", option: str = "--beta") -> float | None:
    """``--beta``: ``'free'`` (fitted) -> None, or a fixed Stribeck exponent in (0, 10]."""
    if str(text).strip().lower() == "free":
        return None
    try:
        b = float(str(text).strip())
    except ValueError:
        raise InputError(f"{option} {text}: give 'free' (fitted) or a fixed exponent in (0, {MAX_BETA:g}]") from None
    if not (0 < b <= MAX_BETA):  # NaN fails too
        raise InputError(f"{option} {text}: give 'free' (fitted) or a fixed exponent in (0, {MAX_BETA:g}]")
    return b


# --------------------------------------------------------------------------- resources
def format_bytes(n: float) -> str:
    """``1.5e10`` -> ``"14 GiB"``."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def available_memory() -> int:
    """Bytes of memory available to a new allocation now (Linux ``MemAvailable``; else the
    free physical pages; else 4 GiB when the platform tells nothing)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 4 * 2**30


def memory_budget() -> int:
    """Bytes one command may plan to hold: :data:`MEMORY_FRACTION` of what is available."""
    return int(MEMORY_FRACTION * available_memory())


def check_memory(nbytes: float, what: str, fix: str) -> None:
    """Refuse (before allocating) work whose arrays would need more than :func:`memory_budget`.

    ``what`` says what would be allocated (``"the trajectory: 1e9 samples x 5 signals"``),
    ``fix`` which option to change.
    """
    budget = memory_budget()
    if nbytes > budget:
        raise InputError(f"{what} would need {format_bytes(nbytes)} of memory, more than the "
                         f"{format_bytes(budget)} this run may use (half of the {format_bytes(available_memory())} "
                         f"available); {fix}")


def _count(n: float) -> str:
    """``1234567`` -> ``"1,234,567"``; beyond 1e15 as ``"2e+17"`` (no wall of digits)."""
    return f"{n:,.0f}" if abs(n) < 1e15 else f"{n:.3g}"


def check_count(n: float, limit: float, what: str, fix: str) -> None:
    """Refuse a count of work items above ``limit`` (a time budget), naming both."""
    if not n <= limit:
        raise InputError(f"{what}: {_count(n)} is more than the {_count(limit)} one run handles; {fix}")


def check_disk(nbytes: float, folder: str | Path, what: str, fix: str) -> None:
    """Refuse output that would not fit on the disk of ``folder`` (the nearest existing parent)."""
    p = Path(folder).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        free = shutil.disk_usage(p).free
    except OSError:
        return
    if nbytes > free:
        raise InputError(f"{what} would need about {format_bytes(nbytes)} on disk, but {p} has "
                         f"{format_bytes(free)} free; {fix}")


def check_simulation(horizon: float, dt: float, *, sampling: Any = None, n_signals: int = 5, n_runs: int = 1,
                     fixed_step: bool = False, horizon_option: str = "--horizon", dt_option: str = "--dt") -> None:
    """Resource guards of a simulation, before it starts.

    Parameters
    ----------
    horizon, dt : float
        Simulated time and output step (the integration step with ``fixed_step``) [s].
    sampling : Sampling, optional
        A sampled controller: its sample time must not exceed the horizon, and the number
        of controller samples is bounded by :data:`MAX_CONTROL_SAMPLES`.
    n_signals : int
        Signals stored per output sample (t, q, v, tau and the controller states).
    n_runs : int
        Simulations held in memory at once (a batch chunk).
    fixed_step : bool
        ``dt`` is the integration step of the batch simulator (bounded by
        :data:`MAX_FIXED_STEPS`).
    """
    for name, val in ((horizon_option, horizon), (dt_option, dt)):
        option(name, val, positive=True, what="seconds")
    if dt > horizon:
        raise InputError(f"{dt_option} {dt:g} s is longer than {horizon_option} {horizon:g} s: the run would have "
                         f"no sample after the start; give {dt_option} <= {horizon:g}")
    if sampling is not None:
        Ts = float(sampling.Ts)
        if dt >= Ts * (1 - 1e-9):  # the output step is the sample time: that is the option to change
            dt_option = "--sample-time"
        if Ts > horizon:
            raise InputError(f"--sample-time {Ts:g} s is longer than {horizon_option} {horizon:g} s: the controller "
                             f"would not run once; give --sample-time <= {horizon:g} or a longer {horizon_option}")
        check_count(horizon / Ts, MAX_CONTROL_SAMPLES, f"{horizon_option} {horizon:g} s at --sample-time {Ts:g} s is "
                    "a number of controller samples", "use a longer --sample-time or a shorter " + horizon_option)
    if fixed_step:
        check_count(horizon / dt, MAX_FIXED_STEPS, f"{horizon_option} {horizon:g} s at {dt_option} {dt:g} s is a "
                    "number of fixed steps", f"use a longer {dt_option} or a shorter {horizon_option}")
    n_out = horizon / dt + 1
    # the results are assembled from pieces and copied once or twice (concatenation, a
    # table for CSV output): three copies of every signal is the planned peak
    check_memory(3 * 8 * n_out * n_signals * n_runs,
                 f"{horizon_option} {horizon:g} s at {dt_option} {dt:g} s ({n_out:,.0f} samples x {n_signals} signals"
                 + (f" x {n_runs:,} runs" if n_runs > 1 else "") + ")",
                 f"raise {dt_option} or shorten {horizon_option}")


def check_tuning_size(n_scenarios: int, intervals: int) -> None:
    """Refuse a tuning NLP larger than :data:`MAX_TUNING_NODES` or the memory budget, before
    it is built (``n_scenarios`` = inertias x friction levels x step directions)."""
    option("--intervals", intervals, lo=MIN_INTERVALS, hi=MAX_INTERVALS, integer_=True,
           what="shooting intervals per scenario")
    nodes = n_scenarios * intervals
    what = f"{n_scenarios:,} tuning scenarios x {intervals} --intervals"
    fix = "use fewer inertias (--inertia lo:hi:n), friction levels or --intervals"
    check_count(nodes, MAX_TUNING_NODES, f"{what} is a number of NLP nodes", fix)
    check_memory(nodes * TUNING_NODE_BYTES, f"the tuning NLP of {what}", fix)


def check_move(x: float, where: str) -> float:
    """A signed move [rad]: finite, non-zero and at least :data:`MIN_POSITIVE` in size (the
    one check of the steps of simulate and study)."""
    real(x, where, unit="rad")
    if x == 0:
        raise InputError(f"{where}: a move of 0 rad has no response; give a non-zero size")
    if abs(x) < MIN_POSITIVE:
        raise InputError(f"{where}: {x:g} rad is no move (at least {MIN_POSITIVE:g} rad in size)")
    return float(x)


def check_band(band_pct: float | None, option_name: str = "--band") -> float | None:
    """A settling band in % of the step: in (0, 100) (the one check of simulate, tune and
    study); returns it as a fraction of the step (None passes)."""
    if band_pct is None:
        return None
    option(option_name, band_pct, what="% of the step")
    if not 0 < band_pct < 100:
        raise InputError(f"{option_name} {band_pct:g}: the settling band is a percentage of the step in (0, 100)")
    if band_pct < MIN_POSITIVE:
        raise InputError(f"{option_name} {band_pct:g}: the settling band must be at least {MIN_POSITIVE:g} % of the step")
    return band_pct / 100.0


def parse_angle(text, count: float, option_name: str):
    """An angle option: rad (``1e-4``, ``1e-4rad``) or encoder counts (``2counts``, ``2
    counts``, which need ``count`` > 0, one count [rad]); None passes. Returns rad, > 0."""
    import re

    if text is None:
        return None
    s = str(text).strip().lower().replace(" ", "")
    m = re.fullmatch(r"(.*?)(counts?|rad)?", s)
    value, unit = m.group(1), m.group(2) or "rad"
    x = real_text(value, f"{option_name} {text}", positive=True, unit="counts" if unit.startswith("count") else "rad")
    if unit.startswith("count"):
        if not count > 0:
            raise InputError(f"{option_name} {text}: an angle in encoder counts needs the encoder (--sample-time with "
                             "--encoder-counts or --encoder-resolution); or give it in rad")
        return x * count
    return x


def check_window_floor(floor: float | None, moves, where: str = "--in-position") -> None:
    """Refuse an in-position floor [rad] of more than half the smallest move: every move
    would be in position at once, and the settling spec would judge nothing. ``where``
    names it (the option, or a file's key)."""
    smallest = float(np.min(np.abs(np.asarray(moves, float))))
    if floor is not None and floor > 0.5 * smallest:
        raise InputError(f"{where} {floor:.3g} rad is more than half the smallest move ({smallest:g} rad): every "
                         "move would be in position at once; give a smaller window or larger moves")


def list_items(text: str, where: str, example: str) -> list[str]:
    """The items of a comma-separated list, stripped; an empty one (two commas, or one at
    the end) is refused, not dropped: it is a value the user meant to give."""
    items = [t.strip() for t in str(text).split(",")]
    for i, t in enumerate(items):
        if not t:
            raise InputError(f"{where} {text!r}: item {i + 1} is empty (two commas, or one at an end); give a list "
                             f"such as {example}")
    return items
