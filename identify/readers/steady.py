"""Steady-state friction measurements: (velocity, torque) pairs from files.

Three sources, one result (:class:`StaticData`, SI units):

* a plain CSV table, one row per steady-state point (:func:`read_csv_table`); the
  columns are found by name (``velocity``/``v``/``qd``..., ``torque``/``tau``/``force``...)
  or given, units are given or read from the header (``velocity [rpm]``);
* the Maxon EPOS Studio recorder format (:func:`read_epos`): a folder or a glob of files,
  one constant-speed run per file. Each file becomes **one point**: the mean velocity and
  torque of its steady samples. The samples of one run are strongly correlated (torque
  ripple that repeats with the screw's position, the drive's averaging filter), so treating
  500 of them as independent would shrink the standard errors by about sqrt(500) without
  adding information and would weight each speed by its sample count. One mean per speed
  gives equal weight per set-point and honest residual-based errors; the within-file
  standard deviation is kept as ``scatter`` and reported. ``reduce="all"`` keeps every
  steady sample instead;
* constant-velocity plateaus of a time series (:func:`steady_plateaus`, :func:`read_emps`).

Every problem with a file raises :class:`~frictune.errors.InputError` naming the file,
the column or line, and what to do.
"""

from __future__ import annotations

import csv
import glob as _glob
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from struct import error as struct_error
from typing import Sequence

import numpy as np
import pandas as pd

from frictune.errors import InputError
from frictune.validate import MAX_MAGNITUDE, check_memory, format_bytes, memory_budget, real, real_array

__all__ = [
    "StaticData",
    "read_static",
    "read_csv_table",
    "read_epos",
    "steady_plateaus",
    "read_emps",
    "load_mat",
    "mat_scalar",
    "suspicious_units",
    "VELOCITY_UNITS",
    "TORQUE_UNITS",
]

#: Velocity units to SI (rad/s for rotary, m/s for linear axes).
VELOCITY_UNITS = {
    "rad/s": 1.0, "rpm": 2 * math.pi / 60, "1/min": 2 * math.pi / 60, "deg/s": math.pi / 180,
    "rps": 2 * math.pi, "m/s": 1.0, "mm/s": 1e-3,
}
#: Torque / force units to SI (N m, N). ``%`` needs a nominal torque.
TORQUE_UNITS = {"N m": 1.0, "mN m": 1e-3, "N": 1.0, "%": None}
_LINEAR = {"m/s", "mm/s"}

VELOCITY_NAMES = ("velocity", "vel", "v", "qd", "dq", "qdot", "dqdt", "omega", "w", "speed", "q'")
TORQUE_NAMES = ("torque", "tau", "trq", "force", "f", "u", "effort")
_DELIMITERS = (",", ";", "\t", "|")


@dataclass
class StaticData:
    """Steady-state friction measurements in SI units.

    Attributes
    ----------
    velocity : ndarray
        Steady velocity of each point [rad/s] (or [m/s] for a linear axis).
    torque : ndarray
        Torque (or force) that holds that velocity [N m] (or [N]).
    labels : list of str
        Where each point comes from (``file.csv`` or ``line 12``).
    scatter : ndarray or None
        Standard deviation of the torque samples averaged into each point (EPOS files and
        plateaus), same unit as ``torque``; ``None`` for one-sample points.
    n_samples : ndarray or None
        Number of samples averaged into each point.
    units : dict
        ``{"velocity": "rad/s", "torque": "N m"}`` or the linear ``m/s``, ``N``.
    source : str
        What was read (file, folder or pattern).
    notes : list of str
        What the reader did that the user should know (dropped samples, zero speeds).
    """

    velocity: np.ndarray
    torque: np.ndarray
    labels: list[str] = field(default_factory=list)
    scatter: np.ndarray | None = None
    n_samples: np.ndarray | None = None
    units: dict = field(default_factory=lambda: {"velocity": "rad/s", "torque": "N m"})
    source: str = ""
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.velocity = np.asarray(self.velocity, dtype=float).ravel()
        self.torque = np.asarray(self.torque, dtype=float).ravel()
        if self.velocity.shape != self.torque.shape:
            raise InputError(f"{self.source or 'data'}: velocity and torque have different lengths")
        if not self.labels:
            self.labels = [f"point {i + 1}" for i in range(self.velocity.size)]
        where = self.source or "data"
        for name, arr in (("velocity", self.velocity), ("torque", self.torque)):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise InputError(f"{where}: {name} of {self.labels[bad[0]]} is NaN or inf; remove or fix that row")
        if self.velocity.size == 0:
            raise InputError(f"{where}: no data points")

    @property
    def n(self) -> int:
        return int(self.velocity.size)

    def side(self, sign: int) -> "np.ndarray":
        """Boolean mask of the points with ``sign(v) == sign``."""
        return np.sign(self.velocity) == sign

    def subset(self, mask: np.ndarray) -> "StaticData":
        """The points selected by ``mask``."""
        idx = np.flatnonzero(mask)
        pick = (lambda a: None if a is None else np.asarray(a)[idx])
        return StaticData(self.velocity[idx], self.torque[idx], [self.labels[i] for i in idx],
                          pick(self.scatter), pick(self.n_samples), dict(self.units), self.source, list(self.notes))

    def to_frame(self) -> pd.DataFrame:
        """The points as a table (velocity, torque, label[, scatter, n_samples])."""
        df = pd.DataFrame({f"velocity [{self.units['velocity']}]": self.velocity,
                           f"torque [{self.units['torque']}]": self.torque, "label": self.labels})
        if self.scatter is not None:
            df[f"scatter [{self.units['torque']}]"] = self.scatter
            df["n_samples"] = self.n_samples
        return df


