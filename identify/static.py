"""Static friction identification: ``tau = F_f(v) + offset`` from steady-state points.

The fit is a bounded nonlinear least-squares problem, written in CasADi::

    min_theta  1/2 sum_i (tau_i - F_f(v_i; theta) - offset)^2      lb <= theta <= ub

with the parameters of :class:`~frictune.identify.models.ModelSpec` (``Fs = Fc + dF``,
``dF >= 0``, so ``Fs >= Fc`` holds by construction). The model is an MX graph of
element-wise operations on the data vectors, which enter as *parameters*: the graph and
its exact Hessian and Jacobian (CasADi AD) have the same few nodes for any number of
points, are built once per model and size, cached, and reused for every start and later fit.
Decision variables are scaled by the data (torque scale ``T``, speed scale ``V``), and
the residuals by the RMS residual of the best start, so the objective is O(1).

The solver is a bounded Newton iteration on CasADi's exact Hessian with
Levenberg-Marquardt damping and, when a bound is in the way, a small box QP (DAQP via
CasADi) for the step (:func:`_newton`): for a handful of parameters IPOPT's fixed cost per
call and iteration dominates a fit. The exact Hessian matters: Gauss-Newton ``J^T J`` is
slow on large residuals and stopped at a worse optimum on the real screw-drive data
(measurements: docs/performance.md). If the iteration does not converge,
IPOPT (exact Hessian) solves the same NLP from the same start and the lower optimum is
kept. Bounds: magnitudes >= 0, ``vs`` between 1e-4 and 10 times the largest measured
speed, beta in [0.2, 5].

Starting values come from the data. For fixed vs and beta the model is linear in
(Fc, dF, B) >= 0, so a bounded linear least-squares fit per grid point gives the cost
profile over a log grid of vs (and beta in {0.5, 0.7, 1, 1.5, 2, 3} when it is free). The
problem is multimodal in vs (a flat valley with Fs = Fc and a Stribeck minimum), so the
lowest local minima of that profile are all used as starts and the best optimum is kept.
Without an offset the two directions are independent and the best start is chosen per
direction. Coulomb + viscous starts from a line through the upper half of the speeds.

Uncertainty: Gauss-Newton covariance ``sigma^2 (J^T J)^-1`` at the optimum (J the
residual Jacobian); without an offset each direction has its own ``sigma^2 = SSR/(n-p)``
(the same as two separate fits, like the seed's Table 1), with an offset a pooled one.
95 % intervals use Student's t with the residual degrees of freedom (:mod:`frictune.stats`,
the interval of every fit in frictune).
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from frictune.errors import InputError
from frictune.friction import Friction
from frictune.stats import half_width

from .models import ModelSpec
from .readers import StaticData

__all__ = ["fit_static", "StaticFit", "FitColumn", "residual_model", "TABLE_ROWS"]

TABLE_ROWS = ("beta", "Fs", "Fc", "vs", "B")
COLUMNS = ("positive", "negative", "symmetric")
COLUMN_TITLES = {"positive": "q'>0", "negative": "q'<0", "symmetric": "symmetric"}
CORR_LIMIT = 0.98
_TO_FRAME_WARNED = False  # the deprecated to_frame() warns once per process
IPOPT_OPTIONS = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-10,
                 "ipopt.acceptable_tol": 1e-8, "ipopt.max_iter": 300,
                 # CasADi's raw "NaN detected" lines never reach the user; the status says it
                 "show_eval_warnings": False}
#: solver endings that are a converged optimum (the last: steps below machine precision)
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small")


def _units(data: StaticData) -> dict[str, str]:
    v, f = data.units["velocity"], data.units["torque"]
    return {"Fs": f, "Fc": f, "vs": v, "beta": "-", "B": f"{f} s/{v.split('/')[0]}", "offset": f}


# --------------------------------------------------------------------------- model
def residual_model(spec: ModelSpec, theta, v_pos, v_neg):
    """Model torque at the measured speeds: ``(tau_hat_pos, tau_hat_neg)``.

    ``v_pos > 0`` and ``v_neg < 0`` are the speeds of each side; ``theta`` may be numeric or
    CasADi. Uses :meth:`StribeckSide.curve` (the one Stribeck expression) per side.
    """
    f = spec.friction(theta)
    pos = f.positive.curve(v_pos) + f.positive.B * v_pos + f.offset
    neg = -f.negative.curve(-v_neg) + f.negative.B * v_neg + f.offset
    return pos, neg


@functools.lru_cache(maxsize=32)
def _graph(spec: ModelSpec, n_pos: int, n_neg: int):
    """Scaled residuals ``(x, p, r)``: x scaled parameters, p = [scale, 1/T, v+, tau+, v-, tau-].

    MX with element-wise operations on the data vectors: the graph and its derivatives have
    the same few nodes for any number of points (an SX graph has a node per point and
    operation, and building its exact Hessian dominated a cold fit: docs/performance.md).
    """
    k = spec.size
    x, p = ca.MX.sym("x", k), ca.MX.sym("p", k + 1 + 2 * (n_pos + n_neg))
    scale, inv_t = p[:k], p[k]
    vp, tp, vn, tn = ca.vertsplit(p[k + 1:], [0, n_pos, 2 * n_pos, 2 * n_pos + n_neg, 2 * (n_pos + n_neg)])
    hp, hn = residual_model(spec, ca.vertsplit(scale * x), vp, vn)
    return x, p, ca.vertcat(tp - hp, tn - hn) * inv_t


@functools.lru_cache(maxsize=32)
def _problem(spec: ModelSpec, n_pos: int, n_neg: int):
    """CasADi functions of (x, p), cached by spec and sizes: ``(f, grad, hess)``, ``f``, ``r``, ``dr/dx``."""
    x, p, r = _graph(spec, n_pos, n_neg)
    f = 0.5 * ca.dot(r, r)
    hess, grad = ca.hessian(f, x)
    fgh = ca.Function("static_fgh", [x, p], [f, grad, ca.densify(hess)])
    cost = ca.Function("static_f", [x, p], [f])
    res = ca.Function("res", [x, p], [r])
    # k forward sweeps (cheaper to build than jacobian); dense: a sparse DM converts slower
    jac = ca.Function("res_jac", [x, p], [ca.densify(ca.jtimes(r, x, ca.DM.eye(spec.size)))])
    return fgh, cost, res, jac


@functools.lru_cache(maxsize=32)
def _ipopt(spec: ModelSpec, n_pos: int, n_neg: int):
    """IPOPT on the same NLP: the fallback when the Newton iteration does not converge."""
    x, p, r = _graph(spec, n_pos, n_neg)
    return ca.nlpsol("static_fit", "ipopt", {"x": x, "p": p, "f": 0.5 * ca.dot(r, r)}, IPOPT_OPTIONS)


@functools.lru_cache(maxsize=8)
def _box_qp(k: int):
    """DAQP for ``min g.s + 1/2 s.H s`` on a box, H dense k x k (the Newton step).

    A dual active-set method for small dense QPs; not qrqp, which corrupted the heap after
    failing on near-zero steps (CasADi 3.8.2; docs/performance.md).
    """
    return ca.conic("box_qp", "daqp", {"h": ca.Sparsity.dense(k, k), "a": ca.Sparsity(0, k)}, {"error_on_fail": False})


def _clear_caches() -> None:
    """Forget the built CasADi functions (for cold-start benchmarks)."""
    for cached in (_graph, _problem, _ipopt, _box_qp):
        cached.cache_clear()


def _newton(fgh, cost, x0: np.ndarray, p, lb: np.ndarray, ub: np.ndarray,
            tol: float = 1e-10, max_iter: int = 200) -> tuple[np.ndarray, str]:
    """Bounded Newton iteration with Levenberg-Marquardt damping on the exact Hessian.

    Parameters
    ----------
    fgh, cost : casadi.Function
        ``(x, p) -> (f, grad f, hess f)`` and ``(x, p) -> f``.
    x0, lb, ub : ndarray
        Start and box bounds of x.
    p : casadi.DM
        Parameters (a DM: converting a long numpy vector costs more than an evaluation).
    tol : float
        Converged when the projected gradient is below ``tol * max(1, f)``.
    max_iter : int
        Iterations (accepted or rejected steps) at most.

    Returns
    -------
    x : ndarray
    status : str
        ``"Solve_Succeeded"``, ``"Search_Direction_Becomes_Too_Small"`` (no step lowers f
        measurably any more: an optimum to machine precision), ``"Maximum_Iterations_Exceeded"``
        or ``"Invalid_Number_Detected"`` (IPOPT's names).

    Notes
    -----
    IPOPT's fixed cost per call and per iteration (mostly its sparse linear solver)
    dominated a 1000-point fit (docs/performance.md), and a box is all there is to handle.
    Each step minimizes ``g.s + 1/2 s.(|H| + lam I) s`` on the box (``|H|`` has the
    eigenvalues of H made positive, so negative curvature is followed downhill): the
    damped Newton step when it stays inside, else DAQP. lam follows the gain
    ratio (Nielsen's rule), so near the optimum this is Newton's method with quadratic
    convergence, unlike Gauss-Newton on large residuals.
    """
    def evaluate(x):
        f, g, H = fgh(x, p)
        return float(f), g.full().ravel(), H.full()

    x = np.clip(x0, lb, ub)
    f, g, H = evaluate(x)
    lam, nu = 0.0, 2.0
    for _ in range(max_iter):
        if not (np.all(np.isfinite(g)) and np.all(np.isfinite(H))):
            return x, "Invalid_Number_Detected"
        pg = np.where(((x <= lb) & (g > 0)) | ((x >= ub) & (g < 0)), 0.0, g)  # projected gradient
        if np.max(np.abs(pg)) <= tol * max(1.0, f):
            return x, "Solve_Succeeded"
        w, V = np.linalg.eigh(H)
        w = np.maximum(np.abs(w), 1e-12 * max(np.max(np.abs(w)), 1e-300))
        s = -V @ ((V.T @ g) / (w + lam))
        if np.any(x + s < lb) or np.any(x + s > ub):  # a bound in the way: the box QP
            s = np.array(_box_qp(x.size)(h=(V * (w + lam)) @ V.T, g=g, lbx=lb - x, ubx=ub - x)["x"]).ravel()
            s = np.clip(x + s, lb, ub) - x
        pred = -(g @ s + 0.5 * s @ H @ s)
        f_new = float(cost(x + s, p))
        if pred > 0 and np.isfinite(f_new) and f - f_new > 1e-4 * pred:
            rho = (f - f_new) / pred
            x = x + s
            f, g, H = evaluate(x)
            lam, nu = lam * max(1 / 3, 1 - (2 * rho - 1) ** 3), 2.0
        else:  # rejected; converged when the step or its predicted gain is lost in round-off
            tiny = np.max(np.abs(s)) <= 1e-15 * max(np.max(np.abs(x)), 1.0)
            if np.isfinite(pred) and (pred <= 1e-15 * f or tiny):
                return x, "Search_Direction_Becomes_Too_Small"
            lam = max(lam * nu, 1e-10 * np.max(w))
            nu *= 2
    return x, "Maximum_Iterations_Exceeded"


# --------------------------------------------------------------------------- starts
def _line(s: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """``y = a + b s`` through the upper half of the speeds (b >= 0, a >= 0)."""
    if s.size == 0:
        return 0.0, 0.0
    upper = s >= np.median(s)
    if upper.sum() >= 2 and np.ptp(s[upper]) > 0:
        b, a = np.polyfit(s[upper], y[upper], 1)
    else:
        a, b = float(np.mean(y)), 0.0
    if b < 0:
        a, b = float(np.mean(y[upper])), 0.0
    return max(float(a), 0.0), float(b)


def _nonneg_lsq(G: np.ndarray, b: np.ndarray, yy: float) -> tuple[np.ndarray, np.ndarray]:
    """min ||A c - y||^2, c >= 0, for a batch of small problems given G = A^T A, b = A^T y.

    Enumerates the active sets (fine for the 3 unknowns Fc, dF, B). Returns (c, ssr).
    """
    m, k = b.shape
    best_c, best_r = np.zeros((m, k)), np.full(m, yy)
    for mask in range(1, 2 ** k):
        idx = [i for i in range(k) if mask >> i & 1]
        Gs = G[:, idx][:, :, idx] + 1e-14 * np.eye(len(idx)) * np.trace(G, axis1=1, axis2=2)[:, None, None]
        cs = np.linalg.solve(Gs, b[:, idx][:, :, None])[:, :, 0]
        c = np.zeros((m, k))
        c[:, idx] = cs
        ssr = yy - 2 * np.einsum("mk,mk->m", c, b) + np.einsum("mi,mij,mj->m", c, G, c)
        ok = np.all(cs >= 0, axis=1) & (ssr < best_r)
        best_c[ok], best_r[ok] = c[ok], ssr[ok]
    return best_c, best_r


def _profile(s: np.ndarray, y: np.ndarray, betas: list[float], n_best: int) -> list[dict[str, float]]:
    """Starts for one side from the profile of the cost over (vs, beta).

    For fixed vs and beta the model ``y = Fc + dF exp(-(s/vs)^beta) + B s`` is linear in
    (Fc, dF, B) >= 0, so its best fit is a small bounded linear least-squares problem. The
    profile over a log grid of vs (from a third of the lowest to three times the highest
    speed) is searched for its local minima; the ``n_best`` lowest become starts.
    """
    grid = np.geomspace(np.min(s) / 3, np.max(s) * 3, 48)
    cands = []
    for beta in betas:
        phi = np.exp(-(s[:, None] / grid[None, :]) ** beta)  # n x m
        one = np.ones_like(s)
        G = np.empty((grid.size, 3, 3))
        G[:, 0, 0], G[:, 0, 1], G[:, 0, 2] = s.size, phi.sum(0), s.sum()
        G[:, 1, 1], G[:, 1, 2], G[:, 2, 2] = (phi ** 2).sum(0), (phi * s[:, None]).sum(0), (s ** 2).sum()
        G[:, 1, 0], G[:, 2, 0], G[:, 2, 1] = G[:, 0, 1], G[:, 0, 2], G[:, 1, 2]
        b = np.stack([np.full(grid.size, y @ one), y @ phi, np.full(grid.size, y @ s)], axis=1)
        c, ssr = _nonneg_lsq(G, b, float(y @ y))
        loc = [i for i in range(grid.size) if (i == 0 or ssr[i] <= ssr[i - 1]) and (i == grid.size - 1 or ssr[i] <= ssr[i + 1])]
        for i in loc:
            dF = max(c[i, 1], 1e-3 * max(c[i, 0], 1e-300))  # off the bound, so vs can move
            cands.append((ssr[i], {"Fc": c[i, 0], "dF": dF, "vs": grid[i], "beta": beta, "B": c[i, 2]}))
    cands.sort(key=lambda t: t[0])
    return [d for _, d in cands[:n_best]]


def _starts(spec: ModelSpec, v: np.ndarray, tau: np.ndarray, n_vs: int = 3) -> list[np.ndarray]:
    """Data-derived starting points (see the module docstring); ``n_vs`` starts per beta set."""
    pos, neg = v > 0, v < 0
    off0 = 0.0
    if spec.offset and pos.any() and neg.any():
        ap, _ = _line(v[pos], tau[pos])
        # negative side: tau = -(Fc + B s) + off with s = -v; fit +y = off - tau in the same way
        an, _ = _line(-v[neg], -tau[neg])
        off0 = (ap - an) / 2
    s_all = {"positive": np.abs(v[pos]), "negative": np.abs(v[neg]), "symmetric": np.abs(v[v != 0])}
    y_all = {"positive": tau[pos] - off0, "negative": -(tau[neg] - off0),
             "symmetric": np.sign(v[v != 0]) * (tau[v != 0] - off0)}
    if spec.kind == "coulomb-viscous":
        per_side = {side: [dict(zip(("Fc", "B"), _line(s_all[side], y_all[side])))] for side in spec.sides()}
    else:
        betas = [spec.beta] if spec.beta is not None else [0.5, 0.7, 1.0, 1.5, 2.0, 3.0]
        per_side = {side: _profile(s_all[side], y_all[side], betas, n_vs) for side in spec.sides()}
    out = []
    for k in range(max(len(c) for c in per_side.values())):
        theta = []
        for side in spec.sides():
            d = per_side[side][min(k, len(per_side[side]) - 1)]
            theta += [d[n] for n in spec.side_names()]
        out.append(np.array(theta + ([off0] if spec.offset else [])))
    return out


# --------------------------------------------------------------------------- result
@dataclass
class FitColumn:
    """One column of the Table 1 layout: values, standard errors, 95 % half-widths, stats."""

    value: dict[str, float]
    stderr: dict[str, float | None]
    ci95: dict[str, float | None]
    n: int
    rmse: float
    r2: float
    dof: int


@dataclass
class _Solution:
    spec: ModelSpec
    theta: np.ndarray
    cov: np.ndarray
    dof: int
    cost: float
    residuals: np.ndarray  # in data order
    status: str
    at_bound: list[str]
    n_starts: int
    held: list[str] = field(default_factory=list)  # held at a bound in the covariance


@dataclass
class StaticFit:
    """Result of :func:`fit_static`: the asymmetric and the symmetric fit, Table 1 style.

    Attributes
    ----------
    data : StaticData
        The points that were fitted.
    spec : ModelSpec
        The asymmetric model (the symmetric fit uses the same with ``symmetric=True``).
    columns : dict
        ``"positive"``, ``"negative"``, ``"symmetric"`` -> :class:`FitColumn`.
    offset : dict
        Fitted offset and its standard error and 95 % half-width for the asymmetric and
        symmetric fits (zeros when no offset is fitted).
    correlations : list of (str, str, float)
        Parameter pairs with ``|corr| > 0.98``.
    warnings : list of str
        Identifiability problems (also printed).
    implausible : list of str
        Why the fit, although it exists, is implausible (a Stribeck velocity outside the
        measured speeds); also the first entries of ``warnings``. ``identify static``
        exits with 3 when it is not empty.
    friction : Friction
        The asymmetric model with fit statistics in ``meta`` (what ``--out`` writes).
    symmetric_friction : Friction
        The symmetric fit as a model.
    """

    data: StaticData
    spec: ModelSpec
    columns: dict[str, FitColumn]
    offset: dict[str, dict[str, float | None]]
    correlations: list[tuple[str, str, float]]
    warnings: list[str]
    solutions: dict[str, _Solution] = field(repr=False)
    friction: Friction = field(repr=False, default=None)
    symmetric_friction: Friction = field(repr=False, default=None)
    implausible: list[str] = field(default_factory=list)

    # -- convenience
    @property
    def units(self) -> dict[str, str]:
        return _units(self.data)

    @property
    def cost(self) -> float:
        """Optimal ``1/2 sum r^2`` of the asymmetric fit [torque unit^2]."""
        return self.solutions["asymmetric"].cost

    def predict(self, v, symmetric: bool = False) -> np.ndarray:
        """Model torque (friction + offset) at velocities ``v`` (0 at ``v == 0``)."""
        f = self.symmetric_friction if symmetric else self.friction
        v = np.asarray(v, dtype=float)
        return f.sliding(v) + float(f.offset) * (v != 0)

    def to_dict(self) -> dict[str, Any]:
        """The friction JSON (positive, negative, offset) plus ``symmetric``, ``stderr`` and fit statistics."""
        return self.friction.to_dict()

    def to_pandas(self):
        """The table as a long pandas DataFrame: ``column`` (q'>0, q'<0, symmetric as
        ``positive``, ``negative``, ``symmetric``; ``asymmetric``/``symmetric`` for the
        offset), ``parameter``, ``value``, ``stderr``, ``ci95_low``, ``ci95_high``, ``unit``."""
        import pandas as pd

        rows = []
        for col, c in self.columns.items():
            for k in TABLE_ROWS:
                v, e, h = c.value[k], c.stderr[k], c.ci95[k]
                rows.append({"column": col, "parameter": k, "value": v, "stderr": e,
                             "ci95_low": None if h is None else v - h, "ci95_high": None if h is None else v + h,
                             "unit": self.units[k]})
        if self.spec.offset:
            for which, o in self.offset.items():
                h = o["ci95"]
                rows.append({"column": which, "parameter": "offset", "value": o["value"], "stderr": o["stderr"],
                             "ci95_low": None if h is None else o["value"] - h,
                             "ci95_high": None if h is None else o["value"] + h, "unit": self.units["offset"]})
        return pd.DataFrame(rows)

    def to_frame(self):
        """Deprecated alias of :meth:`to_pandas` (the name every other result uses)."""
        global _TO_FRAME_WARNED
        if not _TO_FRAME_WARNED:
            _TO_FRAME_WARNED = True
            warnings.warn("StaticFit.to_frame() is deprecated: use to_pandas()", DeprecationWarning, stacklevel=2)
        return self.to_pandas()

    def __repr__(self) -> str:
        u, p, n = self.units["Fs"], self.columns["positive"], self.columns["negative"]

        def side(c):
            return f"Fs={c.value['Fs']:.4g} Fc={c.value['Fc']:.4g} B={c.value['B']:.3g}"

        return (f"StaticFit({self.spec.kind}, {self.data.n} points, q'>0 {side(p)}, q'<0 {side(n)}, RMSE "
                f"{p.rmse:.2g}/{n.rmse:.2g} {u}, {len(self.warnings)} warning(s))")

    def __str__(self) -> str:
        return self.report()

    def report(self) -> str:
        """The Table 1 layout: values +- 95 % half-widths per column, RMSE, R^2, warnings."""
        u = self.units
        width = 24
        head = f"{'':14}" + "".join(f"{COLUMN_TITLES[c]:>{width}}" for c in COLUMNS)
        lines = [f"Static friction fit ({self.spec.kind}{', offset' if self.spec.offset else ''}) of "
                 f"{self.data.n} points from {self.data.source}",
                 "values +- 95 % interval half-width (Student t, residual degrees of freedom)", head]
        rows = list(TABLE_ROWS) + (["offset"] if self.spec.offset else [])
        for k in rows:
            label = f"{k} [{u[k]}]"
            cells = []
            for c in COLUMNS:
                if k == "offset":
                    o = self.offset["symmetric" if c == "symmetric" else "asymmetric"]
                    cells.append(_cell(o["value"], o["ci95"], fixed=False))
                else:
                    col = self.columns[c]
                    sol = self.solutions["symmetric" if c == "symmetric" else "asymmetric"]
                    prefix = "symmetric" if sol.spec.symmetric else c
                    if k in ("vs", "beta") and f"{prefix}.dF" in sol.held and not self._fixed(k):
                        cells.append("- (Fs = Fc)")
                        continue
                    cells.append(_cell(col.value[k], col.ci95[k], fixed=self._fixed(k)))
            lines.append(f"{label:14}" + "".join(f"{s:>{width}}" for s in cells))
        lines.append(f"{'RMSE [' + u['Fs'] + ']':14}" + "".join(f"{self.columns[c].rmse:>{width}.4g}" for c in COLUMNS))
        lines.append(f"{'R^2':14}" + "".join(f"{self.columns[c].r2:>{width}.5f}" for c in COLUMNS))
        lines.append(f"{'n points':14}" + "".join(f"{self.columns[c].n:>{width}d}" for c in COLUMNS))
        if self.data.scatter is not None and np.any(np.asarray(self.data.scatter) > 0):
            sc = np.asarray(self.data.scatter, dtype=float)
            lines.append(f"within-run torque scatter (std): median {np.median(sc):.4g}, max {np.max(sc):.4g} {u['Fs']}"
                         f" (RMSE of the fitted points: q'>0 {self.columns['positive'].rmse:.4g},"
                         f" q'<0 {self.columns['negative'].rmse:.4g})")
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)

    def _fixed(self, k: str) -> bool | str:
        if self.spec.kind == "coulomb-viscous" and k in ("vs", "beta"):
            return "n/a"
        return k == "beta" and self.spec.beta is not None

    def plot(self, path=None):
        """Fig. 6 of the seed: measured points, fitted curves of both sides, residuals.

        Left: torque over velocity (asymmetric fit solid, symmetric dashed); right: the
        friction magnitude of each side over ``|v|`` on a log axis, where a Stribeck dip
        shows. Bottom: residuals of the asymmetric fit. Error bars: within-run scatter.

        Parameters
        ----------
        path : str or Path, optional
            Save the figure there (format from the suffix).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .static_plot import plot_fit

        return plot_fit(self, path)


def _cell(value: float, half: float | None, fixed: bool | str) -> str:
    if fixed == "n/a":
        return "-"
    if fixed:
        return f"{value:.4g} (fixed)"
    if half is None:
        return f"{value:.4g} (at bound)"
    if not np.isfinite(half):
        return f"{value:.4g} +- ?"
    return f"{value:.4g} +- {half:.2g}"


# --------------------------------------------------------------------------- fitting
def _solve(spec: ModelSpec, v: np.ndarray, tau: np.ndarray, starts: list[np.ndarray]) -> _Solution:
    pos, neg = v > 0, v < 0
    vp, tp, vn, tn = v[pos], tau[pos], v[neg], tau[neg]
    n_pos, n_neg = int(pos.sum()), int(neg.sum())
    fgh, cost, res, jac_fn = _problem(spec, n_pos, n_neg)
    tscale = max(float(np.max(np.abs(tau))), 1e-300)
    vscale = float(np.max(np.abs(v)))
    unit = {"Fc": tscale, "dF": tscale, "vs": vscale, "beta": 1.0, "B": tscale / vscale, "offset": tscale}
    names = spec.names()
    scale = np.array([unit[n.split(".")[-1]] for n in names])
    lb, ub = spec.lower_bounds(), spec.upper_bounds()
    cap = {"Fc": 100 * tscale, "dF": 100 * tscale, "vs": 10 * vscale, "beta": 5.0, "B": 100 * tscale / vscale, "offset": 100 * tscale}
    ub = np.minimum(ub, [cap[n.split(".")[-1]] for n in names])
    lb = np.maximum(lb, [-cap["offset"] if n == "offset" else lb[i] for i, n in enumerate(names)])
    lb = np.where([n.endswith(".vs") for n in names], np.maximum(lb, 1e-4 * vscale), lb)
    # residual scale: the RMS residual of the best start, so that the objective is O(1) (and
    # IPOPT's barrier, mu_init 0.1, in the fallback does not drag a good start off its valley)
    rms0 = min(_rms(spec, th, vp, tp, vn, tn) for th in starts)
    rscale = min(max(rms0, 1e-9 * tscale), tscale)
    p = ca.DM(np.concatenate([scale, [1.0 / rscale], vp, tp, vn, tn]))
    side_idx = {s: [i for i, n in enumerate(names) if n.startswith(s + ".")] for s in ("positive", "negative")}
    xl, xu = lb / scale, ub / scale

    def minimize(x0):
        x, status = _newton(fgh, cost, x0, p, xl, xu)
        if status not in CONVERGED:  # IPOPT as the safety net; keep the lower of the two
            solver = _ipopt(spec, n_pos, n_neg)
            xi = np.clip(np.array(solver(x0=x0, p=p, lbx=xl, ubx=xu)["x"]).ravel(), xl, xu)
            if float(cost(xi, p)) <= float(cost(x, p)):
                x, status = xi, solver.stats()["return_status"]
        return x, res(x, p).full().ravel() * rscale, status

    sols = [minimize(np.clip(th0 / scale, xl, xu)) for th0 in starts]

    def side_cost(r, which):
        return float(np.sum(r[:n_pos] ** 2)) if which == "positive" else float(np.sum(r[n_pos:] ** 2))

    best = min(sols, key=lambda s: float(np.sum(s[1] ** 2)))
    if not spec.symmetric and len(sols) > 1:
        x = best[0].copy()
        for side in ("positive", "negative"):
            bs = min(sols, key=lambda s: side_cost(s[1], side))
            x[side_idx[side]] = bs[0][side_idx[side]]
        if spec.offset:  # sides coupled by the offset: polish the combination
            x, r, status = minimize(x)
        else:
            r, status = res(x, p).full().ravel() * rscale, best[2]
        if np.sum(r ** 2) <= np.sum(best[1] ** 2):
            best = (x, r, status)
    x, r, status = best
    jac = jac_fn(x, p).full() * rscale / scale  # d r_phys / d theta_phys
    theta = x * scale
    resid = np.empty_like(tau)
    resid[pos], resid[neg] = r[:n_pos], r[n_pos:]
    at_bound = [n for i, n in enumerate(names)
                if (n.endswith(".vs") and theta[i] <= lb[i] * (1 + 1e-6))
                or (not n.endswith(".vs") and np.isfinite(lb[i]) and theta[i] - lb[i] <= 1e-6 * scale[i])
                or theta[i] >= ub[i] * (1 - 1e-6)]
    # parameters on an active bound are held there for the covariance (as in lmfit); with
    # Fs = Fc the Stribeck velocity and exponent of that side have no meaning either
    held = set(at_bound)
    for n in at_bound:
        if n.endswith(".dF"):
            held |= {n[:-2] + "vs", n[:-2] + "beta"}
    free = [i for i, n in enumerate(names) if n not in held]
    cov = np.zeros((len(names), len(names)))
    sub, dof = _covariance(spec, jac[:, free], r, n_pos, [names[i] for i in free])
    cov[np.ix_(free, free)] = sub
    inactive = [n for n in names if n in held]
    return _Solution(spec, theta, cov, dof, 0.5 * float(r @ r), resid, status, at_bound, len(starts), inactive)


def _rms(spec: ModelSpec, theta, vp, tp, vn, tn) -> float:
    hp, hn = residual_model(spec, theta, vp, vn)
    r = np.concatenate([tp - hp, tn - hn])
    return float(np.sqrt(np.mean(r ** 2)))


def _covariance(spec: ModelSpec, jac: np.ndarray, r: np.ndarray, npos: int, names: list[str]):
    """Gauss-Newton covariance; per-side sigma^2 when the sides are independent."""
    n, k = jac.shape
    colnorm = np.linalg.norm(jac, axis=0)
    colnorm[colnorm == 0] = 1.0
    jn = jac / colnorm
    u, sv, vt = np.linalg.svd(jn, full_matrices=False)
    keep = sv > 1e-10 * max(sv.max(initial=0.0), 1e-300)
    inv = (vt[keep].T / sv[keep] ** 2) @ vt[keep]
    if (~keep).any():  # directions without information: infinite variance along them
        null = vt[~keep]
        bad = np.any(np.abs(null) > 1e-3, axis=0)
        inv[bad, :] = np.nan
        inv[:, bad] = np.nan
    base = inv / np.outer(colnorm, colnorm)  # (J^T J)^-1
    if not spec.symmetric and not spec.offset:
        w = np.empty(n)
        dofs = []
        for side, rows in (("positive", slice(0, npos)), ("negative", slice(npos, n))):
            m = r[rows].size
            p_side = sum(1 for nm in names if nm.startswith(side + "."))
            d = m - p_side
            dofs.append(d)
            w[rows] = float(r[rows] @ r[rows]) / d if d > 0 else np.nan
        jw = jac * w[:, None]
        with np.errstate(invalid="ignore"):
            middle = jac.T @ jw
            cov = base @ middle @ base
        # NaN propagation through matrix products: rebuild the NaN pattern of base
        cov[np.isnan(base).any(axis=1), :] = np.nan
        cov[:, np.isnan(base).any(axis=0)] = np.nan
        return cov, min(dofs)
    dof = n - k
    sigma2 = float(r @ r) / dof if dof > 0 else np.nan
    return sigma2 * base, dof


def _side_dofs(spec: ModelSpec, npos: int, nneg: int) -> dict[str, int]:
    k = len(spec.side_names())
    return {"positive": npos - k, "negative": nneg - k}


def _table(spec: ModelSpec, sol: _Solution, side: str, dof: int) -> tuple[dict, dict, dict]:
    """Table values, standard errors and 95 % half-widths (Student t, ``dof``) of one side."""
    names = sol.spec.names()
    prefix = "symmetric" if sol.spec.symmetric else side
    idx = {n.split(".")[-1]: i for i, n in enumerate(names) if n.startswith(prefix + ".")}
    f = sol.spec.friction(sol.theta)
    s = f.positive if side in ("positive", "symmetric") else f.negative
    value = {k: float(getattr(s, k)) for k in TABLE_ROWS}
    rows = {"Fs": {"Fc": 1.0, "dF": 1.0}, "Fc": {"Fc": 1.0}, "vs": {"vs": 1.0}, "beta": {"beta": 1.0}, "B": {"B": 1.0}}
    if sol.spec.kind == "coulomb-viscous":
        rows["Fs"] = {"Fc": 1.0}
    stderr, ci = {}, {}
    for k, comb in rows.items():
        if not all(c in idx for c in comb) or all(f"{prefix}.{c}" in sol.held for c in comb):
            stderr[k] = ci[k] = None
            continue
        a = np.zeros(len(names))
        for c, w in comb.items():
            a[idx[c]] = w
        var = float(a @ sol.cov @ a)
        se = math.sqrt(var) if np.isfinite(var) and var >= 0 else math.inf
        stderr[k], ci[k] = se, half_width(se, dof)
    return value, stderr, ci


def _stats(tau: np.ndarray, r: np.ndarray) -> tuple[float, float]:
    ssr = float(r @ r)
    sst = float(np.sum((tau - tau.mean()) ** 2)) if tau.size else 0.0
    return math.sqrt(ssr / max(tau.size, 1)), (1 - ssr / sst) if sst > 0 else float("nan")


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


def _correlations(sols: dict[str, _Solution], symmetric_only: bool) -> list[tuple[str, str, float]]:
    out = []
    for which, sol in sols.items():
        if which == "asymmetric" and symmetric_only:
            continue
        with np.errstate(invalid="ignore"):
            sd = np.sqrt(np.diag(sol.cov))
        names = sol.spec.names()
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = sol.cov / np.outer(sd, sd)
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                if np.isfinite(corr[i, j]) and abs(corr[i, j]) > CORR_LIMIT:
                    out.append((_pretty(names[i]), _pretty(names[j]), float(corr[i, j])))
    return out


def _pretty(name: str) -> str:
    return name.replace(".dF", ".(Fs-Fc)")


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


def _friction(fit: StaticFit, sol: _Solution, symmetric_only: bool) -> Friction:
    u = fit.units

    def col(c):
        fc = fit.columns[c]
        return {"stderr": {k: fc.stderr[k] for k in TABLE_ROWS}, "ci95": {k: fc.ci95[k] for k in TABLE_ROWS},
                "n": fc.n, "rmse": fc.rmse, "r2": fc.r2, "dof": fc.dof}

    sym = fit.columns["symmetric"]
    meta = {
        "symmetric": {**{k: sym.value[k] for k in TABLE_ROWS}, "offset": fit.offset["symmetric"]["value"]},
        "stderr": {c: {k: fit.columns[c].stderr[k] for k in TABLE_ROWS} for c in COLUMNS}
        | {"offset": fit.offset["asymmetric"]["stderr"], "symmetric.offset": fit.offset["symmetric"]["stderr"]},
        "ci95": {c: {k: fit.columns[c].ci95[k] for k in TABLE_ROWS} for c in COLUMNS}
        | {"offset": fit.offset["asymmetric"]["ci95"], "symmetric.offset": fit.offset["symmetric"]["ci95"]},
        "fit": {
            "method": "static least squares, CasADi exact-Hessian bounded Newton (IPOPT fallback), "
                      "Gauss-Newton covariance",
            "model": fit.spec.kind, "beta": "free" if fit.spec.beta is None else fit.spec.beta,
            "offset": fit.spec.offset, "symmetric_only": symmetric_only,
            "columns": {c: {k: v for k, v in col(c).items() if k not in ("stderr", "ci95")} for c in COLUMNS},
            "cost": sol.cost, "cost_symmetric": fit.solutions["symmetric"].cost,
            "starts": sol.n_starts, "status": sol.status,
            "correlations": [list(c) for c in fit.correlations],
        },
        "warnings": fit.warnings,
        "units": u,
        "source": fit.data.source,
    }
    return sol.spec.friction(sol.theta, meta)

