"""The result of the static fit: :class:`StaticFit` (Table 1 layout) and its table and report helpers.

95 % intervals use Student's t with the residual degrees of freedom (:mod:`frictune.stats`,
the interval of every fit in frictune).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from frictune.model.friction import Friction
from frictune.parameters import Parameter, Parameters
from frictune.stats import half_width

from ..models import ModelSpec
from ..readers.steady import StaticData

if TYPE_CHECKING:
    from .solver import _Solution

TABLE_ROWS = ("beta", "Fs", "Fc", "vs", "B")
COLUMNS = ("positive", "negative", "symmetric")
COLUMN_TITLES = {"positive": "q'>0", "negative": "q'<0", "symmetric": "symmetric"}
CORR_LIMIT = 0.98


def _units(data: StaticData) -> dict[str, str]:
    v, f = data.units["velocity"], data.units["torque"]
    return {"Fs": f, "Fc": f, "vs": v, "beta": "-", "B": f"{f} s/{v.split('/')[0]}", "offset": f}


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

    def params(self, column: str = "positive") -> Parameters:
        """One column of the table (``positive``, ``negative`` or ``symmetric``) and the
        fit's offset as :class:`~frictune.parameters.Parameters` (95 % intervals; held:
        ``vary=False``; at a bound: no interval); :meth:`report` prints the three columns
        side by side, the seed's Table 1 layout."""
        if column not in self.columns:
            raise KeyError(f"column {column!r}: use one of {', '.join(self.columns)}")
        c, u = self.columns[column], self.units
        out = []
        for k in TABLE_ROWS:
            fixed = self._fixed(k)
            if fixed == "n/a":
                continue
            v, e, h = c.value[k], c.stderr[k], c.ci95[k]
            out.append(Parameter(k, float(v), 0.0, math.inf, vary=not fixed, unit=u[k],
                                 stderr=None if fixed else (math.nan if e is None else float(e)),
                                 ci95=None if fixed or h is None or not np.isfinite(h) else (v - h, v + h)))
        if self.spec.offset:
            o = self.offset["symmetric" if column == "symmetric" else "asymmetric"]
            h = o["ci95"]
            out.append(Parameter("offset", float(o["value"]), unit=u["offset"],
                                 stderr=None if o["stderr"] is None else float(o["stderr"]),
                                 ci95=None if h is None or not np.isfinite(h) else (o["value"] - h, o["value"] + h)))
        return Parameters(out)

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
        from .plot import plot_fit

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
