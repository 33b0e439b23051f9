"""How a shooting problem is transcribed and solved, apart from what the problem is.

A :class:`~frictune.tune.problem.TuneProblem` or a
:class:`~frictune.identify.dynamic.problem.DynamicProblem` says what is sought (the plant,
the data, the spec); a method says how its NLP is built: how the time axis is cut into
shooting intervals, the smoothing widths of the homotopy, the integration substeps. The
answer does not depend on the method once the NLP converges with its continuity met; its
speed and robustness do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validate import MAX_INTERVALS, MIN_INTERVALS

__all__ = ["Method", "TuneMethod", "FitMethod", "TUNE_WIDTHS"]

#: the tuning homotopy's smoothing widths of sgn(v) [rad/s], widest first
TUNE_WIDTHS = (0.05, 0.02, 0.01)


def _widths(widths, what: str) -> tuple[float, ...]:
    out = tuple(float(w) for w in np.atleast_1d(np.asarray(widths, dtype=float)))
    if not out or not all(math.isfinite(w) and w > 0 for w in out):
        raise InputError(f"{what} {tuple(widths)} must be positive numbers")
    if any(b > a for a, b in zip(out, out[1:])):
        raise InputError(f"{what} {tuple(widths)}: the homotopy goes from wide to narrow; give the widths "
                         "largest first")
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
        n = self.intervals
        if isinstance(n, bool) or not (isinstance(n, (int, float, np.integer, np.floating)) and math.isfinite(n)
                                       and int(n) == n and MIN_INTERVALS <= n <= MAX_INTERVALS):
            raise InputError(f"intervals={n!r} (--intervals) must be a whole number in "
                             f"[{MIN_INTERVALS}, {MAX_INTERVALS}]")
        object.__setattr__(self, "intervals", int(n))
        object.__setattr__(self, "widths", _widths(self.widths, "eps homotopy (--eps)"))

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
        k = self.interval
        if k is not None and (isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1):
            raise InputError(f"--interval {k!r}: give a whole number of samples >= 1, or 'single'")
        s = self.substeps
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1:
            raise InputError(f"--substeps must be a positive integer, got {s}")
        object.__setattr__(self, "substeps", int(s))
        if len(self.widths):
            object.__setattr__(self, "widths", _widths(self.widths, "homotopy widths"))
