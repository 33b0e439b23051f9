"""Result objects of the simulators: trajectories, metrics, ``.to_pandas()``, ``.plot()``.

Every result object of frictune follows one pattern (lmfit's ``ModelResult``,
python-control's response objects): ``repr()`` is one line with the key numbers,
``str()`` and ``report()`` the readable multi-line report, ``to_pandas()`` the table and
``plot(path=None)`` the figure (saved to ``path`` when given). A tuning result is the one
whose full report is long: ``str(TuneResult)`` is its summary (one screen) and
``report()`` adds every verification table.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ..model.sampling import angle_text
from ..plotting import finish, stacked
from .metrics import METRIC_NAMES, Metrics, metrics_of, step_metrics

__all__ = ["SimulationResult", "BatchResult"]


@dataclass
class SimulationResult:
    """One closed-loop step response.

    Attributes
    ----------
    t : ndarray (T,)
        Time [s].
    q, v, tau : ndarray (T,)
        Position [rad], velocity [rad/s], applied torque [N m].
    ctrl : ndarray (T, n_ctrl)
        Controller/observer states (Indri: xi; Mallon: z).
    qr, q0 : float
        Target and initial position [rad].
    events : list of (float, str)
        Mode changes found by the event-driven simulator (empty for the batch one).
    info : dict
        Scheme, gains, inertia and simulator settings.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    ctrl: np.ndarray
    qr: float
    q0: float
    events: list = field(default_factory=list)
    info: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def stopped(self) -> str | None:
        """Why the simulation stopped before its horizon (a finding: an accumulation of
        events it could not resolve), or None; the trajectory then ends at the stop."""
        return self.info.get("stopped")

    def rest_from(self) -> float | None:
        """The time [s] from which the axis is at rest (``v = 0``, ``q`` fixed) to the end
        of the run; None when it still moves at the end."""
        moving = (self.v != 0.0) | (self.q != self.q[-1])
        if moving[-1]:
            return None
        idx = np.flatnonzero(moving)
        return float(self.t[0] if idx.size == 0 else self.t[idx[-1] + 1])

    def finding(self, window: float | None = None, unit: float = 0.0) -> str:
        """What the run ends in, in one line: in position for good, stuck outside the
        window, hunting, still moving, diverged, or stopped (and a dense switching sequence
        it resolved). ``window``: the in-position window [rad] (default 2 % of the move);
        ``unit``: an encoder count [rad], to say errors in counts too."""
        if self.stopped:
            return f"stopped before the horizon: {self.stopped}"
        move = abs(self.qr - self.q0)
        w = 0.02 * move if window is None else float(window)
        m = self.metrics(band=w, stuck_tol=w)

        def size(x):
            return angle_text(x, unit)

        dense = [t for t, k in self.events if k == "dense switching"]
        note = f"; a dense switching sequence at t={dense[0]:.6g} s was resolved as sticking" if dense else ""
        if m.diverged:
            return "diverges (unstable loop)" + note
        rest = self.rest_from()
        if m.limit_cycle:
            return f"hunting: stick-slip around the target beyond its {size(w)} window to the end" + note
        if rest is not None and not m.at_rest:  # a pause too short to call rest: it still slips now and then
            rest = None
        if m.settling_time is not None and rest is not None:
            return (f"in position for good from {m.settling_time:.4g} s (window {size(w)}), at rest from {rest:.4g} s, "
                    f"final error {size(abs(m.final_error))}" + note)
        if rest is not None:
            return (f"stuck {size(abs(m.final_error))} from the target, outside its {size(w)} window, at rest from "
                    f"{rest:.4g} s to the end of the run" + note)
        if m.settling_time is not None:
            chat = (f" (the torque reverses {m.chatter:.3g} times a second)"
                    if np.isfinite(m.chatter) and m.chatter > 0 else "")
            return (f"in its {size(w)} window from {m.settling_time:.4g} s, still moving at the end of the run"
                    + chat + note)
        return (f"not in its {size(w)} window at the end of the run ({size(abs(m.final_error))} off), still moving"
                + note)

    def compact(self) -> "SimulationResult":
        """This result up to the start of its final rest and its last point (what a long
        verification keeps: the position is constant after, the torque constant or, for an
        integrating observer, a ramp inside the friction band)."""
        r = self.rest_from()
        if r is None:
            return self
        k = int(np.searchsorted(self.t, r, side="right"))
        keep = np.unique(np.r_[np.arange(min(k + 1, self.t.size)), self.t.size - 1])
        if keep.size == self.t.size:
            return self
        extra = {name: np.asarray(val)[keep] for name, val in self.extra.items()}
        return SimulationResult(self.t[keep], self.q[keep], self.v[keep], self.tau[keep], self.ctrl[keep], self.qr,
                                self.q0, self.events, self.info, extra)

    def metrics(self, band: float | None = None, stuck_tol: float | None = None) -> Metrics:
        """Step-response metrics (:mod:`frictune.simulation.metrics` has the definitions)."""
        arr = step_metrics(self.t, self.q, self.v, self.tau, self.qr, self.q0, band, stuck_tol)
        return metrics_of(arr)

    def to_pandas(self) -> pd.DataFrame:
        """Trajectory table indexed by time: q, v, tau, error and controller states."""
        df = pd.DataFrame({"t": self.t, "q": self.q, "v": self.v, "tau": self.tau, "e": self.q - self.qr})
        for i in range(self.ctrl.shape[1]):
            df[f"c{i}"] = self.ctrl[:, i]
        for k, val in self.extra.items():
            df[k] = val
        return df.set_index("t")

    def plot(self, path=None, title: str | None = None):
        """Position, velocity and torque against time; saved to ``path`` when given."""
        fig, ax = stacked(3, path)
        ax[0].plot(self.t, self.q, label="q")
        ax[0].axhline(self.qr, color="k", lw=0.8, ls="--", label="q_r")
        ax[0].set_ylabel("q [rad]")
        ax[0].legend(loc="best")
        ax[1].plot(self.t, self.v, label="v")
        if "vhat" in self.extra:
            ax[1].plot(self.t, self.extra["vhat"], lw=0.8, label="v_hat")
            ax[1].legend(loc="best")
        ax[1].set_ylabel("v [rad/s]")
        ax[2].plot(self.t, self.tau)
        ax[2].set_ylabel("tau [N m]")
        ax[2].set_xlabel("t [s]")
        fig.suptitle(title or self.info.get("label", ""))
        return finish(fig, path)

    def to_dict(self, trajectory: bool = False, **metric_kw: Any) -> dict:
        d = {"info": self.info, "qr": self.qr, "q0": self.q0, "metrics": self.metrics(**metric_kw).to_dict(),
             "events": len(self.events)}
        if trajectory:
            d["trajectory"] = {"t": self.t, "q": self.q, "v": self.v, "tau": self.tau}
        return d

    def _what(self) -> str:
        """``indri, J=0.026``: the scheme and inertia of the run (from ``info``)."""
        i = self.info
        parts = [str(i["scheme"])] if "scheme" in i else []
        if "J" in i:
            parts.append(f"J={float(i['J']):.4g}")
        return ", ".join(parts)

    def __repr__(self) -> str:
        m = self.metrics()
        st = "never settles" if m.settling_time is None else f"settles in {m.settling_time:.3g} s"
        head = self._what()
        return (f"SimulationResult({head + ', ' if head else ''}step {self.q0:g} -> {self.qr:g} rad, "
                f"{self.t.size} samples over {self.t[-1] - self.t[0]:.3g} s, {len(self.events)} events: {st}, "
                f"final error {m.final_error:.2e} rad, max |tau| {m.max_torque:.3g} N m)")

    def __str__(self) -> str:
        return self.report()

    def report(self) -> str:
        """What was simulated (scheme, gains, inertia, simulator) and every metric."""
        i = self.info
        sim = ", ".join(f"{k} {i[k]}" for k in ("simulator", "engine") if k in i)
        head = [i.get("label", "simulation"),
                f"step {self.q0:g} -> {self.qr:g} rad, {self.t.size} samples over {self.t[-1] - self.t[0]:.4g} s"
                + (f", {sim}" if sim else "") + f", {len(self.events)} mode change(s)"]
        return "\n".join(head + [str(self.metrics())])


