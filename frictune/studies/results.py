"""The results of a study: the table, failure rates with their confidence intervals,
metric statistics, plots (:class:`StudyResult`, :class:`FailureRate`, :func:`summary_dict`).
A result holds the study that made it without importing its class (it uses its ``str``,
``scheme`` and ``to_dict()``), so this module sits below :mod:`.study`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from ..errors import InputError
from ..outputs import to_jsonable
from ..plotting import finish, stacked
from ..simulation.metrics import METRIC_NAMES
from .store import _read_csv


@dataclass(frozen=True)
class FailureRate:
    """A failure-rate estimate with its confidence interval.

    Attributes
    ----------
    failures, n : int
        Failed cases and cases.
    rate : float
        ``failures / n``.
    low, high : float
        Confidence interval of the rate.
    confidence : float
        Its level (e.g. 0.95).
    method : str
        ``"wilson"`` or ``"exact"`` (Clopper-Pearson).
    """

    failures: int
    n: int
    rate: float
    low: float
    high: float
    confidence: float
    method: str

    @classmethod
    def estimate(cls, failures: int, n: int, confidence: float = 0.95, method: str = "wilson") -> "FailureRate":
        """From counts, with :meth:`scipy.stats.binomtest(...).proportion_ci`."""
        from scipy.stats import binomtest

        if method not in ("wilson", "exact"):
            raise InputError(f"confidence interval method '{method}': use wilson or exact")
        if n < 1:
            raise InputError("failure rate of an empty set of cases")
        ci = binomtest(int(failures), int(n)).proportion_ci(confidence_level=confidence, method=method)
        return cls(int(failures), int(n), failures / n, float(ci.low), float(ci.high), confidence, method)

    def __str__(self) -> str:
        name = "Wilson" if self.method == "wilson" else "Clopper-Pearson"
        return (f"{100 * self.rate:.3g} % ({self.failures} of {self.n}; {100 * self.confidence:.3g} % {name} CI "
                f"{100 * self.low:.3g}-{100 * self.high:.3g} %)")


_UNITS = {"settling_time": "s", "overshoot": "%", "final_error": "rad", "max_torque": "N m", "ise": "rad^2 s",
          "itae": "rad s^2"}
_SUMMARY = (("settling_time", "settling time [s]"), ("overshoot", "overshoot [%]"),
            ("abs_final_error", "|final error| [rad]"), ("max_torque", "max |tau| [N m]"), ("ise", "ISE [rad^2 s]"))


@dataclass
class StudyResult:
    """The result table of a study (one row per case: parameters, metrics, ``failed``).

    Attributes
    ----------
    table : DataFrame
        Sorted by ``case``.
    study : Study or None
        The :class:`~frictune.studies.study.Study` that made the table (None when read
        from a file alone).
    info : dict
        Backend, elapsed time, chunks run and resumed, output file.
    """

    table: pd.DataFrame
    study: Any = None
    info: dict = field(default_factory=dict)

    @classmethod
    def from_csv(cls, path: "str | Path") -> "StudyResult":
        """Read a results CSV written by a study."""
        p = Path(path)
        if not p.is_file():
            raise InputError(f"{p}: results file not found")
        return cls(_read_csv(p), None, {"out": str(p)})

    def __len__(self) -> int:
        return len(self.table)

    def to_pandas(self) -> pd.DataFrame:
        """The result table (a copy)."""
        return self.table.copy()

    def to_dict(self, confidence: float = 0.95, method: str = "wilson") -> dict[str, Any]:
        """The JSON summary ``study --summary`` writes (:func:`summary_dict`): the study, the
        failure rate with its interval, the counts, the metric statistics, the run."""
        return summary_dict(self, confidence, method)

    def failure_rate(self, confidence: float = 0.95, method: str = "wilson", where=None) -> FailureRate:
        """Failure rate with a Wilson (default) or Clopper-Pearson (``"exact"``) interval.

        ``where`` (a boolean mask or a query string) restricts the cases.
        """
        df = self._select(where)
        return FailureRate.estimate(int(df["failed"].sum()), len(df), confidence, method)

    def _select(self, where) -> pd.DataFrame:
        if where is None:
            return self.table
        return self.table.query(where) if isinstance(where, str) else self.table[np.asarray(where, bool)]

    def summary(self, where=None) -> pd.DataFrame:
        """Statistics of the main metrics over all cases (NaN settling times excluded)."""
        df = self._select(where).assign(abs_final_error=lambda d: d["final_error"].abs())
        rows = {}
        for key, label in _SUMMARY:
            x = df[key].to_numpy(float)
            x = x[np.isfinite(x)]
            stats = (x.size, *(np.percentile(x, [50, 95]) if x.size else (np.nan, np.nan)),
                     x.mean() if x.size else np.nan, x.max() if x.size else np.nan)
            rows[label] = dict(zip(("cases", "median", "p95", "mean", "max"), stats))
        return pd.DataFrame(rows).T.astype({"cases": int})

    def counts(self, where=None) -> pd.Series:
        """How many cases fail, and by which symptom."""
        df = self._select(where)
        return pd.Series({"cases": len(df), "failed": int(df["failed"].sum()),
                          "not settled": int(df["settling_time"].isna().sum()),
                          "stuck": int(df["stuck"].sum()), "limit cycle": int(df["limit_cycle"].sum())})

    def by(self, column: str = "J", bins: int | Sequence[float] = 10, confidence: float = 0.95) -> pd.DataFrame:
        """Failure rate (with CI) and median metrics per bin of ``column`` (or per value when few)."""
        df = self.table
        if column not in df:
            raise InputError(f"no column '{column}' in the results (have {', '.join(df.columns)})")
        values = np.unique(df[column])
        if isinstance(bins, int) and values.size <= bins:
            key = df[column]
        else:
            key = pd.cut(df[column], bins, include_lowest=True)
        rows = []
        for k, g in df.groupby(key, observed=True):
            fr = FailureRate.estimate(int(g["failed"].sum()), len(g), confidence)
            mid = k.mid if isinstance(k, pd.Interval) else k
            rows.append({column: mid, "cases": len(g), "failure_rate": fr.rate, "low": fr.low, "high": fr.high,
                         "median_settling_time": g["settling_time"].median(),
                         "median_abs_final_error": g["final_error"].abs().median()})
        return pd.DataFrame(rows)

    def __str__(self) -> str:
        return self.report()

    def report(self) -> str:
        """The study, the failure rate with its interval, the symptoms, the metric
        statistics (:meth:`summary`) and how it ran."""
        head = str(self.study) if self.study is not None else f"{len(self)} cases from {self.info.get('out')}"
        c = self.counts()
        lines = [head, f"failure rate: {self.failure_rate()}",
                 f"  not settled {c['not settled']}, stuck {c['stuck']}, limit cycle {c['limit cycle']}",
                 self.summary().to_string(float_format=lambda x: f"{x:.4g}")]
        if "elapsed" in self.info:
            lines.append(f"{self.info['chunks_run']} chunks run in {self.info['elapsed']:.3g} s on "
                         f"{self.info['backend']}, {self.info['chunks_resumed']} resumed from disk")
        return "\n".join(lines)

    def __repr__(self) -> str:
        if not len(self):
            return "StudyResult(no cases)"
        what = f"{self.study.scheme.name}, " if self.study is not None else ""
        st = self.table["settling_time"]
        settle = f", median settling {st.median():.3g} s" if st.notna().any() else ""
        return f"StudyResult({what}{len(self)} cases, failure rate {self.failure_rate()}{settle})"

    # ------------------------------------------------------------------ plots
    def plot(self, metric: str = "settling_time", x: str = "J", path=None, bins: int = 12, title: str | None = None):
        """Metric vs inertia (failed cases marked) above the failure rate per bin with its CI."""
        if metric not in self.table:
            raise InputError(f"no metric '{metric}' (use one of {', '.join(METRIC_NAMES)})")
        df = self.table
        fig, ax = stacked(2, path)
        ok, bad = df[~df["failed"]], df[df["failed"]]
        y = (lambda d: d[metric].abs()) if metric == "final_error" else (lambda d: d[metric])
        ax[0].plot(ok[x], y(ok), ".", ms=3, alpha=0.6, label=f"passed ({len(ok)})")
        ax[0].plot(bad[x], y(bad), "x", ms=3, color="C3", alpha=0.6, label=f"failed ({len(bad)})")
        if metric in ("final_error", "ise", "itae"):
            ax[0].set_yscale("log")
        label = "|final error|" if metric == "final_error" else metric.replace("_", " ")
        ax[0].set_ylabel(f"{label} [{_UNITS[metric]}]" if metric in _UNITS else label)
        ax[0].legend(fontsize=8)
        b = self.by(x, bins)
        ax[1].errorbar(b[x], b["failure_rate"], yerr=[b["failure_rate"] - b["low"], b["high"] - b["failure_rate"]],
                       fmt="o-", capsize=3)
        ax[1].set_ylim(-0.03, 1.03)
        ax[1].set_ylabel("failure rate (95 % CI)")
        ax[1].set_xlabel(f"{x} [kg m^2/rad]" if x == "J" else x)
        fig.suptitle(title or (str(self.study.scheme) if self.study is not None else metric))
        return finish(fig, path)

    def plot_map(self, x: str, y: str, path=None, title: str | None = None, log: bool = True):
        """Stability map: failure rate over a grid of two gains (or any two grid columns)."""
        for c in (x, y):
            if c not in self.table:
                raise InputError(f"no column '{c}' in the results")
        rate = self.table.pivot_table(index=y, columns=x, values="failed", aggfunc="mean")
        fig, ax = stacked(1, path)
        fig.set_size_inches(7, 4.5)
        xs, ys = rate.columns.to_numpy(float), rate.index.to_numpy(float)
        m = ax.pcolormesh(xs, ys, rate.to_numpy(float), shading="nearest", cmap="RdYlGn_r", vmin=0, vmax=1)
        fig.colorbar(m, ax=ax, label="failure rate")
        if log:
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        n = int(self.table.groupby([x, y]).size().min())
        ax.set_title(title or f"failure rate over {x} and {y} ({n}+ cases per cell)")
        return finish(fig, path)


def summary_dict(result: StudyResult, confidence: float = 0.95, method: str = "wilson") -> dict[str, Any]:
    """JSON-ready summary: study, failure rate with CI, counts, metric statistics."""
    fr = result.failure_rate(confidence, method)
    return to_jsonable({
        "study": result.study.to_dict() if result.study is not None else None,
        "failure_rate": {"rate": fr.rate, "low": fr.low, "high": fr.high, "confidence": fr.confidence,
                         "method": fr.method, "failures": fr.failures, "cases": fr.n},
        "counts": result.counts().to_dict(), "metrics": result.summary().to_dict(orient="index"),
        "run": result.info,
    })
