"""Confidence intervals of least-squares estimates: the one interval method of frictune.

Every fitted parameter (static and dynamic identification) reports its interval with
:func:`confidence_interval`: Student t with the residual degrees of freedom,

    value -/+ t_{(1 + level)/2}(dof) * stderr,

because the standard errors come from an *estimated* noise variance
``sigma^2 = r'r / (n - k)``. With Gaussian residuals ``(theta_i - theta_i0) / stderr_i``
then follows a t distribution with ``n - k`` degrees of freedom (exactly for a linear
model, to first order for a nonlinear one), not a normal one: the normal 1.96 covers
the truth only 89 % of the time at 5 degrees of freedom (tests/test_stats.py measures it).
For many degrees of freedom the two agree (t_0.975(1000) = 1.962), so long records lose
nothing. ``dof`` of ``inf`` gives the normal interval (a known noise variance).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["t_quantile", "half_width", "confidence_interval"]


def t_quantile(dof: float, level: float = 0.95) -> float:
    """The two-sided Student t factor: ``t_{(1 + level)/2}(dof)``.

    Parameters
    ----------
    dof : float
        Residual degrees of freedom ``n - k`` (``inf``: the normal quantile).
    level : float
        Confidence level in (0, 1).

    Returns
    -------
    float
        ``inf`` when ``dof <= 0`` (as many parameters as points: no interval).
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"confidence level must be in (0, 1), got {level}")
    if not dof > 0:
        return math.inf
    from scipy.special import stdtrit  # what scipy.stats.t.ppf calls, without importing scipy.stats

    return float(stdtrit(dof, 0.5 * (1.0 + level)))


def half_width(stderr, dof: float, level: float = 0.95):
    """Half-width ``t_quantile(dof, level) * stderr`` (``inf`` where it is undefined).

    ``stderr`` may be a number or an array; ``None`` (a parameter held at a bound) stays
    ``None``.
    """
    if stderr is None:
        return None
    q, se = t_quantile(dof, level), np.asarray(stderr, float)
    out = np.full(se.shape, math.inf) if math.isinf(q) else q * se
    return float(out) if out.ndim == 0 else out


def confidence_interval(value, stderr, dof: float, level: float = 0.95) -> tuple:
    """Two-sided Student t confidence interval ``(low, high)`` of an estimate.

    Parameters
    ----------
    value, stderr : float or array_like
        Estimates and their standard errors (same shape; NaN or inf stderr gives an
        unbounded interval, NaN stays NaN).
    dof : float
        Residual degrees of freedom ``n - k`` of the fit.
    level : float
        Confidence level (default 0.95).

    Returns
    -------
    (low, high) : floats or ndarrays
    """
    v = np.asarray(value, float)
    h = np.asarray(half_width(stderr, dof, level), float)
    lo, hi = v - h, v + h
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi
