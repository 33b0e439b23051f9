"""Static friction identification: ``tau = F_f(v) + offset`` from steady-state points.

The fit is a bounded nonlinear least-squares problem, written in CasADi::

    min_theta  1/2 sum_i (tau_i - F_f(v_i; theta) - offset)^2      lb <= theta <= ub

with the parameters of :class:`~frictune.identify.models.ModelSpec` (``Fs = Fc + dF``,
``dF >= 0``, so ``Fs >= Fc`` holds by construction). This module is the entry point
(:func:`fit_static`) and the checks of the data and of the fitted model; the parts live in

* :mod:`.model`: the residuals as a CasADi MX graph and the problem's cached functions;
* :mod:`.solver`: the bounded Newton/LM solver (IPOPT fallback), the data-derived
  starts and the Gauss-Newton covariance;
* :mod:`.result`: :class:`StaticFit`, its Table 1 report and the friction JSON.

The public names (:class:`StaticFit`, :class:`FitColumn`, :func:`residual_model`, ``TABLE_ROWS``) are
importable from here as before; the private helpers from the module that defines them.
"""

from __future__ import annotations

import math

import numpy as np

from frictune.errors import InputError
from frictune.stats import half_width

from ..models import ModelSpec
from ..readers.steady import StaticData
from .model import residual_model  # noqa: F401 - public, in __all__
from .result import COLUMN_TITLES, COLUMNS, TABLE_ROWS, FitColumn, StaticFit, _correlations, _friction, \
    _side_dofs, _stats, _table
from .solver import CONVERGED, _solve, _starts

__all__ = ["fit_static", "StaticFit", "FitColumn", "residual_model", "TABLE_ROWS"]


def _check(data: StaticData, spec: ModelSpec, symmetric_only: bool) -> np.ndarray:
    where = data.source or "data"
    moving = data.velocity != 0
    if not moving.any():
        raise InputError(f"{where}: all velocities are zero; a static fit needs steady points at non-zero speed "
                         "(check --velocity-col and the unit)")
    npos, nneg = int((data.velocity > 0).sum()), int((data.velocity < 0).sum())
    k = len(spec.side_names())
    if not symmetric_only:
        if npos == 0 or nneg == 0:
            sign = "negative" if npos == 0 else "positive"
            raise InputError(f"{where}: all velocities are {sign}; the asymmetric fit needs both directions "
                             "(measure the other direction, or pass --symmetric for one curve)")
        for side, m in (("q'>0", npos), ("q'<0", nneg)):
            if m < k:
                raise InputError(f"{where}: only {m} point(s) with {side} for the {k} parameters of that side "
                                 f"({', '.join(spec.side_names()).replace('dF', 'Fs-Fc')}); measure more speeds or use a simpler --model/--beta")
    ksym = k + (1 if spec.offset else 0)
    if npos + nneg < ksym:
        raise InputError(f"{where}: only {npos + nneg} moving point(s) for {ksym} parameters")
    if spec.offset and (npos == 0 or nneg == 0):
        raise InputError(f"{where}: an offset cannot be told from Coulomb friction with data in one direction only; "
                         "drop --offset or measure both directions")
    _check_degenerate(data, spec, symmetric_only, k)
    return moving


#: Two speeds within this ratio count as one set-point (see :func:`distinct_speeds`).
SPEED_TOL = 0.01


def distinct_speeds(speeds: np.ndarray, tol: float = SPEED_TOL) -> np.ndarray:
    """The distinct set-points among speed magnitudes (the slowest speed of each group).

    A group starts at the slowest speed not yet grouped and takes every speed up to
    ``(1 + tol)`` times it. The means of repeated runs at one set-point differ by far less
    than 1 %, while the speeds of a sweep step by 10 % or more (the screw-drive runs:
    2 ... 200 rpm, at least 10 % apart; Table 1: 27 % steps), so 1 % separates "the same
    speed again" from "another speed". A group's width is bounded (it is not a chain of
    neighbours), so a dense cloud of raw samples never collapses into one "speed".
    """
    s = np.sort(np.abs(np.asarray(speeds, dtype=float)))
    s = s[s > 0]
    starts = []
    i = 0
    while i < s.size:
        starts.append(s[i])
        i = int(np.searchsorted(s, s[i] * (1.0 + tol), side="right"))
    return np.array(starts)


