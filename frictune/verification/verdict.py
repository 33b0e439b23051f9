"""The pass/fail verdict of a simulated move: one set of rules for tuning and studies.

:class:`Criteria` judges rows of metrics (:func:`frictune.simulation.metrics.step_metrics`
columns, a row per move): :meth:`Criteria.failed` says which rows fail, :meth:`Criteria.
reasons` why, in words. Both come from the same rules (:meth:`Criteria._rules`), so the
verification of a tuned design (:func:`frictune.tune.verify`, whose
:class:`~frictune.tune.Spec` gives its criteria with :meth:`~frictune.tune.Spec.criteria`)
and a Monte Carlo study judge a move alike.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, fields
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd

from ..errors import InputError

__all__ = ["Criteria", "SYMPTOMS", "reason_counts"]

#: Failure symptoms a :class:`Criteria` can count (columns of the result table).
SYMPTOMS = ("not_settled", "stuck", "limit_cycle", "diverged", "growing")


def _rad(x: float) -> str:
    return f"{x:.3g} rad"


@dataclass(frozen=True)
class Criteria:
    """When a move counts as a failure.

    Parameters
    ----------
    symptoms : tuple of str
        Which symptoms fail a move, from :data:`SYMPTOMS`: ``not_settled`` (outside the
        settling band at the end of the horizon), ``stuck`` (at rest with an error),
        ``limit_cycle``, ``diverged`` (see :mod:`frictune.simulation.metrics`) and ``growing``
        (see :func:`frictune.studies.study.growing`). Default: all but ``growing``.
    max_settling_time : float, optional
        Largest acceptable settling time [s].
    max_overshoot : float, optional
        Largest acceptable overshoot [%].
    max_torque : float, optional
        Actuator limit [N m]: a larger ``max |tau|`` fails.
    max_final_error : float, optional
        Largest acceptable ``|final_error|`` [rad] at the end of the horizon (a tuning
        spec's ``final_error``; then leave ``stuck`` out of ``symptoms`` to accept a final
        stick within it).
    band : float, optional
        Settling band as a fraction of ``|step|`` for ``settling_time`` and ``not_settled``
        (default 2 %, :mod:`frictune.simulation.metrics`); used where the metrics are
        computed (a study), the rules read each row's ``band``.
    stuck_tol : float, optional
        Final error [rad] above which a final rest counts as ``stuck`` (default 1e-4
        ``|step|``); a tuning spec's ``final_error``.
    in_position : float, optional
        The window's floor [rad]: a move's window is ``max(band |step|, in_position)``
        (:meth:`window`), and with it ``stuck_tol`` defaults to the window (a tuning
        spec's in-position window, as its verification judges a move).
    max_chatter : float, optional
        Largest torque chatter after settling [sign changes/s] (column ``chatter``).
    max_sensitivity : float, optional
        Largest sensitivity peak of the linearised loop (column ``ms``).

    A non-finite result always fails.
    """

    symptoms: tuple[str, ...] = ("not_settled", "stuck", "limit_cycle", "diverged")
    max_settling_time: float | None = None
    max_overshoot: float | None = None
    max_torque: float | None = None
    max_final_error: float | None = None
    band: float | None = None
    stuck_tol: float | None = None
    in_position: float | None = None
    max_chatter: float | None = None
    max_sensitivity: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "symptoms", tuple(self.symptoms))
        bad = [s for s in self.symptoms if s not in SYMPTOMS]
        if bad:
            raise InputError(f"--fail-on: unknown failure symptom(s) {', '.join(bad)}: use {', '.join(SYMPTOMS)}")

    def window(self, step) -> np.ndarray:
        """Each move's settling band [rad]: ``max(band |step|, in_position)`` (band 2 % by default)."""
        band = 0.02 if self.band is None else self.band
        return np.maximum(band * np.abs(np.asarray(step, float)), self.in_position or 0.0)

    def tolerances(self, step) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(band, stuck_tol)`` to compute a move's metrics with (:func:`~frictune.simulation.
        metrics.step_metrics`; None: its default)."""
        window = None if self.band is None and self.in_position is None else self.window(step)
        stuck = window if self.stuck_tol is None and self.in_position is not None else self.stuck_tol
        return window, stuck

    def _rules(self, d: Mapping[str, np.ndarray], horizon: float | None,
               size: Callable[[float], str]) -> list[tuple[np.ndarray, Callable[[int], str]]]:
        """``(mask, why)`` per rule, in the order a reason is told: which rows break it and,
        for row ``i``, the words. The trajectory's symptoms tell one reason (the first of
        diverged, hunting, not settled, slow); the bounds each add theirs."""
        n = len(d["final_error"])
        col = (lambda k, dtype=float: np.asarray(d[k], dtype) if k in d else np.zeros(n, dtype))
        on = set(self.symptoms)
        ts, err, win, stuck_at_end = col("settling_time"), col("final_error"), col("band"), col("stuck", bool)
        with np.errstate(invalid="ignore"):
            nonfinite = ~np.isfinite(err)
            diverged = col("diverged", bool) & ("diverged" in on)
            told = diverged | nonfinite
            hunting = col("limit_cycle", bool) & ("limit_cycle" in on) & ~told
            told |= hunting
            unsettled = np.isnan(ts) & ("not_settled" in on) & ~told
            stuck = stuck_at_end & ("stuck" in on) & ~told
            told |= unsettled | stuck
            growing = col("growing", bool) & ("growing" in on) & ~told
            told |= growing
            slow = ~(ts <= self.max_settling_time) & ~told if self.max_settling_time is not None else np.zeros(n, bool)
        entry = col("entry_time")
        at_rest = col("at_rest", bool)
        within = f" within {horizon:g} s" if horizon is not None else " by the end"

        def unsettled_why(i):
            if np.isnan(ts[i]) and stuck_at_end[i]:
                return f"stuck {size(abs(err[i]))} from the target, outside its {size(win[i])} window, for good"
            if np.isnan(ts[i]):
                return f"not in its {size(win[i])} window for good{within}"
            return f"stuck {size(abs(err[i]))} from the target for good (in its window, beyond the stuck tolerance)"

        def slow_why(i):
            lim = self.max_settling_time
            if np.isnan(ts[i]):
                return f"never in its {size(win[i])} window for good (spec {lim:g} s)"
            if entry[i] <= lim:
                return (f"reaches its {size(win[i])} window at {entry[i]:.3g} s but leaves it again (stick-slip "
                        f"around the target): in it for good from {ts[i]:.3g} s > {lim:g} s")
            return f"settles in {ts[i]:.3g} s > {lim:g} s"

        rules = [
            (nonfinite & ~diverged, lambda i: "no finite result (the simulation blew up)"),
            (diverged, lambda i: "diverges (unstable loop)"),
            (hunting, lambda i: f"hunting (stick-slip around the target beyond its {size(win[i])} window)"),
            (unsettled | stuck, unsettled_why),
            (growing, lambda i: "the error grows at the end of the horizon"),
            (slow, slow_why),
        ]
        with np.errstate(invalid="ignore"):
            if self.max_final_error is not None:
                rules.append((~(np.abs(err) <= self.max_final_error) & ~diverged & ~nonfinite,
                              lambda i: f"{'stuck' if at_rest[i] else 'final error'} {err[i]:.2e} rad beyond "
                                        f"{self.max_final_error:g}"))
            if self.max_torque is not None:
                tm = col("max_torque")
                rules.append((~(tm <= self.max_torque) & ~nonfinite,
                              lambda i: f"|tau| reaches {tm[i]:.3g} > {self.max_torque:.4g} N m"))
            if self.max_sensitivity is not None:
                ms = col("ms")
                # 0.1 %: the NLP holds Ms at its bound on a coarser frequency grid than the check's
                rules.append((ms > self.max_sensitivity * (1 + 1e-3),
                              lambda i: f"sensitivity peak Ms {ms[i]:.3g} > {self.max_sensitivity:g}"
                                        + (f" at J={float(d['J'][i]):.4g}" if "J" in d else "")))
            if self.max_overshoot is not None:
                ov = col("overshoot")
                rules.append((~(ov <= self.max_overshoot) & ~nonfinite,
                              lambda i: f"overshoot {ov[i]:.3g} % > {self.max_overshoot:g} %"))
            if self.max_chatter is not None:
                ch = col("chatter")
                rules.append((ch > self.max_chatter,  # NaN (never settled) is judged by the rules above
                              lambda i: f"torque chatters after settling: {ch[i]:.3g} sign changes/s > "
                                        f"{self.max_chatter:g}" + (f" (RMS {float(d['torque_rms'][i]):.3g} N m)"
                                                                   if "torque_rms" in d else "")))
        return rules

    @staticmethod
    def _columns(table: "pd.DataFrame | Mapping[str, Any]") -> dict[str, np.ndarray]:
        if isinstance(table, pd.DataFrame):
            return {k: table[k].to_numpy() for k in table.columns}
        return {k: np.atleast_1d(np.asarray(v)) for k, v in table.items()}

    def failed(self, table: "pd.DataFrame | Mapping[str, Any]") -> np.ndarray:
        """Boolean array: which rows of a metrics table fail."""
        d = self._columns(table)
        bad = np.zeros(len(d["final_error"]), bool)
        for mask, _ in self._rules(d, None, _rad):
            bad |= mask
        return bad

    def reasons(self, table: "pd.DataFrame | Mapping[str, Any]", horizon: float | None = None,
                size: Callable[[float], str] = _rad) -> list[list[str]]:
        """Why each row fails, in words (an empty list: it passes).

        Parameters
        ----------
        table : DataFrame or mapping of column to values
            Metrics, one row per move; a mapping of scalars is one row.
        horizon : float, optional
            The simulated time [s], for "not in its window for good within ...".
        size : callable
            How an angle [rad] is written (e.g. in encoder counts for a drive).
        """
        d = self._columns(table)
        rules = self._rules(d, horizon, size)
        return [[why(i) for mask, why in rules if mask[i]] for i in range(len(d["final_error"]))]

    def to_dict(self) -> dict[str, Any]:
        return {**{f.name: getattr(self, f.name) for f in fields(self)}, "symptoms": list(self.symptoms)}


#: the leading words of a reason (:meth:`Criteria.reasons`) that do not read as a noun
_KIND_NAMES = {"settles in": "too slow", "reaches its": "stick-slip into the window", "never in its": "never in position",
               "not in its": "never in position", "|tau| reaches": "over the torque bound",
               "sensitivity peak Ms": "Ms over the spec"}


def reason_counts(reasons) -> str:
    """``"20 hunting, 2 never in position"``: how many failing rows give each kind of
    first reason (its words up to the first number, parenthesis or colon), most common first.

    ``reasons``: one string per row, its reasons joined by "; " (empty: the row passes).
    """
    leads = (re.split(r"[\d(:]", str(r).split(";")[0], maxsplit=1)[0].strip(" ,") for r in reasons if r)
    kinds = Counter(_KIND_NAMES.get(k, k) for k in leads)
    return ", ".join(f"{n} {k}" for k, n in kinds.most_common())

