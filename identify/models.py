"""Which friction model a fit identifies: the options shared by the static and dynamic fits.

A :class:`ModelSpec` maps a flat parameter vector ``theta`` (floats, numpy or CasADi
symbols) to a :class:`frictune.Friction`. ``Fs >= Fc`` is enforced by construction:
each side is parametrised by ``Fc`` and ``dF = Fs - Fc >= 0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Sequence

import numpy as np

from frictune.errors import InputError
from frictune.model.friction import Friction, StribeckSide

__all__ = ["ModelSpec", "MODELS", "LAWS", "DYNAMIC_DEFAULT"]

MODELS = ("stribeck", "coulomb-viscous")
#: Friction laws a dynamic fit can step (:mod:`frictune.identify.dynamic.model`): the exact,
#: set-valued law (reached by a smoothing homotopy) or the tanh-smoothed law.
LAWS = ("exact", "smooth")


@dataclass(frozen=True)
class ModelSpec:
    """A friction model to identify.

    Parameters
    ----------
    kind : {"stribeck", "coulomb-viscous"}
        Stribeck + Coulomb + viscous (per side Fs, Fc, vs, beta, B), or Coulomb + viscous
        (per side Fc, B; Fs = Fc).
    beta : float or None
        Stribeck exponent held fixed at this value; ``None`` identifies it.
    offset : bool
        Identify a constant offset torque (shared by both directions).
    symmetric : bool
        One parameter set for both directions.
    """

    kind: Literal["stribeck", "coulomb-viscous"] = "stribeck"
    beta: float | None = 1.0
    offset: bool = False
    symmetric: bool = False

    def __post_init__(self) -> None:
        if self.kind not in MODELS:
            raise InputError(f"unknown friction model '{self.kind}': use one of {', '.join(MODELS)}")
        if self.beta is not None and not (np.isfinite(self.beta) and self.beta > 0):
            raise InputError(f"--beta must be 'free' or a positive number, got {self.beta}")

    # ------------------------------------------------------------------ layout
    def side_names(self) -> list[str]:
        """Free parameters of one side, in order (``dF = Fs - Fc``)."""
        if self.kind == "coulomb-viscous":
            return ["Fc", "B"]
        names = ["Fc", "dF", "vs"]
        if self.beta is None:
            names.append("beta")
        return names + ["B"]

    def sides(self) -> list[str]:
        return ["symmetric"] if self.symmetric else ["positive", "negative"]

    def names(self) -> list[str]:
        """Names of all entries of ``theta``, e.g. ``positive.Fc``, ..., ``offset``."""
        out = [f"{s}.{n}" for s in self.sides() for n in self.side_names()]
        return out + (["offset"] if self.offset else [])

    @property
    def size(self) -> int:
        return len(self.names())

    # ------------------------------------------------------------------ mapping
    def _side(self, vals: dict[str, Any]) -> StribeckSide:
        if self.kind == "coulomb-viscous":
            return StribeckSide(Fs=vals["Fc"], Fc=vals["Fc"], vs=1.0, beta=1.0, B=vals["B"])
        beta = vals["beta"] if self.beta is None else self.beta
        return StribeckSide(Fs=vals["Fc"] + vals["dF"], Fc=vals["Fc"], vs=vals["vs"], beta=beta, B=vals["B"])

    def friction(self, theta: Sequence[Any], meta: dict | None = None) -> Friction:
        """The friction model for a parameter vector (numeric or symbolic)."""
        names = self.side_names()
        k = len(names)
        sides = []
        for i, _ in enumerate(self.sides()):
            sides.append(self._side({n: theta[i * k + j] for j, n in enumerate(names)}))
        if self.symmetric:
            sides.append(sides[0])
        off = theta[self.size - 1] if self.offset else 0.0
        return Friction(sides[0], sides[1], off, dict(meta or {}))

    def theta(self, friction: Friction) -> np.ndarray:
        """The parameter vector of a numeric friction model (inverse of :meth:`friction`)."""
        out: list[float] = []
        for s in self.sides():
            side = friction.positive if s in ("positive", "symmetric") else friction.negative
            vals = {"Fc": side.Fc, "dF": side.Fs - side.Fc, "vs": side.vs, "beta": side.beta, "B": side.B}
            out += [float(vals[n]) for n in self.side_names()]
        if self.offset:
            out.append(float(friction.offset))
        return np.array(out)

    def lower_bounds(self) -> np.ndarray:
        """Physical lower bounds: all magnitudes >= 0, vs and beta strictly positive."""
        lb = {"Fc": 0.0, "dF": 0.0, "vs": 1e-6, "beta": 0.2, "B": 0.0}
        out = [lb[n] for _ in self.sides() for n in self.side_names()]
        return np.array(out + ([-np.inf] if self.offset else []))

    def upper_bounds(self) -> np.ndarray:
        ub = {"Fc": np.inf, "dF": np.inf, "vs": np.inf, "beta": 5.0, "B": np.inf}
        out = [ub[n] for _ in self.sides() for n in self.side_names()]
        return np.array(out + ([np.inf] if self.offset else []))


#: The dynamic fit's default model: Coulomb + viscous with an offset, the EMPS description's
#: model. Through the offset its Coulomb friction is asymmetric (``Fc + offset`` forwards,
#: ``Fc - offset`` backwards, as the static fit's per-direction levels); per-direction
#: viscous coefficients (``--asymmetric``) fit DATA_EMPS better but predict
#: DATA_EMPS_PULSES worse, in closed loop 12.2 mm against 7.70 and open loop 7.66 against
#: 6.87, and the record does not determine a Stribeck drop (docs/design.md,
#: "Identification"; docs/performance.md).
DYNAMIC_DEFAULT = ModelSpec(kind="coulomb-viscous", offset=True, symmetric=True)
