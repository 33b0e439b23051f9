"""What a dynamic fit identifies: records, friction model, free and fixed parameters.

:class:`DynamicProblem` holds *what* is fitted, independent of how it is transcribed
(:mod:`.nlp`) or solved (:mod:`.solve`). :func:`initial_guess` is the
data-driven start: inverse-model linear least squares.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from frictune.errors import InputError
from frictune.model.friction import Friction

from ..models import ModelSpec
from ..readers.timeseries import TimeSeries
from .model import parameter_names, savgol

__all__ = ["DynamicProblem", "initial_guess", "velocity_scale"]


def initial_guess(records: Sequence[TimeSeries], model: ModelSpec, window: int = 21) -> tuple[float, Friction]:
    """Inertia and friction from the data by inverse-model linear least squares.

    ``tau = J a + Fc sgn(v) + B v [+ offset]`` (per direction unless symmetric), with
    ``v`` and ``a`` Savitzky-Golay derivatives of the measured position. Stribeck terms
    start at ``Fs = 1.2 Fc`` and ``vs = 0.1 v_scale``. Values are clipped to the physical
    bounds (``J > 0``, magnitudes ``>= 0``).
    """
    rows, ys = [], []
    for rec in records:
        v = rec.v if rec.v is not None else savgol(rec.q, rec.dt, window, 1)
        a = savgol(rec.q, rec.dt, window, 2)
        sg = np.sign(v)
        if model.symmetric:
            cols = [a, sg, v]
        else:
            pos = (v > 0).astype(float)
            cols = [a, sg * pos, v * pos, -sg * (1 - pos), v * (1 - pos)]
        if model.offset:
            cols.append(np.ones_like(v))
        rows.append(np.column_stack(cols))
        ys.append(rec.tau)
    A, y = np.vstack(rows), np.concatenate(ys)
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    vscale = velocity_scale(records, window)
    J = float(coef[0]) if coef[0] > 0 else float(np.std(y) / max(np.std(A[:, 0]), 1e-300))
    sides = [(coef[1], coef[2])] if model.symmetric else [(coef[1], coef[2]), (coef[3], coef[4])]
    sides = [(max(float(fc), 0.0), max(float(b), 0.0)) for fc, b in sides]
    if model.symmetric:
        sides.append(sides[0])
    out = []
    for fc, b in sides:
        fs = fc if model.kind == "coulomb-viscous" else 1.2 * fc
        out.append({"Fs": fs, "Fc": fc, "vs": 0.1 * vscale, "beta": model.beta or 1.0, "B": b})
    offset = float(coef[-1]) if model.offset else 0.0
    return J, Friction(out[0], out[1], offset)


def velocity_scale(records: Sequence[TimeSeries], window: int) -> float:
    speeds = [np.abs(r.v if r.v is not None else savgol(r.q, r.dt, window, 1)) for r in records]
    vs = float(np.percentile(np.concatenate(speeds), 95))
    if not vs > 0:
        raise InputError(f"{records[0].name}: the axis does not move (velocity ~ 0); no dynamics to identify")
    return vs


@dataclass(frozen=True)
class DynamicProblem:
    """What a dynamic fit identifies, independent of how it is transcribed.

    Parameters
    ----------
    records : list of TimeSeries
        One or more experiments; all share the parameters, each has its own states.
    model : ModelSpec
        Friction model (kind, symmetric, offset, fixed beta).
    J0 : float
        Initial inertia.
    init : Friction
        Initial friction parameters.
    fixed : dict
        Parameters held at a value, by name (``"J"``, ``"symmetric.Fc"``, ``"offset"``, ...).
    law : {"exact", "smooth"}
        Friction law of the fitted model (:mod:`.model`).
    window : int
        Savitzky-Golay window [samples] for the velocity initialisation and noise levels.
    closed_loop : bool
        Simulate each record in its PD loop (reference in) and fit the *force*
        (input-error / closed-loop output-error criterion) instead of applying the
        measured force and fitting the position.
    start : {"measured", "free"}
        Open loop: each record's initial state is the measured position and the
        forward-difference velocity of its first two samples (the start its simulation
        uses, :func:`~.protocol.initial_velocity`), or estimated with the parameters.
    """

    records: list[TimeSeries]
    model: ModelSpec
    J0: float
    init: Friction
    fixed: dict[str, float] = field(default_factory=dict)
    law: str = "exact"
    window: int = 21
    closed_loop: bool = False
    start: str = "measured"

    @property
    def names(self) -> list[str]:
        return parameter_names(self.model)

    @property
    def P0(self) -> np.ndarray:
        P = np.r_[self.J0, self.model.theta(self.init)]
        for k, v in self.fixed.items():
            P[self.names.index(k)] = v
        return P

    @property
    def free(self) -> np.ndarray:
        return np.array([n not in self.fixed for n in self.names])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lb = np.r_[1e-6 * abs(self.J0), self.model.lower_bounds()]
        ub = np.r_[np.inf, self.model.upper_bounds()]
        return lb, ub

    def scale(self) -> np.ndarray:
        """Scale of each parameter: its initial magnitude, or a sensible fallback when ~0."""
        P = np.abs(self.P0)
        names = self.names
        force = max([abs(P[i]) for i, n in enumerate(names) if n.endswith(".Fc")] + [1e-12])
        out = P.copy()
        for i, n in enumerate(names):
            if out[i] < 1e-8 * max(force, 1.0):
                out[i] = {"offset": 0.1 * force, "dF": 0.2 * force}.get(n.split(".")[-1], 1.0)
                if n.endswith(".B"):
                    out[i] = force / velocity_scale(self.records, self.window)
        return out