# --------------------------------------------------------------------------- units
def _norm_unit(text: str) -> str:
    return re.sub(r"[\s·*._]", "", str(text)).lower()


_VEL_ALIASES = {_norm_unit(k): k for k in VELOCITY_UNITS} | {"rad/sec": "rad/s", "radps": "rad/s", "u/min": "rpm"}
_TRQ_ALIASES = {_norm_unit(k): k for k in TORQUE_UNITS} | {"nm": "N m", "mnm": "mN m", "percent": "%", "n": "N"}


def velocity_unit(name: str | None, where: str = "") -> str:
    """Canonical velocity unit name (``rad/s``, ``rpm``, ``deg/s``, ``rps``, ``m/s``, ``mm/s``)."""
    key = _VEL_ALIASES.get(_norm_unit(name or "rad/s"))
    if key is None:
        raise InputError(f"{where}unknown velocity unit '{name}': use one of {', '.join(VELOCITY_UNITS)}")
    return key


def torque_unit(name: str | None, where: str = "") -> str:
    """Canonical torque unit name (``N m``, ``mN m``, ``N``, ``%``)."""
    key = _TRQ_ALIASES.get(_norm_unit(name or "N m"))
    if key is None:
        raise InputError(f"{where}unknown torque unit '{name}': use one of {', '.join(TORQUE_UNITS)} "
                         "(% needs --nominal-torque)")
    return key


def _torque_factor(unit: str, nominal: float | None, where: str) -> float:
    if unit != "%":
        if nominal is not None:  # it scales % only: on other units it would be ignored
            raise InputError(f"--nominal-torque: {where}the torque is in {unit}, not in % of a nominal torque; "
                             "leave --nominal-torque out (or give --torque-unit %)")
        return TORQUE_UNITS[unit]
    if nominal is None:
        raise InputError(f"{where}torque is in % of the nominal torque: pass --nominal-torque VALUE in N m "
                         "(the Maxon motor of the shipped screw-drive data: 9.84e-3)")
    if not (np.isfinite(nominal) and nominal > 0):
        raise InputError(f"--nominal-torque must be a positive number in N m, got {nominal}")
    return nominal / 100.0


def _si_units(vel_unit: str) -> dict:
    return {"velocity": "m/s", "torque": "N"} if vel_unit in _LINEAR else {"velocity": "rad/s", "torque": "N m"}


# --------------------------------------------------------------------------- plain CSV
def _split_name(col: str) -> tuple[str, str | None]:
    """``'velocity [rpm]'`` -> (``'velocity'``, ``'rpm'``); unit-less names give ``None``."""
    m = re.match(r"^\s*(.*?)\s*[\[(]\s*([^\])]*)\s*[\])]\s*$", str(col))
    return (m.group(1), m.group(2)) if m else (str(col).strip(), None)


def _find_column(columns: Sequence[str], given: str | None, candidates: Sequence[str], what: str,
                 option: str, where: str) -> str:
    if given is not None:
        if given in columns:
            return given
        hits = [c for c in columns if _split_name(c)[0].lower() == given.lower()]
        if len(hits) == 1:
            return hits[0]
        raise InputError(f"{where}: no column '{given}' ({what}); columns are {', '.join(map(repr, columns))}; "
                         f"pass {option} with one of them")
    bare = {c: _split_name(c)[0].lower().replace(" ", "_") for c in columns}
    for cand in candidates:
        hits = [c for c, b in bare.items() if b == cand]
        if hits:
            return hits[0]
    raise InputError(f"{where}: found no {what} column (looked for {', '.join(candidates)}); "
                     f"columns are {', '.join(map(repr, columns))}; pass {option} NAME")


