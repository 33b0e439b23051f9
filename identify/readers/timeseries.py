"""Time-series records for dynamic identification: reading and checking.

A :class:`TimeSeries` holds one experiment: time ``t`` [s], position ``q``, applied
torque/force ``tau`` and optionally a measured velocity ``v``. Records come from CSV files
(pandas) or MATLAB ``.mat`` files (:func:`scipy.io.loadmat`); the EMPS benchmark files
shipped in :mod:`frictune.data` are recognised and read with their own conventions
(:func:`emps_record`).

Checks (:func:`check_record`), each an :class:`~frictune.errors.InputError` naming the
file, the column and what to do:

* time stamps strictly increasing (no duplicates);
* uniform sampling: every step within ``SAMPLING_TOL`` (1 %) of the median step;
* no NaN or infinite samples in any column used;
* the torque column varies (peak-to-peak above 1e-9 of its magnitude) and so does the
  position;
* enough samples for the parameters asked: at least ``max(50, 10 (p + 2))`` after the
  segment and the decimation, ``p`` the number of free parameters.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from frictune.errors import InputError

__all__ = [
    "TimeSeries",
    "PDLoop",
    "read_timeseries",
    "emps_record",
    "check_record",
    "SAMPLING_TOL",
    "min_samples",
]

#: Largest accepted relative deviation of a sampling step from the median step.
SAMPLING_TOL = 0.01

#: Variable names of the EMPS benchmark files (Janot, Gautier, Brunot 2019).
EMPS_VARS = ("t", "qm", "qg", "vir", "gtau", "kp", "kv")


@dataclass(frozen=True)
class PDLoop:
    """The PD position loop an experiment ran in (EMPS, eq. 6 of its description).

    ``nu = kp kv (qr - q) - kv qd_f + extra``, clipped to ``+-limit``, and
    ``tau = gain nu``; ``qd_f`` is the controller's velocity: the difference of the
    two-sample mean of the measured position, ``qd_f(k) = (q(k) - q(k-2)) / (2 dt)``.

    Parameters
    ----------
    qr : ndarray
        Reference position at each sample.
    kp, kv : float
        Outer (position, 1/s) and inner (velocity, V/(m/s)) gains.
    gain : float
        Drive gain from controller output to force (``gtau``, N/V).
    extra : ndarray or None
        Signal added to the controller output at each sample (EMPS ``pulses_N``, in
        controller units: the data show ``vir = PD + pulses_N``).
    limit : float
        Controller output saturation (10 V for EMPS).
    """

    qr: np.ndarray
    kp: float
    kv: float
    gain: float = 1.0
    extra: np.ndarray | None = None
    limit: float = np.inf

    def take(self, idx: np.ndarray) -> "PDLoop":
        extra = None if self.extra is None else self.extra[idx]
        return replace(self, qr=self.qr[idx], extra=extra)


@dataclass(frozen=True)
class TimeSeries:
    """One experiment: time, position, applied torque and optional velocity.

    Parameters
    ----------
    t : ndarray
        Time stamps [s], strictly increasing, uniformly sampled.
    q : ndarray
        Measured position [rad or m].
    tau : ndarray
        Applied torque/force [N m or N], held constant between samples.
    v : ndarray or None
        Measured velocity, if the user has one.
    name : str
        Where the record came from (used in messages and plots).
    columns : dict
        Which file column each field came from (for error messages).
    loop : PDLoop or None
        The feedback loop the record was measured in, when known (enables the
        closed-loop validation of :meth:`DynamicFit.validate`).
    units : dict
        Units of ``t``, ``q``, ``tau`` when the file states them (EMPS: s, m, N; a CSV
        header ``q [mm]``), so a validation record in other units is refused.
    """

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    v: np.ndarray | None = None
    name: str = "record"
    columns: dict = field(default_factory=dict)
    loop: PDLoop | None = None
    units: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for k in ("t", "q", "tau", "v"):
            val = getattr(self, k)
            if val is not None:
                object.__setattr__(self, k, np.asarray(val, dtype=float).ravel())

    def __len__(self) -> int:
        return len(self.t)

    @property
    def dt(self) -> float:
        """Median sampling step [s]."""
        return float(np.median(np.diff(self.t)))

    def col(self, key: str) -> str:
        return self.columns.get(key, key)

    def take(self, idx: np.ndarray) -> "TimeSeries":
        v = None if self.v is None else self.v[idx]
        loop = None if self.loop is None else self.loop.take(idx)
        return replace(self, t=self.t[idx], q=self.q[idx], tau=self.tau[idx], v=v, loop=loop)

    def segment(self, start: float | None = None, stop: float | None = None) -> "TimeSeries":
        """The samples with ``start <= t <= stop`` (``None``: from the beginning / to the end)."""
        lo = -np.inf if start is None else start
        hi = np.inf if stop is None else stop
        if lo >= hi:
            raise InputError(f"{self.name}: segment start {start} must be before its end {stop}")
        return self.take(np.flatnonzero((self.t >= lo) & (self.t <= hi)))

    def decimate(self, n: int) -> "TimeSeries":
        """Every ``n``-th sample; the torque becomes the mean over each block of ``n``.

        The block mean is the constant torque with the same impulse as the measured
        piecewise-constant torque over the new, longer step.
        """
        if n < 1 or int(n) != n:
            raise InputError(f"--decimate must be a positive integer, got {n}")
        n = int(n)
        if n == 1:
            return self
        m = (len(self) - 1) // n
        idx = np.arange(m + 1) * n
        tau = self.tau[: m * n].reshape(m, n).mean(axis=1)
        out = self.take(idx)
        return replace(out, tau=np.r_[tau, self.tau[idx[-1]]])


def min_samples(n_params: int) -> int:
    """Shortest record accepted for ``n_params`` free parameters."""
    return max(50, 10 * (n_params + 2))


def check_record(rec: TimeSeries, n_params: int = 0, tol: float = SAMPLING_TOL) -> TimeSeries:
    """Validate a record (see the module docstring); return it unchanged when it passes.

    Raises
    ------
    InputError
        With the file, the column and the remedy in one line.
    """
    name = rec.name
    n = len(rec.t)
    for key in ("q", "tau", "v"):
        val = getattr(rec, key)
        if val is not None and len(val) != n:
            raise InputError(f"{name}: column '{rec.col(key)}' has {len(val)} samples, time has {n}")
    for key in ("t", "q", "tau", "v"):
        val = getattr(rec, key)
        if val is None:
            continue
        bad = ~np.isfinite(val)
        if bad.any():
            raise InputError(
                f"{name}: column '{rec.col(key)}' has {int(bad.sum())} NaN/inf samples (first at data row "
                f"{int(np.argmax(bad)) + 1}); remove or interpolate them"
            )
    need = min_samples(n_params)
    if n < need:
        raise InputError(
            f"{name}: record too short: {n} samples for {n_params} free parameters, need at least {need}; "
            "use a longer record, a wider --segment, less --decimate or fix parameters"
        )
    d = np.diff(rec.t)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0))
        kind = "duplicate" if d[i] == 0 else "decreasing"
        raise InputError(
            f"{name}: column '{rec.col('t')}' is not strictly increasing ({kind} time stamp at row {i + 1}: "
            f"{rec.t[i]:.9g} then {rec.t[i + 1]:.9g}); sort the record and drop duplicate time stamps"
        )
    med = float(np.median(d))
    dev = np.abs(d / med - 1.0)
    if dev.max() > tol:
        i = int(np.argmax(dev))
        raise InputError(
            f"{name}: irregular sampling in column '{rec.col('t')}': step at row {i + 1} is {d[i]:.6g} s, median "
            f"{med:.6g} s (tolerance {100 * tol:g} %); resample the record to a uniform time grid"
        )
    for key, what in (("tau", "torque"), ("q", "position")):
        val = getattr(rec, key)
        if np.ptp(val) <= 1e-9 * max(np.max(np.abs(val)), 1e-300):
            raise InputError(
                f"{name}: column '{rec.col(key)}' has no excitation ({what} is constant at {val[0]:.6g}); "
                "dynamic identification needs a record where the torque varies and the axis moves"
            )
    return rec


# --------------------------------------------------------------------------- reading
def _emps(data: dict, name: str) -> TimeSeries:
    """An EMPS benchmark file: force = gtau * vir (pulses are already inside ``vir``)."""
    from frictune.validate import real_array  # the boundary checks: real numbers, no text or complex

    from .steady import mat_scalar

    col = {k: real_array(data[k], f"{name}: variable '{k}'") for k in ("t", "qm", "qg", "vir")}
    gtau = mat_scalar(data["gtau"], f"{name}: variable 'gtau' (drive gain, N/V)", positive=True)
    extra = real_array(data["pulses_N"], f"{name}: variable 'pulses_N'") if "pulses_N" in data else None
    loop = PDLoop(
        qr=col["qg"],
        kp=mat_scalar(data["kp"], f"{name}: variable 'kp'", positive=True),
        kv=mat_scalar(data["kv"], f"{name}: variable 'kv'", positive=True),
        gain=gtau,
        extra=extra,
        limit=10.0,
    )
    return TimeSeries(
        col["t"], col["qm"], gtau * col["vir"], None, name,
        {"t": "t", "q": "qm", "tau": "gtau*vir"}, loop, {"t": "s", "q": "m", "tau": "N"},
    )


def _is_emps(keys: Sequence[str]) -> bool:
    return all(k in keys for k in EMPS_VARS)


def _load_mat(path: Path) -> dict:
    from .steady import load_mat  # structure checked first: a damaged file crashed scipy's reader

    return load_mat(path)


def _load_csv(path: Path) -> dict:
    import pandas as pd

    try:
        df = pd.read_csv(path, sep=None, engine="python", comment="#", encoding="utf-8-sig")  # a BOM is no column name
    except Exception as exc:  # pandas raises several types for a bad file
        raise InputError(f"{path}: cannot read as CSV ({exc})") from None
    df.columns = [str(c).strip() for c in df.columns]
    return {c: df[c] for c in df.columns}


def _column(data: dict, key: str, path: Path, what: str) -> np.ndarray:
    if key not in data:
        have = ", ".join(list(data)[:12])
        raise InputError(f"{path}: no column '{key}' for the {what} (columns: {have}); choose one with --{what}-col")
    val = np.asarray(data[key])
    if np.iscomplexobj(val):  # never drop an imaginary part silently
        raise InputError(f"{path}: column '{key}' ({what}) holds complex values; only real data are accepted")
    try:
        val = val.astype(float).ravel()
    except (TypeError, ValueError):
        raise InputError(f"{path}: column '{key}' ({what}) is not numeric") from None
    from frictune.validate import MAX_MAGNITUDE

    big = np.flatnonzero(np.isfinite(val) & (np.abs(val) > MAX_MAGNITUDE))
    if big.size:
        raise InputError(f"{path}: column '{key}' ({what}) row {big[0] + 1} is {val[big[0]]:g}, beyond "
                         f"{MAX_MAGNITUDE:g}; fix the export")
    return val


def read_timeseries(
    path: str | Path,
    time: str | None = None,
    position: str | None = None,
    torque: str | None = None,
    velocity: str | None = None,
    torque_scale: float = 1.0,
) -> TimeSeries:
    """Read one record from a ``.csv`` or ``.mat`` file.

    Parameters
    ----------
    path : str or Path
        CSV (any delimiter pandas can sniff; ``#`` comments) or MATLAB ``.mat`` file.
    time, position, torque, velocity : str or None
        Column (CSV) or variable (``.mat``) names. ``None`` means the default: an EMPS
        benchmark file is read with its own conventions (``t``, ``qm``, force ``gtau*vir``,
        the PD loop kept for validation); otherwise ``t``, ``q``, ``tau`` and no velocity.
    torque_scale : float
        Factor applied to the torque column (e.g. a drive gain in N/V).

    Returns
    -------
    TimeSeries
        Not yet checked: see :func:`check_record`.
    """
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{p}: is a folder, not a record (give a .csv or .mat file)")
    if not p.is_file():
        raise InputError(f"{p}: file not found")
    suffix = p.suffix.lower()
    if suffix == ".mat":
        data = _load_mat(p)
    elif suffix in (".csv", ".txt", ".tsv"):
        data = _load_csv(p)
    else:
        raise InputError(f"{p}: unknown file type '{suffix}'; give a .csv or .mat file")
    if _is_emps(list(data)) and all(c is None for c in (time, position, torque, velocity)) and torque_scale == 1.0:
        return _emps(data, str(p))
    cols = {"t": time or "t", "q": position or "q", "tau": torque or "tau"}
    if velocity:
        cols["v"] = velocity
    what = {"t": "time", "q": "position", "tau": "torque", "v": "velocity"}
    for k, c in cols.items():  # 'q' also names a column 'q [mm]' (its unit is then known)
        if c not in data:
            same = [name for name in data if re.sub(r"\s*\[[^\]]*\]\s*$", "", name) == c]
            cols[k] = same[0] if len(same) == 1 else c
    vals = {k: _column(data, c, p, what[k]) for k, c in cols.items()}
    units = {k: m.group(1).strip() for k, c in cols.items() if (m := re.search(r"\[([^\]]+)\]\s*$", c))}
    return TimeSeries(vals["t"], vals["q"], torque_scale * vals["tau"], vals.get("v"), str(p), cols, units=units)


def emps_record(which: str = "estimation") -> TimeSeries:
    """The shipped EMPS benchmark records (Janot, Gautier, Brunot 2019).

    Parameters
    ----------
    which : {"estimation", "validation"}
        ``DATA_EMPS.mat`` or ``DATA_EMPS_PULSES.mat``.
    """
    files = {"estimation": "DATA_EMPS.mat", "validation": "DATA_EMPS_PULSES.mat"}
    if which not in files:
        raise InputError(f"unknown EMPS record '{which}': use 'estimation' or 'validation'")
    from frictune.data import path as shipped

    return _emps(_load_mat(shipped(f"emps/{files[which]}")), f"EMPS/{files[which]}")
