"""How a shooting problem is transcribed and solved, apart from what the problem is.

A :class:`~frictune.tune.problem.TuneProblem` or a
:class:`~frictune.identify.dynamic.problem.DynamicProblem` says what is sought (the plant,
the data, the spec); a method says how its NLP is built: how the time axis is cut into
shooting intervals, the smoothing widths of the homotopy, the integration substeps. The
answer does not depend on the method once the NLP converges with its continuity met; its
speed and robustness do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validate import MAX_INTERVALS, MIN_INTERVALS, integer, real

__all__ = ["Method", "TuneMethod", "FitMethod", "TUNE_WIDTHS"]

#: the tuning homotopy's smoothing widths of sgn(v) [rad/s], widest first
TUNE_WIDTHS = (0.05, 0.02, 0.01)


def _widths(widths, where: str) -> tuple[float, ...]:
    """Positive widths, widest first (the homotopy goes from wide to narrow)."""
    items = list(np.atleast_1d(np.asarray(widths, dtype=object)))
    if not items:
        raise InputError(f"{where}: no widths given (give positive numbers, widest first)")
    out = tuple(real(w, where, positive=True) for w in items)
    if any(b > a for a, b in zip(out, out[1:])):
        raise InputError(f"{where} {out}: the homotopy goes from wide to narrow; give the widths largest first")
    return out


class Method:
    """What every shooting method has: ``widths``, the homotopy's smoothing widths, widest
    first (the last one is the answer's). Each method declares its fields in its own order."""

    widths: tuple

    @property
    def final(self) -> float:
        """The last width: the one the answer is solved at."""
        return self.widths[-1]


@dataclass(frozen=True)
class TuneMethod(Method):
    """The tuning NLP's method.

    Parameters
    ----------
    intervals : int
        Shooting intervals over the tuning horizon, per scenario (half of them before the
        settling time), in [:data:`~frictune.validate.MIN_INTERVALS`,
        :data:`~frictune.validate.MAX_INTERVALS`].
    widths : tuple of float
        Smoothing widths of ``sgn(v) -> tanh(v / eps)`` [rad/s], widest first.
    """

    intervals: int = 80
    widths: tuple = TUNE_WIDTHS

    def __post_init__(self) -> None:
        object.__setattr__(self, "intervals", integer(self.intervals, "--intervals (shooting intervals per scenario)",
                                                      lo=MIN_INTERVALS, hi=MAX_INTERVALS))
        object.__setattr__(self, "widths", _widths(self.widths, "--eps (the homotopy's widths, rad/s)"))

    def to_dict(self) -> dict:
        return {"intervals": self.intervals, "eps": list(self.widths)}


@dataclass(frozen=True)
class FitMethod(Method):
    """The dynamic identification's method.

    Parameters
    ----------
    interval : int or None
        Samples per shooting interval; None: one interval per record (single shooting).
    widths : tuple of float
        The homotopy's smoothing widths, widest first: forces for the exact law, one
        velocity ``eps`` for the smooth law (:mod:`frictune.identify.dynamic.model`);
        empty: not resolved yet (:func:`~frictune.identify.dynamic.solve.fit_dynamic`
        derives them from the data).
    substeps : int
        Integration steps per sample.
    """

    interval: int | None = 50
    widths: tuple = ()
    substeps: int = 1

    def __post_init__(self) -> None:
        if self.interval is not None:
            object.__setattr__(self, "interval", integer(self.interval, "--interval (samples per shooting interval)",
                                                         lo=1))
        object.__setattr__(self, "substeps", integer(self.substeps, "--substeps (steps per sample)", lo=1))
        if len(self.widths):
            object.__setattr__(self, "widths", _widths(self.widths, "homotopy widths"))