@dataclass
class BatchResult:
    """Many step responses on one time grid (scenario on axis 0, time on axis 1).

    ``scenarios`` is a table with one row per scenario (inertia, gains, friction scale,
    step...).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    ctrl: np.ndarray
    qr: np.ndarray
    q0: np.ndarray
    scenarios: pd.DataFrame
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return self.q.shape[0]

    def select(self, mask) -> "BatchResult":
        """The scenarios where ``mask`` (boolean, one per scenario) holds, as a batch of their own."""
        m = np.asarray(mask, bool)
        return BatchResult(self.t, self.q[m], self.v[m], self.tau[m], self.ctrl[m], self.qr[m], self.q0[m],
                           self.scenarios[m].reset_index(drop=True), dict(self.info))

    def to_dict(self, trajectory: bool = False, **metric_kw: Any) -> dict:
        """JSON-ready: ``info``, one record per scenario (its parameters and metrics), and
        with ``trajectory=True`` the time grid and the ``q, v, tau`` arrays (scenario first)."""
        d = {"info": self.info, "scenarios": self.metrics(**metric_kw).to_dict(orient="records")}
        if trajectory:
            d["trajectory"] = {"t": self.t, "q": self.q, "v": self.v, "tau": self.tau}
        return d

    def __repr__(self) -> str:
        sc, i = self.scenarios, self.info
        J = ""
        if "J" in sc and len(sc):
            J = f", J {sc.J.min():.4g}-{sc.J.max():.4g}" if sc.J.nunique() > 1 else f", J={sc.J.iloc[0]:.4g}"
        what = f"{i['scheme']}, " if "scheme" in i else ""
        return (f"BatchResult({what}{len(self)} scenarios x {self.t.size} samples over "
                f"{self.t[-1] - self.t[0]:.3g} s{J}, {i.get('simulator', 'batch')} simulator)")

    def __str__(self) -> str:
        return self.report()

    def report(self, band=None, stuck_tol=None) -> str:
        """What was simulated, how many scenarios show each symptom, and the spread of the
        main metrics over the scenarios (min, median, max; NaN settling times left out)."""
        df = self.metrics(band, stuck_tol)
        i = self.info
        dt = f", dt {i['dt']:g} s" if "dt" in i else ""
        if i.get("sampling"):
            dt += f", sampled loop Ts {1e3 * i['sampling']['Ts']:g} ms"
        lines = [f"{i.get('scheme', 'batch')}: {len(self)} scenarios x {self.t.size} samples over "
                 f"{self.t[-1] - self.t[0]:.4g} s ({i.get('simulator', 'batch')} simulator{dt})",
                 f"not settled {int(df.settling_time.isna().sum())}, stuck {int(df.stuck.sum())}, limit cycle "
                 f"{int(df.limit_cycle.sum())}, diverged {int(df.diverged.sum())}"]
        rows = {}
        for key, label, f in (("settling_time", "settling time [s]", None), ("overshoot", "overshoot [%]", None),
                              ("final_error", "|final error| [rad]", np.abs), ("max_torque", "max |tau| [N m]", None),
                              ("ise", "ISE [rad^2 s]", None)):
            x = df[key].to_numpy(float)
            x = x[np.isfinite(x)]
            x = f(x) if f is not None else x
            rows[label] = {"min": x.min(), "median": np.median(x), "max": x.max()} if x.size else \
                {"min": np.nan, "median": np.nan, "max": np.nan}
        lines.append(pd.DataFrame(rows).T.to_string(float_format=lambda v: f"{v:.4g}"))
        return "\n".join(lines)

    def metrics(self, band=None, stuck_tol=None) -> pd.DataFrame:
        """One row per scenario: its parameters and all metrics."""
        arr = step_metrics(self.t, self.q, self.v, self.tau, self.qr, self.q0, band, stuck_tol)
        df = self.scenarios.reset_index(drop=True).copy()
        for k in (*METRIC_NAMES, "band"):
            df[k] = arr[k]
        return df

    def result(self, i: int) -> SimulationResult:
        """Scenario ``i`` as a :class:`SimulationResult`."""
        return SimulationResult(
            self.t, self.q[i], self.v[i], self.tau[i], self.ctrl[i].T, float(self.qr[i]), float(self.q0[i]),
            info={**self.info, **self.scenarios.iloc[i].to_dict()},
        )

    def to_pandas(self) -> pd.DataFrame:
        """Long table: one row per (scenario, time)."""
        n, T = self.q.shape
        return pd.DataFrame({
            "scenario": np.repeat(np.arange(n), T), "t": np.tile(self.t, n),
            "q": self.q.ravel(), "v": self.v.ravel(), "tau": self.tau.ravel(),
        })

    def plot(self, path=None, label: str = "J", title: str | None = None, max_lines: int = 40):
        """Error and torque of every scenario (up to ``max_lines``)."""
        fig, ax = stacked(2, path)
        idx = np.linspace(0, len(self) - 1, min(len(self), max_lines)).round().astype(int)
        for i in np.unique(idx):
            lab = f"{label}={self.scenarios[label].iloc[i]:.4g}" if label in self.scenarios else None
            ax[0].plot(self.t, self.q[i] - self.qr[i], lw=0.9, label=lab)
            ax[1].plot(self.t, self.tau[i], lw=0.9)
        ax[0].set_ylabel("e = q - q_r [rad]")
        ax[1].set_ylabel("tau [N m]")
        ax[1].set_xlabel("t [s]")
        if len(np.unique(idx)) <= 12 and label in self.scenarios:
            ax[0].legend(fontsize=7, ncol=2)
        fig.suptitle(title or self.info.get("label", ""))
        return finish(fig, path)
