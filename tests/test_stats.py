"""The one interval method (issue 16): Student t with the residual degrees of freedom,
checked against printed t-table values, scipy.stats.t, and a Monte Carlo coverage count
that shows why the normal 1.96 is the wrong factor for a fit with estimated noise."""

from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from frictune.identify import fit_static, read_static
from frictune.stats import confidence_interval, half_width, t_quantile

DATA = Path(__file__).resolve().parent.parent / "data"


def test_t_quantile_against_a_printed_t_table():
    # two-sided 95 % and 99 % factors as printed in any t table (6 significant digits)
    assert t_quantile(1) == pytest.approx(12.7062, rel=1e-5)
    assert t_quantile(10) == pytest.approx(2.22814, rel=1e-5)
    assert t_quantile(5, 0.99) == pytest.approx(4.03214, rel=1e-5)
    assert t_quantile(np.inf) == pytest.approx(1.95996, rel=1e-5)  # the normal quantile
    assert t_quantile(0) == np.inf and t_quantile(-3) == np.inf  # no residual dof: no interval
    with pytest.raises(ValueError, match="level"):
        t_quantile(5, 1.2)


@pytest.mark.parametrize("dof", [1, 2, 3.5, 7, 30, 1000])
@pytest.mark.parametrize("level", [0.5, 0.9, 0.95, 0.999])
def test_t_quantile_matches_scipy_stats_t(dof, level):
    assert t_quantile(dof, level) == pytest.approx(sps.t.ppf(0.5 + level / 2, dof), rel=1e-12)


def test_interval_shapes_and_undefined_values():
    lo, hi = confidence_interval([1.0, 2.0], [0.1, 0.2], 10)
    assert lo == pytest.approx([1 - 0.222814, 2 - 0.445628], rel=1e-5) and hi == pytest.approx([1.222814, 2.445628],
                                                                                               rel=1e-5)
    assert confidence_interval(1.0, 0.1, 0) == (-np.inf, np.inf)
    assert half_width(None, 5) is None  # a parameter held at a bound has no interval
    assert np.isnan(half_width([np.nan], 5)[0]) and half_width(np.inf, 5) == np.inf


def test_t_interval_covers_at_its_level_where_the_normal_one_does_not():
    """Straight-line fits of 7 noisy points (5 residual dof), 4000 replicates: the t
    interval covers the true slope 95 % of the time, 1.96 standard errors only 89 %."""
    rng = np.random.default_rng(1)
    x = np.linspace(0.0, 1.0, 7)
    X = np.column_stack([np.ones_like(x), x])
    truth = np.array([0.3, 2.0])
    Y = X @ truth + 0.1 * rng.standard_normal((4000, x.size))
    coef = np.linalg.lstsq(X, Y.T, rcond=None)[0].T
    r = Y - coef @ X.T
    dof = x.size - 2
    sigma2 = np.sum(r**2, axis=1) / dof
    se = np.sqrt(sigma2 * np.linalg.inv(X.T @ X)[1, 1])
    lo, hi = confidence_interval(coef[:, 1], se, dof)
    covered = np.mean((lo <= truth[1]) & (truth[1] <= hi))
    normal = np.mean(np.abs(coef[:, 1] - truth[1]) <= 1.96 * se)
    # binomial standard error of a 4000-sample coverage: 0.0034
    assert 0.935 < covered < 0.965, covered
    assert normal < 0.91, normal


def test_static_fit_uses_it():
    fit = fit_static(read_static(DATA / "table1_steady_state.csv"))
    for c in fit.columns.values():
        for k in ("Fs", "Fc", "B"):
            assert c.ci95[k] == pytest.approx(sps.t.ppf(0.975, c.dof) * c.stderr[k], rel=1e-12)
