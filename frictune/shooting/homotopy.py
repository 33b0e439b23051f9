"""The smoothing homotopy of a shooting problem: one solve per width, widest first.

Both NLPs smooth the set-valued friction law with a width (the tuning: ``sgn(v) ->
tanh(v / eps)``; the identification: a force width of the exact law's regularisation)
and solve it from the widest width to the last, each stage started from the one before.
What a stage is and when the homotopy has gone far enough are the problem's: the tuning
stops when an intermediate stage misses its settling band by far, the identification
when a stage fails or the parameters stopped moving. The loop is here, once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["Stage", "homotopy"]


@dataclass(frozen=True)
class Stage:
    """Where the homotopy stands when a stage has run.

    Parameters
    ----------
    index : int
        The stage's position in the widths (0: the widest).
    width : float
        Its smoothing width.
    last : bool
        It is the final width.
    result : Any
        What the stage returned.
    """

    index: int
    width: float
    last: bool
    result: Any


def homotopy(widths: Sequence[float], stage: Callable[[float, int], Any],
             stop: Callable[[Stage], str | None] | None = None) -> tuple[list[Any], str | None]:
    """Run ``stage(width, index)`` for each width, widest first, until ``stop`` says why not.

    Parameters
    ----------
    widths : sequence of float
        Smoothing widths, widest first.
    stage : callable
        Solves at one width (warm from the previous stage: the caller keeps its state).
    stop : callable, optional
        Called after each stage with a :class:`Stage`; a non-empty string ends the
        homotopy there (the reason), None goes on.

    Returns
    -------
    results : list
        What each stage that ran returned.
    reason : str or None
        Why the homotopy ended before its last width; None when every width ran.
    """
    results = []
    n = len(widths)
    for i, w in enumerate(widths):
        out = stage(float(w), i)
        results.append(out)
        why = stop(Stage(i, float(w), i == n - 1, out)) if stop is not None else None
        if why:
            return results, why
    return results, None