def _check_degenerate(data: StaticData, spec: ModelSpec, symmetric_only: bool, k: int) -> None:
    """Refuse data from which the model cannot be determined (one-line :class:`InputError`).

    * **no torque variation**: the same torque at every speed (to 1e-9 of its size) holds
      no friction curve: friction changes sign with the direction and, within one, has a
      shape to fit; it is most often the wrong column;
    * **friction opposing the wrong way**: the median torque at positive speeds below the
      median at negative speeds (whatever the offset), or, without ``--offset``, the
      median of ``sgn(v) tau`` negative on a side: a fit would put friction at its bound
      0 (the seed's sign convention flipped, suggest ``--flip-torque``; or a load larger
      than friction on one side, suggest ``--offset``);
    * **fewer distinct speeds than parameters per side**: a curve with ``k`` parameters
      through fewer than ``k`` distinct speeds is not unique (repeating a speed only
      averages its noise; 4 parameters through 2 speeds put Fc off by 2x), counted by
      :func:`distinct_speeds`.
    """
    where = data.source or "data"
    v, tau = data.velocity, data.torque
    mov = v != 0
    tm = tau[mov]
    scale = float(np.max(np.abs(tm))) if tm.size else 0.0
    if tm.size and float(np.ptp(tm)) <= 1e-9 * max(scale, 1e-300):
        raise InputError(f"{where}: the torque is {tm[0]:.6g} at every speed: no friction curve to fit (friction "
                         "changes with speed and direction); check --torque-col and the data")
    pos, neg = v > 0, v < 0
    flip = "pass --flip-torque if the torque is recorded with the opposite sign (the velocity's sign is right)"
    if pos.any() and neg.any():
        mp, mn = float(np.median(tau[pos])), float(np.median(tau[neg]))
        if mp <= mn:
            raise InputError(f"{where}: friction opposes the wrong way: the median torque at q'>0 ({mp:.4g}) is not "
                             f"above the one at q'<0 ({mn:.4g}), so the fit would find friction 0; {flip}")
        if not spec.offset:
            for title, m, other in (("q'>0", mp, "q'<0"), ("q'<0", -mn, "q'>0")):
                if m < 0:
                    raise InputError(f"{where}: at {title} the torque has the sign opposite to friction (median "
                                     f"{m:.4g} along the motion) while at {other} it does not: a constant load such "
                                     "as gravity larger than the friction? pass --offset to fit it")
    else:
        m = float(np.median(np.sign(v[mov]) * tm)) if tm.size else 0.0
        if m < 0:
            raise InputError(f"{where}: friction opposes the wrong way: along the motion the median torque is "
                             f"{m:.4g} < 0, so the fit would find friction 0; {flip}")
    names = ", ".join(spec.side_names()).replace("dF", "Fs-Fc")
    simpler = "use --model coulomb-viscous (2 parameters)" if spec.kind != "coulomb-viscous" else "measure more speeds"
    sides = [("q'>0", pos), ("q'<0", neg)] if not symmetric_only else [("|q'|", mov)]
    for title, mask in sides:
        if not mask.any():
            continue
        d = distinct_speeds(v[mask])
        if d.size < k:
            shown = ", ".join(f"{x:.4g}" for x in d)
            raise InputError(f"{where}: {title} has {d.size} distinct speed(s) ({shown} {data.units['velocity']}) for "
                             f"the {k} parameters of a side ({names}): the curve through them is not unique; measure "
                             f"at least {k} different speeds, or {simpler}")


#: Fraction of the Stribeck rise Fs - Fc still present at the slowest measured speed below
#: which Fs is an extrapolation (the rise is not seen in the data): 5 %, i.e. the slowest
#: speed is 3 vs or more for beta = 1.
RISE_SEEN = 0.05
#: Fraction of the rise still present at the fastest measured speed above which the
#: Coulomb level is an extrapolation: exp(-1) = 37 %, i.e. vs beyond the fastest speed.
RISE_LEFT = math.exp(-1.0)


