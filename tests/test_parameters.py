"""The one parameter type of fits and gains: its report line, its bounds, its tables."""

import math

import numpy as np
import pytest

from frictune.parameters import Parameter, Parameters


def test_a_report_line_says_value_error_interval_unit_and_bounds():
    p = Parameter("J", 0.026, 0.0, math.inf, stderr=0.0013, ci95=(0.0234, 0.0286), unit="kg m^2")
    line = p.line()
    assert line.split()[:4] == ["J:", "0.026", "+/-", "0.0013"] and "(5 %)" in line
    assert "95 % [0.0234, 0.0286]" in line and "kg m^2" in line and "bounds [0, inf]" in line
    assert "(fixed)" in Parameter("Fs", 0.5, vary=False).line()
    assert "on a bound" in Parameter("vs", 0.0, 0.0, 1.0, stderr=float("nan")).line()


def test_at_bound_is_relative_to_the_bound_and_only_for_free_values():
    assert Parameter("Kp", 1e4, 1.0, 1e4).at_bound == "upper"
    assert Parameter("Kp", 1e4 * (1 - 1e-7), 1.0, 1e4).at_bound == "upper"
    assert Parameter("Kp", 1e4 * (1 - 1e-4), 1.0, 1e4).at_bound is None
    assert Parameter("B", 0.0, 0.0, 5.0).at_bound == "lower"
    assert Parameter("B", 0.0, 0.0, 5.0, vary=False).at_bound is None
    assert "at the upper bound" in Parameter("Kp", 1e4, 1.0, 1e4).line()


def test_columns_tables_and_copies():
    ps = Parameters([Parameter("J", 2.0, stderr=0.1, ci95=(1.8, 2.2)), Parameter("Fc", 1.0, vary=False)])
    assert ps.names == ["J", "Fc"] and np.array_equal(ps.values, [2.0, 1.0])
    assert ps.stderr[0] == 0.1 and np.isnan(ps.stderr[1])  # held: not estimated
    df = ps.to_pandas()
    assert list(df.index) == ["J", "Fc"] and df.loc["J", "ci95_high"] == 2.2 and not df.loc["Fc", "vary"]
    moved = ps.replace("J", value=3.0)
    assert moved["J"].value == 3.0 and ps["J"].value == 2.0 and moved["Fc"] == ps["Fc"]
    assert ps.report().splitlines()[0] == "[[Variables]]" and len(ps.report().splitlines()) == 3
    assert [d["name"] for d in ps.to_dict()] == ["J", "Fc"] and ps.to_dict()[1]["stderr"] is None


def test_gains_from_values_carry_their_bounds():
    ps = Parameters.from_values({"Kp": 900.0, "Kv": 60.0}, bounds={"Kp": (1.0, 1e4), "Kv": (0.1, 500.0)},
                                vary=["Kp"])
    assert ps["Kp"].lo == 1.0 and ps["Kp"].hi == 1e4 and ps["Kp"].vary and not ps["Kv"].vary
    assert ps.valuesdict() == {"Kp": 900.0, "Kv": 60.0}
    with pytest.raises(KeyError):
        ps["mu"]