def _sniff_delimiter(header: str, delimiter: str | None, where: str) -> str:
    if delimiter is not None and len(delimiter) != 1:
        raise InputError(f"--delimiter {delimiter!r}: give one character (',', ';' or a tab), or leave it out to "
                         "detect it")
    counts = {d: len(next(csv.reader([header], delimiter=d))) for d in _DELIMITERS}
    best = max(counts, key=counts.get)
    if delimiter is None:
        if counts[best] < 2:
            raise InputError(f"{where}: the header '{header[:60]}' has a single column; the file needs a velocity "
                             "and a torque column separated by ',', ';' or tab (or pass --delimiter)")
        return best
    if counts.get(delimiter, len(header.split(delimiter))) < 2 and counts[best] >= 2:
        raise InputError(f"{where}: with delimiter {delimiter!r} the header has one column, but the file looks "
                         f"{best!r}-separated: pass --delimiter {best!r} (or leave --delimiter out)")
    return delimiter


def read_csv_table(path: str | Path, *, velocity_col: str | None = None, torque_col: str | None = None,
                   velocity_unit_: str | None = None, torque_unit_: str | None = None,
                   nominal_torque: float | None = None, delimiter: str | None = None) -> StaticData:
    """Read a CSV table of steady-state points.

    Parameters
    ----------
    path : str or Path
        The file; one header row, then one row per point.
    velocity_col, torque_col : str, optional
        Column names; found automatically when left out (``velocity``, ``vel``, ``v``,
        ``qd``, ... and ``torque``, ``tau``, ``force``, ``f``, ``u``, ...), with or without a
        bracketed unit (``velocity [rpm]``).
    velocity_unit_, torque_unit_ : str, optional
        Units of the columns; default: the bracketed unit of the header, else rad/s and N m.
    nominal_torque : float, optional
        Nominal torque [N m] when the torque is in ``%``.
    delimiter : str, optional
        Field separator; sniffed from the header (``,``, ``;``, tab, ``|``) when left out.

    Returns
    -------
    StaticData
    """
    p = Path(path)
    where = str(p)
    try:
        # pandas holds a table of strings about 20 times the size of the text
        check_memory(20 * p.stat().st_size, f"{where}: reading this {format_bytes(p.stat().st_size)} table",
                     "give one row per steady-state point (a table of means), not the raw samples")
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{where}: file not found") from None
    except UnicodeDecodeError:
        raise InputError(f"{where}: not a text (UTF-8) CSV file") from None
    except OSError as exc:
        raise InputError(f"{where}: cannot read the file ({exc.strerror})") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(f"{where}: the file is empty; it needs a header row and one row per steady-state point")
    sep = _sniff_delimiter(lines[0], delimiter, where)
    header = [h.strip() for h in next(csv.reader([lines[0]], delimiter=sep))]
    seen: dict[str, int] = {}
    for i, h in enumerate(header):
        if h in seen:
            raise InputError(f"{where}: duplicate column name '{h}' in the header (columns {seen[h] + 1} and {i + 1}); "
                             "rename one of them")
        seen[h] = i
    if len(lines) < 2:
        raise InputError(f"{where}: the file has a header but no data rows")
    try:
        df = pd.read_csv(io.StringIO("\n".join(lines)), sep=sep, dtype=str, skipinitialspace=True,
                         keep_default_na=False)
    except pd.errors.ParserError as exc:
        raise InputError(f"{where}: cannot parse as {sep!r}-separated CSV ({str(exc).splitlines()[0]})") from None
    df.columns = header
    vcol = _find_column(header, velocity_col, VELOCITY_NAMES, "velocity", "--velocity-col", where)
    tcol = _find_column(header, torque_col, TORQUE_NAMES, "torque", "--torque-col", where)
    vu = velocity_unit(velocity_unit_ or _split_name(vcol)[1],  # a unit given names its option, else the column
                       f"--velocity-unit {velocity_unit_}: " if velocity_unit_ else f"{where}: column '{vcol}': ")
    tu = torque_unit(torque_unit_ or _split_name(tcol)[1],
                     f"--torque-unit {torque_unit_}: " if torque_unit_ else f"{where}: column '{tcol}': ")
    cols = {}
    for col in (vcol, tcol):
        raw = df[col].fillna("").str.strip()  # a short row has no cell: an empty one
        num = pd.to_numeric(raw, errors="coerce")
        bad = np.flatnonzero(num.isna().to_numpy() & ~raw.str.lower().isin(["nan", "inf", "-inf", "+inf"]).to_numpy())
        if bad.size:
            cell = raw.iloc[bad[0]]
            what = "an empty cell" if cell == "" else f"'{cell}' is not a number"
            raise InputError(f"{where}: column '{col}' data row {bad[0] + 1}: {what}; fix or delete that row")
        vals = num.to_numpy(dtype=float)
        nonfinite = np.flatnonzero(~np.isfinite(vals))
        if nonfinite.size:
            raise InputError(f"{where}: column '{col}' data row {nonfinite[0] + 1} is {raw.iloc[nonfinite[0]]}; "
                             "remove or fix the rows with NaN or inf")
        big = np.flatnonzero(np.abs(vals) > MAX_MAGNITUDE)
        if big.size:
            raise InputError(f"{where}: column '{col}' data row {big[0] + 1} is {raw.iloc[big[0]]}, beyond "
                             f"{MAX_MAGNITUDE:g}: no steady-state speed or torque is that large; fix that row")
        cols[col] = vals
    fv = VELOCITY_UNITS[vu]
    ft = _torque_factor(tu, nominal_torque, f"{where}: ")
    labels = [f"row {i + 1}" for i in range(len(df))]
    return StaticData(cols[vcol] * fv, cols[tcol] * ft, labels, units=_si_units(vu), source=where,
                      notes=[f"{where}: columns '{vcol}' [{vu}] and '{tcol}' [{tu}]"])


