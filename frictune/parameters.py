"""Named parameters with bounds and uncertainty: one type for fitted values and tuned gains.

A :class:`Parameter` is a value with its bounds, whether it was free (``vary``), its
standard error and 95 % interval when estimated, and its unit; :class:`Parameters` is an
ordered, read-only collection of them with one report layout (lmfit's ``fit_report`` is
the model) used by the dynamic fit, the static fit's columns and the tuned gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterable, Iterator

import numpy as np

__all__ = ["Parameter", "Parameters"]

#: a value this close to a bound (relative to the bound's size, or absolute at 0) is on it
AT_BOUND = 1e-6


@dataclass(frozen=True)
class Parameter:
    """One named value.

    Attributes
    ----------
    name : str
    value : float
    lo, hi : float
        Bounds (``-inf``/``inf``: none).
    vary : bool
        Free in the fit or design (False: held at its value).
    stderr : float or None
        Standard error (None: not estimated, e.g. a tuned gain or a held value; NaN: on a
        bound, where the linearised covariance says nothing).
    ci95 : (float, float) or None
        95 % confidence interval (None without a standard error).
    unit : str
    """

    name: str
    value: float
    lo: float = -math.inf
    hi: float = math.inf
    vary: bool = True
    stderr: float | None = None
    ci95: tuple[float, float] | None = None
    unit: str = ""

    @property
    def at_bound(self) -> str | None:
        """``"lower"``/``"upper"`` when a free value sits on that bound, else None."""
        if not self.vary:
            return None
        for side, b in (("lower", self.lo), ("upper", self.hi)):
            if math.isfinite(b) and abs(self.value - b) <= AT_BOUND * max(abs(b), 1.0):
                return side
        return None

    def line(self, width: int = 10) -> str:
        """``"    Kp:  2155.1 (bounds [1.55, 1.55e+04])"``: one line of the report."""
        text = f"    {self.name + ':':{width + 1}} {self.value:<12.6g}"
        if not self.vary:
            text += " (fixed)"
        elif self.stderr is not None and math.isfinite(self.stderr):
            rel = f" ({100 * self.stderr / abs(self.value):.2g} %)" if self.value != 0 else ""
            text += f" +/- {self.stderr:<9.3g}{rel}"
            if self.ci95 is not None:
                text += f", 95 % [{self.ci95[0]:.6g}, {self.ci95[1]:.6g}]"
        elif self.stderr is not None:
            text += " +/- (none: on a bound)"
        if self.unit:
            text += f" {self.unit}"
        if self.vary and (math.isfinite(self.lo) or math.isfinite(self.hi)):
            text += f" (bounds [{self.lo:.4g}, {self.hi:.4g}]" + (f", at the {self.at_bound} bound)"
                                                                  if self.at_bound else ")")
        return text

    def to_dict(self) -> dict:
        def num(x):
            return None if x is None or not math.isfinite(x) else float(x)

        return {"name": self.name, "value": float(self.value), "lo": num(self.lo), "hi": num(self.hi),
                "vary": self.vary, "stderr": num(self.stderr),
                "ci95": None if self.ci95 is None else [float(self.ci95[0]), float(self.ci95[1])],
                "unit": self.unit}


class Parameters:
    """An ordered, read-only collection of :class:`Parameter`, indexed by name.

    ``names``, ``values`` and ``stderr`` give the columns as arrays for vector work
    (``stderr`` NaN where not estimated).
    """

    def __init__(self, params: Iterable[Parameter]):
        self._p = {p.name: p for p in params}

    @classmethod
    def from_values(cls, values: dict, bounds: dict | None = None, units: dict | None = None,
                    vary: Iterable[str] | None = None) -> "Parameters":
        """Values without uncertainty (tuned gains): ``{name: value}``, optional
        ``{name: (lo, hi)}`` bounds, ``{name: unit}`` and the names that were free (default all)."""
        bounds, units = bounds or {}, units or {}
        free = set(values) if vary is None else set(vary)
        return cls(Parameter(k, float(v), *map(float, bounds.get(k, (-math.inf, math.inf))), vary=k in free,
                             unit=units.get(k, "")) for k, v in values.items())

    def __getitem__(self, name: str) -> Parameter:
        return self._p[name]

    def __iter__(self) -> Iterator[Parameter]:
        return iter(self._p.values())

    def __len__(self) -> int:
        return len(self._p)

    def __contains__(self, name: object) -> bool:
        return name in self._p

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Parameters) and list(self) == list(other)

    @property
    def names(self) -> list[str]:
        return list(self._p)

    @property
    def values(self) -> np.ndarray:
        return np.array([p.value for p in self], float)

    @property
    def stderr(self) -> np.ndarray:
        return np.array([np.nan if p.stderr is None else p.stderr for p in self], float)

    def valuesdict(self) -> dict[str, float]:
        """``{name: value}``."""
        return {p.name: p.value for p in self}

    def replace(self, name: str, **changes) -> "Parameters":
        """A copy with one parameter's fields changed."""
        return Parameters(replace(p, **changes) if p.name == name else p for p in self)

    def report(self, title: str = "Variables") -> str:
        """The lmfit-style block: ``[[Variables]]`` and one line per parameter."""
        width = max((len(p.name) for p in self), default=1)
        return "\n".join([f"[[{title}]]"] + [p.line(width) for p in self])

    def to_dict(self) -> list[dict]:
        return [p.to_dict() for p in self]

    def to_pandas(self):
        """One row per parameter, indexed by name: value, lo, hi, vary, stderr, ci95_low,
        ci95_high, unit."""
        import pandas as pd

        rows = []
        for p in self:
            d = p.to_dict()
            ci = d.pop("ci95") or [None, None]
            rows.append({**d, "ci95_low": ci[0], "ci95_high": ci[1]})
        return pd.DataFrame(rows).set_index("name")

    def __repr__(self) -> str:
        return "Parameters(" + ", ".join(f"{p.name}={p.value:.4g}" for p in self) + ")"

    def __str__(self) -> str:
        return self.report()