def _plausibility(fit: "StaticFit", symmetric_only: bool) -> list[str]:
    """Why the fitted model, although it exists, is implausible as a friction model of
    the measured axis (empty when it is not): a Stribeck velocity outside the measured
    speed range, decided from the fraction of the rise each end of the range sees.

    * ``vs`` above the fastest speed (``exp(-(vmax/vs)^beta) > exp(-1)``): the decay to
      Coulomb friction is not complete within the data, so ``Fc`` (the sliding friction a
      controller compensates) is an extrapolation;
    * the rise almost gone at the slowest speed (``exp(-(vmin/vs)^beta) < 5 %``): ``Fs``
      (the breakaway torque) is an extrapolation below the data.

    A side whose fit has no rise (``Fs = Fc``) is a Coulomb + viscous curve and is fine.
    """
    if fit.spec.kind != "stribeck":
        return []
    out = []
    v = fit.data.velocity
    unit = fit.units["vs"]
    cols = ("symmetric",) if symmetric_only else ("positive", "negative")
    for col in cols:
        val = fit.columns[col].value
        speeds = {"positive": v[v > 0], "negative": -v[v < 0], "symmetric": np.abs(v[v != 0])}[col]
        rise = val["Fs"] - val["Fc"]
        if speeds.size == 0 or rise <= 1e-6 * max(val["Fs"], 1e-300):
            continue
        vs, beta = val["vs"], val["beta"]
        title = COLUMN_TITLES[col]
        vmin, vmax = float(speeds.min()), float(speeds.max())
        if math.exp(-((vmax / vs) ** beta)) > RISE_LEFT:
            out.append(f"{title}: vs = {vs:.3g} {unit} is beyond the fastest measured speed {vmax:.3g} {unit}: the "
                       "decay to Coulomb friction is not in the data, Fc is extrapolated; measure faster speeds, fix "
                       "--beta or use --model coulomb-viscous")
        elif math.exp(-((vmin / vs) ** beta)) < RISE_SEEN:
            out.append(f"{title}: vs = {vs:.3g} {unit} is far below the slowest measured speed {vmin:.3g} {unit}: "
                       f"less than {100 * RISE_SEEN:g} % of the Stribeck rise is left there, Fs is extrapolated; "
                       "measure slower speeds or use --model coulomb-viscous")
    return out


def fit_static(data: StaticData, model: str = "stribeck", beta: float | None = 1.0, offset: bool = False,
               symmetric_only: bool = False, n_vs_starts: int = 3) -> StaticFit:
    """Fit asymmetric (per direction) and symmetric friction to steady-state points.

    Parameters
    ----------
    data : StaticData
        Steady-state (velocity, torque) points, e.g. from :func:`read_static`. Points at
        zero velocity are dropped (friction is set-valued there).
    model : {"stribeck", "coulomb-viscous"}
        Stribeck + Coulomb + viscous, or Coulomb + viscous.
    beta : float or None
        Stribeck exponent held fixed (default 1, as in Table 1); ``None`` fits it.
    offset : bool
        Fit a constant offset torque shared by both directions.
    symmetric_only : bool
        Data of one direction or a deliberately symmetric fit: the asymmetric model is then
        the symmetric fit in both directions.
    n_vs_starts : int
        Number of starts: the lowest local minima of the cost profile over (vs, beta).

    Returns
    -------
    StaticFit

    Raises
    ------
    InputError
        No moving points, one direction only for an asymmetric fit, or fewer points than
        parameters on a side.
    """
    spec = ModelSpec(kind=model, beta=beta, offset=offset, symmetric=False)
    moving = _check(data, spec, symmetric_only)
    dropped = int((~moving).sum())
    d = data.subset(moving) if dropped else data
    v, tau = d.velocity, d.torque
    sym_spec = ModelSpec(kind=model, beta=beta, offset=offset, symmetric=True)
    sols = {"symmetric": _solve(sym_spec, v, tau, _starts(sym_spec, v, tau, n_vs_starts))}
    sols["asymmetric"] = sols["symmetric"] if symmetric_only else _solve(spec, v, tau, _starts(spec, v, tau, n_vs_starts))

    pos, neg = v > 0, v < 0
    columns = {}
    for col in COLUMNS:
        sol = sols["symmetric" if col == "symmetric" else "asymmetric"]
        mask = {"positive": pos, "negative": neg, "symmetric": pos | neg}[col]
        dof = sol.dof if (col == "symmetric" or sol.spec.offset or sol.spec.symmetric) else \
            _side_dofs(sol.spec, int(pos.sum()), int(neg.sum()))[col]
        value, se, ci = _table(sol.spec, sol, col, dof)
        rmse, r2 = _stats(tau[mask], sol.residuals[mask])
        columns[col] = FitColumn(value, se, ci, int(mask.sum()), rmse, r2, int(dof))
    offs = {}
    for which, sol in sols.items():
        if sol.spec.offset:
            i = sol.spec.size - 1
            var = sol.cov[i, i]
            se = math.sqrt(var) if np.isfinite(var) and var >= 0 else math.inf
            offs[which] = {"value": float(sol.theta[i]), "stderr": se, "ci95": half_width(se, sol.dof)}
        else:
            offs[which] = {"value": 0.0, "stderr": None, "ci95": None}
    fit = StaticFit(d, spec, columns, offs, [], [], sols)
    fit.correlations = _correlations(sols, symmetric_only)
    fit.implausible = _plausibility(fit, symmetric_only)
    fit.warnings = fit.implausible + _warnings(fit, symmetric_only, dropped)
    fit.friction = _friction(fit, sols["asymmetric"], symmetric_only)
    fit.symmetric_friction = sym_spec.friction(sols["symmetric"].theta, {"source": d.source})
    return fit