# --------------------------------------------------------------------------- EPOS
def _is_epos(path: Path) -> bool:
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            head = [fh.readline() for _ in range(20)]
    except OSError:
        return False
    return any(ln.startswith("Sampling period:") for ln in head)


def _epos_cell(cell: str) -> str:
    # some exports end lines with ',,' and a few carry a hand-written note after it
    return cell.split(",,")[0].strip().strip('"')


def _read_epos_file(path: Path) -> tuple[np.ndarray, np.ndarray, str, str]:
    where = str(path)
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    unit_row = next((i for i, ln in enumerate(lines[:40]) if _epos_cell(ln).lower().startswith("ms;")), None)
    if unit_row is None:
        raise InputError(f"{where}: EPOS recorder file without the 'ms;<unit>;<unit>' row; is it a complete export?")
    if unit_row == 0:
        raise InputError(f"{where}: EPOS recorder file without the channel-name row above its unit row")
    names = [_epos_cell(c) for c in lines[unit_row - 1].split(";")]
    units = [_epos_cell(c) for c in lines[unit_row].split(";")]
    try:
        iv = next(i for i, n in enumerate(names) if "velocity" in n.lower())
        it = next(i for i, n in enumerate(names) if "torque" in n.lower() or "current" in n.lower())
    except StopIteration:
        raise InputError(f"{where}: EPOS channels {names[1:]} lack a velocity and a torque channel") from None
    rows = [[_epos_cell(c) for c in ln.split(";")] for ln in lines[unit_row + 1:] if ln.strip(" ,\r")]
    if not rows:
        raise InputError(f"{where}: EPOS recorder file without samples")
    try:
        v = np.array([float(r[iv]) for r in rows])
        t = np.array([float(r[it]) for r in rows])
    except (ValueError, IndexError):
        bad = next(k for k, r in enumerate(rows) if not _floatable(r, (iv, it)))
        raise InputError(f"{where}: line {unit_row + 2 + bad}: '{';'.join(rows[bad])[:60]}' is not a sample "
                         "'time;velocity;torque'") from None
    for name, x in (("velocity", v), ("torque", t)):
        bad = np.flatnonzero(~np.isfinite(x) | (np.abs(x) > MAX_MAGNITUDE))
        if bad.size:
            raise InputError(f"{where}: line {unit_row + 2 + bad[0]}: {name} sample {x[bad[0]]:g} is "
                             + ("NaN or inf" if not np.isfinite(x[bad[0]]) else f"beyond {MAX_MAGNITUDE:g}")
                             + "; remove or fix that line")
    return v, t, units[iv], units[it]


def _floatable(row: list[str], idx: tuple[int, ...]) -> bool:
    try:
        [float(row[i]) for i in idx]
        return True
    except (ValueError, IndexError):
        return False


