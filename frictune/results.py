"""Result objects of the simulators: trajectories, metrics, ``.to_pandas()``, ``.plot()``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from .metrics import METRIC_NAMES, Metrics, metrics_of, step_metrics
from .plotting import finish, stacked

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

    def metrics(self, band: float | None = None, stuck_tol: float | None = None) -> Metrics:
        """Step-response metrics (:mod:`frictune.metrics` has the definitions)."""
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

    def __str__(self) -> str:
        head = self.info.get("label", "simulation")
        return f"{head}\n{self.metrics()}"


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