def _warnings(fit: StaticFit, symmetric_only: bool, dropped: int) -> list[str]:
    w = []
    if dropped:
        w.append(f"{dropped} point(s) at zero velocity ignored (friction is set-valued at rest)")
    v = fit.data.velocity
    for col in COLUMNS:
        if symmetric_only and col != "symmetric":
            continue
        c = fit.columns[col]
        title = COLUMN_TITLES[col]
        if fit.spec.kind == "stribeck":
            speeds = {"positive": v[v > 0], "negative": -v[v < 0], "symmetric": np.abs(v)}[col]
            vs = c.value["vs"]
            below = int(np.sum(speeds < 3 * vs))
            if below < 3:
                w.append(f"{title}: only {below} point(s) below 3 vs = {3 * vs:.3g} {fit.units['vs']}: "
                         "vs, Fs (and beta) are not identifiable from these data; measure lower speeds "
                         "or use --model coulomb-viscous")
            for k in ("Fs", "vs", "beta"):
                h = c.ci95[k]
                if h is not None and (not np.isfinite(h) or h > abs(c.value[k])):
                    w.append(f"{title}: {k} is poorly determined (95 % interval +-{h:.3g} wider than the value "
                             f"{c.value[k]:.3g})")
    for which, sol in fit.solutions.items():
        if which == "asymmetric" and symmetric_only:
            continue
        for n in sol.at_bound:
            side, _, par = n.rpartition(".")
            msg = {"dF": "Fs = Fc: no Stribeck rise found (vs is then meaningless)",
                   "B": "B = 0 (at its bound)", "Fc": "Fc = 0 (at its bound)",
                   "vs": "vs at its bound", "beta": "beta at its bound (0.2 or 5)"}.get(par, f"{par} at its bound")
            w.append(f"{COLUMN_TITLES.get(side, side) if side else 'offset'}: {msg}")
        if sol.status not in CONVERGED:
            w.append(f"{which} fit: the optimizer ended with '{sol.status}'")
        if fit.spec.offset and not sol.spec.symmetric and np.isnan(sol.cov).any():
            w.append("offset and the two Coulomb levels are not separately identifiable in an asymmetric fit "
                     "(only their combination is); use the symmetric column or drop --offset")
    for a, b, r in fit.correlations:
        w.append(f"{a} and {b} are correlated ({r:+.3f}): the data determine mainly their combination")
    return list(dict.fromkeys(w))