def _steady_mask(v: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Samples at the run's steady speed whose velocity and torque are not outliers.

    The leading samples before the velocity first comes within ``tol`` of the run's
    median are a start-up transient (``tol``: 10 % of the median speed, at least 4 robust
    standard deviations of the velocity and 2 recorder counts); after that, samples whose
    velocity or torque is more than 6 robust standard deviations (1.4826 MAD) from the
    median are outliers (drive 3 has three hand-marked glitch samples, e.g. -1200 %).
    """
    def robust(x):
        med = np.median(x)
        return med, 1.4826 * np.median(np.abs(x - med))

    mv, sv = robust(v)
    tol = max(0.1 * abs(mv), 4 * sv, 2.0)
    start = int(np.argmax(np.abs(v - mv) <= tol))
    keep = np.arange(v.size) >= start
    for x in (v, tau):
        med, sd = robust(x[keep])
        if sd > 0:
            keep &= np.abs(x - med) <= 6 * sd
    return keep


def _expand(paths: Sequence[str | Path]) -> list[Path]:
    out: list[Path] = []
    for item in paths:
        s = str(item)
        p = Path(s)
        if p.is_dir():
            found = sorted(p.glob("*.csv"))
            if not found:
                raise InputError(f"{p}: folder without *.csv files")
            out += found
        elif any(ch in s for ch in "*?["):
            found = sorted(Path(f) for f in _glob.glob(s))
            if not found:
                raise InputError(f"{s}: the pattern matches no file")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise InputError(f"{s}: file not found")
    return out


def read_epos(paths: str | Path | Sequence[str | Path], *, nominal_torque: float | None = None,
              velocity_unit_: str | None = None, torque_unit_: str | None = None,
              negate: bool = False, reduce: str = "mean") -> StaticData:
    """Read Maxon EPOS Studio recorder exports, one constant-speed run per file.

    Parameters
    ----------
    paths : str, Path or list
        Files, folders (all ``*.csv`` inside) or glob patterns.
    nominal_torque : float, optional
        Nominal motor torque [N m]; needed when the torque channel is in ``%``.
    velocity_unit_, torque_unit_ : str, optional
        Override the units written in the files (``rpm``, ``%``).
    negate : bool
        Flip the sign of both channels (the screw-drive data's authors do this so that the
        file name ``n...`` is the negative direction).
    reduce : {"mean", "all"}
        One point per file (mean of the steady samples; default, see the module docstring)
        or every steady sample.

    Returns
    -------
    StaticData
        Motor-side velocity [rad/s] and torque [N m]; ``scatter`` is the within-run standard
        deviation of the torque, ``n_samples`` the number of steady samples used.
    """
    if reduce not in ("mean", "all"):
        raise InputError(f"reduce must be 'mean' or 'all', got {reduce!r}")
    items = [paths] if isinstance(paths, (str, Path)) else list(paths)
    files = _expand(items)
    source = ", ".join(map(str, items))
    vs, ts, sc, ns, labels, notes = [], [], [], [], [], []
    dropped = []
    for f in files:
        v, t, vu, tu = _read_epos_file(f)
        vu = velocity_unit(velocity_unit_ or vu, f"--velocity-unit {velocity_unit_}: " if velocity_unit_ else f"{f}: ")
        tu = torque_unit(torque_unit_ or tu, f"--torque-unit {torque_unit_}: " if torque_unit_ else f"{f}: ")
        fv, ft = VELOCITY_UNITS[vu], _torque_factor(tu, nominal_torque, f"{f}: ")
        sign = -1.0 if negate else 1.0
        m = _steady_mask(v, t)
        if not m.any():
            raise InputError(f"{f}: no steady samples (the run never settles at a constant speed); drop this file")
        if m.sum() < len(v):
            dropped.append(f"{f.name}: {len(v) - m.sum()}")
        v, t = sign * fv * v[m], sign * ft * t[m]
        if reduce == "mean":
            vs.append(v.mean()); ts.append(t.mean()); sc.append(t.std(ddof=1) if t.size > 1 else 0.0)
            ns.append(t.size); labels.append(f.name)
        else:
            vs += list(v); ts += list(t); sc += [0.0] * t.size; ns += [1] * t.size
            labels += [f"{f.name}#{k}" for k in range(t.size)]
    if dropped:
        notes.append("samples dropped as start-up transient or outlier (> 6 robust sigma): " + ", ".join(dropped))
    notes.append(f"{len(files)} EPOS run(s), {'one mean point per run' if reduce == 'mean' else 'all steady samples'}"
                 + (", signs negated" if negate else ""))
    return StaticData(np.array(vs), np.array(ts), labels, np.array(sc), np.array(ns), _si_units(vu), source, notes)


# --------------------------------------------------------------------------- time series
def steady_plateaus(t, velocity, torque, *, accel_tol: float | None = None, min_speed: float | None = None,
                    settle: float = 0.1, min_duration: float = 0.1, source: str = "time series",
                    units: dict | None = None) -> StaticData:
    """Constant-velocity plateaus of a time series as steady-state points.

    A plateau is a run of samples with ``|a| <= accel_tol`` and ``|v| >= min_speed``; its
    first ``settle`` seconds (the torque transient after the acceleration) are dropped and
    it is kept if at least ``min_duration`` seconds remain. Each plateau gives one point:
    its mean velocity and torque.

    Parameters
    ----------
    t, velocity, torque : array_like
        Time [s], (filtered) velocity and torque, same length, uniform sampling.
    accel_tol : float, optional
        Largest |acceleration| on a plateau; default ``0.2 max|v|`` per second.
    min_speed : float, optional
        Smallest |v| on a plateau; default 5 % of ``max|v|``.
    settle, min_duration : float
        Seconds dropped at the start of a plateau and seconds it must keep.

    Returns
    -------
    StaticData
    """
    t, v, tau = (np.asarray(x, dtype=float).ravel() for x in (t, velocity, torque))
    dt = float(np.median(np.diff(t)))
    vmax = float(np.max(np.abs(v)))
    a = np.gradient(v, dt)
    accel_tol = 0.2 * vmax if accel_tol is None else accel_tol
    min_speed = 0.05 * vmax if min_speed is None else min_speed
    mask = (np.abs(a) <= accel_tol) & (np.abs(v) >= min_speed)
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    k_settle, k_min = int(round(settle / dt)), max(int(round(min_duration / dt)), 2)
    pts = []
    for s, e in zip(edges[::2], edges[1::2]):
        s += k_settle
        if e - s >= k_min:
            pts.append((v[s:e].mean(), tau[s:e].mean(), tau[s:e].std(ddof=1), e - s, f"t={t[s]:.2f}-{t[e - 1]:.2f} s"))
    if not pts:
        raise InputError(f"{source}: no constant-velocity plateau found (|a| <= {accel_tol:g}, |v| >= {min_speed:g}, "
                         f"at least {settle + min_duration:g} s long)")
    vv, tt, ss, nn, ll = zip(*pts)
    return StaticData(np.array(vv), np.array(tt), list(ll), np.array(ss), np.array(nn),
                      units or {"velocity": "rad/s", "torque": "N m"}, source,
                      [f"{len(pts)} constant-velocity plateaus (settle {settle:g} s dropped from each)"])


def read_emps(path: str | Path | None = None, *, cutoff_hz: float = 20.0, **kwargs) -> StaticData:
    """Constant-velocity plateaus of the EMPS benchmark record (force [N], velocity [m/s]).

    The position ``qm`` is low-pass filtered (4th-order Butterworth, ``cutoff_hz``,
    zero-phase) and differentiated; force = ``gtau * vir``. See :func:`steady_plateaus`.

    Parameters
    ----------
    path : str or Path, optional
        ``DATA_EMPS.mat``; default: the copy shipped in ``frictune.data``.
    """
    from scipy.signal import butter, filtfilt

    if path is None:
        from frictune.data import path as shipped

        path = shipped("emps/DATA_EMPS.mat")
    d = load_mat(path, ("t", "qm", "vir", "gtau"), "an EMPS record")
    t, q, vir = (real_array(d[k], f"{path}: variable '{k}'", min_size=2) for k in ("t", "qm", "vir"))
    gtau = mat_scalar(d["gtau"], f"{path}: variable 'gtau' (drive gain, N/V)", positive=True)
    if not (t.size == q.size == vir.size):
        raise InputError(f"{path}: variables t, qm and vir have {t.size}, {q.size} and {vir.size} samples; they "
                         "must be of one length")
    if np.any(np.diff(t) <= 0):
        raise InputError(f"{path}: variable 't' is not strictly increasing; sort the record")
    if t.size < 16:  # the zero-phase 4th-order filter needs 3 x (order + 1) samples and more
        raise InputError(f"{path}: only {t.size} samples; a record for plateaus needs many more")
    force = vir * gtau
    dt = float(np.median(np.diff(t)))
    if not 0 < 2 * cutoff_hz * dt < 1:
        raise InputError(f"{path}: the filter cut-off {cutoff_hz:g} Hz must lie below the Nyquist frequency "
                         f"{0.5 / dt:g} Hz of the record")
    b, a = butter(4, 2 * cutoff_hz * dt)
    v = np.gradient(filtfilt(b, a, q), dt)
    return steady_plateaus(t, v, force, source=str(path), units={"velocity": "m/s", "torque": "N"}, **kwargs)


# --------------------------------------------------------------------------- plausibility
#: Fastest plausible motor speed [rad/s] of a rotary axis: about 14,300 rpm. Positioning
#: servo motors are rated at 3000-6000 rpm (314-628 rad/s) and reach 10,000 rpm at most;
#: a "rad/s" column going beyond this is far more likely in rpm (1500 rpm = 157 rad/s).
MAX_ROTARY_SPEED = 1500.0


def suspicious_units(data: StaticData) -> list[str]:
    """Why the velocity of a rotary axis labelled (or defaulted to) rad/s looks like rpm:
    empty when it does not. The caller skips this when the user gave ``--velocity-unit``.

    Two signs, each enough: speeds beyond :data:`MAX_ROTARY_SPEED`; or set-points that
    are all whole numbers, at least four of them and up to 20 or more (a sweep typed in
    rpm: 10, 20, 50, 100 ...), which measured means in rad/s never are. Speeds that are
    merely rescaled by 60/(2 pi) are not detectable from the data (a friction curve
    stretched along the speed axis is still a friction curve).
    """
    if data.units.get("velocity") != "rad/s" or data.n == 0:
        return []
    s = np.abs(data.velocity[data.velocity != 0])
    if s.size == 0:
        return []
    fix = ("if they are rpm pass --velocity-unit rpm (factor 2 pi/60 = 0.105); if they really are rad/s pass "
           "--velocity-unit rad/s")
    vmax = float(s.max())
    if vmax > MAX_ROTARY_SPEED:
        return [f"{data.source}: speeds up to {vmax:.6g} under rad/s would be {vmax * 60 / (2 * math.pi):,.0f} rpm, "
                f"beyond any servo motor: they look like rpm; {fix}"]
    sp = np.unique(s)
    if sp.size >= 4 and vmax >= 20 and np.all(np.abs(sp - np.round(sp)) <= 1e-9 * sp):
        shown = ", ".join(f"{x:g}" for x in sp[:5]) + (" ..." if sp.size > 5 else "")
        return [f"{data.source}: the speeds are whole-number set-points ({shown}) under rad/s, like a sweep typed in "
                f"rpm; {fix}"]
    return []


# --------------------------------------------------------------------------- .mat files
#: MAT v5 data types (miINT8 ... miUTF32) and their item sizes; 14 miMATRIX, 15 miCOMPRESSED.
_MI_SIZE = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8, 16: 1, 17: 2, 18: 4}
#: Array classes: 1 cell, 2 struct, 3 object, 4 char, 5 sparse, 6-15 numeric.
_NUMERIC_CLASSES = set(range(6, 16))


class _MatDamage(Exception):
    """A MAT v5 structure that scipy's reader would misread (or crash on)."""


def _mat_elements(buf: bytes, pos: int, end: int, order: str):
    """Yield ``(type, data_start, size)`` of the data elements in ``buf[pos:end]``."""
    import struct

    while pos < end:
        if end - pos < 8:
            raise _MatDamage(f"{end - pos} stray bytes at offset {pos}")
        word, size = struct.unpack_from(order + "II", buf, pos)
        if word >> 16:  # small data element: 2-byte size, 2-byte type, data in the next 4 bytes
            typ, size, start, step = word & 0xFFFF, word >> 16, pos + 4, 8
            if size > 4:
                raise _MatDamage(f"a small element of {size} bytes at offset {pos}")
        else:
            typ, start = word, pos + 8
            step = 8 + size + (0 if typ == 15 else (-size) % 8)
        if typ not in _MI_SIZE and typ not in (14, 15):
            raise _MatDamage(f"unknown data type {typ} at offset {pos}")
        if start + size > end:
            raise _MatDamage(f"an element of {size} bytes at offset {pos} runs past its end")
        yield typ, start, size
        pos += step


def _check_matrix(buf: bytes, start: int, size: int, order: str, budget: int, depth: int = 0) -> None:
    """Check one miMATRIX element: flags, dimensions, name and data sizes consistent."""
    import struct

    if depth > 20:
        raise _MatDamage("arrays nested more than 20 levels deep")
    if size == 0:
        return  # an empty cell element
    subs = list(_mat_elements(buf, start, start + size, order))
    if len(subs) < 3 or subs[0][0] != 6 or subs[0][2] != 8 or subs[1][0] != 5 or subs[1][2] < 8 or subs[1][2] % 4:
        raise _MatDamage(f"an array at offset {start} without valid flags and dimensions")
    flags = struct.unpack_from(order + "I", buf, subs[0][1])[0]
    cls, is_complex = flags & 0xFF, bool(flags & 0x0800)
    dims = struct.unpack_from(order + f"{subs[1][2] // 4}i", buf, subs[1][1])
    if any(d < 0 for d in dims):
        raise _MatDamage(f"negative dimensions {dims}")
    n = math.prod(dims)
    if n > budget:
        raise _MatDamage(f"an array of {n:,} elements, more than this run's memory allows")
    data = subs[3:]
    if cls in _NUMERIC_CLASSES or cls == 4:
        if len(data) != (2 if is_complex and cls != 4 else 1):  # real part, and the imaginary one when flagged
            raise _MatDamage(f"an array at offset {start} with {len(data)} data parts "
                             f"({'complex' if is_complex else 'real'} flagged)")
        for typ, s0, sz in data:
            # UTF-8 text has no fixed size per character; everything else must fill its dimensions
            if typ not in _MI_SIZE or (sz != n * _MI_SIZE[typ] and not (cls == 4 and typ == 16)):
                raise _MatDamage(f"array data of {sz} bytes at offset {s0} for {n} elements")
    elif cls in (1, 2, 3):
        for typ, s0, sz in data:
            if typ == 14:
                _check_matrix(buf, s0, sz, order, budget, depth + 1)
            elif typ not in _MI_SIZE:
                raise _MatDamage(f"a cell or struct element of type {typ} at offset {s0}")
    elif cls != 5:  # sparse matrices keep their index vectors; function handles etc. are refused
        raise _MatDamage(f"array class {cls} (not numeric data)")


def _check_mat_structure(p: Path) -> None:
    """Walk a MAT v5 file's elements before scipy reads it.

    scipy's compiled MAT reader trusts the element tags: a damaged type or size made it
    read out of bounds and kill the process (a segmentation fault, found by the
    property-based test), which no error handling can turn into a one-line answer. Other
    versions (v4, v7.3/HDF5) are left to scipy's own checks.
    """
    import zlib

    buf = p.read_bytes()
    if len(buf) < 128 or not buf.startswith(b"MATLAB 5.0 MAT-file"):
        return
    order = {b"IM": "<", b"MI": ">"}.get(buf[126:128])
    if order is None:
        raise _MatDamage("the byte-order mark of the header is damaged")
    budget = max(memory_budget() // 8, 1)
    for typ, start, size in _mat_elements(buf, 128, len(buf), order):
        if typ == 15:
            inflater = zlib.decompressobj()
            try:
                inner = inflater.decompress(buf[start:start + size], 8 * budget)
            except zlib.error as exc:
                raise _MatDamage(f"a compressed variable that does not inflate ({exc})") from None
            if inflater.unconsumed_tail:
                raise _MatDamage("a compressed variable larger than this run's memory allows")
            for ityp, istart, isize in _mat_elements(inner, 0, len(inner), order):
                if ityp != 14:
                    raise _MatDamage(f"a compressed element of type {ityp}")
                _check_matrix(inner, istart, isize, order, budget)
        elif typ == 14:
            _check_matrix(buf, start, size, order, budget)
        else:
            raise _MatDamage(f"a top-level element of type {typ} at offset {start - 8}")


def load_mat(path: str | Path, needed: Sequence[str] = (), what: str = "a MATLAB record") -> dict:
    """The variables of a MATLAB ``.mat`` file (``__header__`` and the like dropped).

    Every failure is a one-line :class:`InputError`: not a .mat file (or a v7.3/HDF5 one,
    which scipy cannot read), a damaged structure (checked before scipy reads it, see
    :func:`_check_mat_structure`), or a ``needed`` variable missing.
    """
    from scipy.io import loadmat

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: file not found")
    try:
        _check_mat_structure(p)
    except _MatDamage as exc:
        raise InputError(f"{p}: a damaged MATLAB .mat file ({exc}); export it again") from None
    except (OSError, struct_error) as exc:
        raise InputError(f"{p}: cannot read as a MATLAB .mat file ({exc})") from None
    try:
        raw = loadmat(str(p))
    except NotImplementedError:
        raise InputError(f"{p}: a MATLAB v7.3 (HDF5) file; save it with -v7 (or older) to read it") from None
    except Exception as exc:  # noqa: BLE001 - scipy raises many types for a damaged file
        first = str(exc).strip().splitlines()[0][:80] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{p}: cannot read as a MATLAB .mat file ({first})") from None
    data = {k: v for k, v in raw.items() if not k.startswith("__")}
    missing = [k for k in needed if k not in data]
    if missing:
        have = ", ".join(list(data)[:12]) or "none"
        raise InputError(f"{p}: not {what}: lacks the variable(s) {', '.join(missing)} (variables: {have})")
    return data


def mat_scalar(value, where: str, *, positive: bool = False) -> float:
    """One real number stored as a MATLAB scalar (a 1 x 1 array): not text, empty, complex."""
    arr = real_array(value, where)
    if arr.size != 1:
        raise InputError(f"{where}: {arr.size} values where one number is expected")
    return real(float(arr[0]), where, positive=positive)


# --------------------------------------------------------------------------- dispatch
def read_static(data: str | Path | Sequence[str | Path], *, velocity_col: str | None = None,
                torque_col: str | None = None, velocity_unit: str | None = None, torque_unit: str | None = None,
                nominal_torque: float | None = None, delimiter: str | None = None, negate: bool = False,
                reduce: str = "mean") -> StaticData:
    """Read steady-state measurements from a CSV table or EPOS recorder files.

    A folder, a glob pattern, several files or a file whose header has ``Sampling period:``
    is read as EPOS recorder runs (:func:`read_epos`); a single other file as a CSV table
    (:func:`read_csv_table`). See those functions for the parameters.

    Returns
    -------
    StaticData
    """
    items = [data] if isinstance(data, (str, Path)) else list(data)
    if not items:
        raise InputError("no data file given")
    files = _expand(items)
    if len(files) > 1 or any(Path(str(i)).is_dir() for i in items) or _is_epos(files[0]):
        not_epos = [f for f in files if not _is_epos(f)]
        if not_epos:
            if len(files) > 1:
                raise InputError(f"{not_epos[0]}: not an EPOS recorder export; several files or a folder must all be "
                                 "EPOS runs (one speed each); give a single CSV table otherwise")
            raise InputError(f"{not_epos[0]}: not an EPOS recorder export")
        if velocity_col or torque_col:
            raise InputError("--velocity-col/--torque-col apply to CSV tables, not to EPOS recorder files")
        data_ = read_epos(files, nominal_torque=nominal_torque, velocity_unit_=velocity_unit,
                          torque_unit_=torque_unit, negate=negate, reduce=reduce)
        data_.source = ", ".join(map(str, items))
        return data_
    out = read_csv_table(files[0], velocity_col=velocity_col, torque_col=torque_col, velocity_unit_=velocity_unit,
                         torque_unit_=torque_unit, nominal_torque=nominal_torque, delimiter=delimiter)
    if negate:
        out.velocity, out.torque = -out.velocity, -out.torque
    return out
