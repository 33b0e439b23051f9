"""The rules of :class:`Criteria` one at a time, on hand-built rows whose verdict follows from
the documented spec (a bound is inclusive, a symptom counts only when it is switched on, a
trajectory tells one reason, the bounds each add theirs); the words are the CLI's contract.
Written against the survivors of a mutation run (docs/performance.md, "mutation testing")."""

import json

import numpy as np
import pytest

from frictune.errors import InputError
from frictune.simulation.metrics import Metrics
from frictune.verification.verdict import SYMPTOMS, Criteria


def _row(**kw):
    """One move that passes every rule, with ``kw`` changed (a mapping of scalars: one row)."""
    row = dict(settling_time=0.3, entry_time=0.1, final_error=1e-5, overshoot=1.0, max_torque=1.0,
               at_rest=True, stuck=False, limit_cycle=False, diverged=False, band=0.02)
    row.update(kw)
    return row


# ----------------------------------------------------------------------------- the criteria object
def test_symptoms_are_kept_as_a_tuple_and_unknown_ones_are_refused():
    crit = Criteria(symptoms=["stuck", "diverged"])
    assert crit.symptoms == ("stuck", "diverged") and isinstance(crit.symptoms, tuple)
    hash(crit)  # frozen and hashable: a list of symptoms would not be
    with pytest.raises(InputError) as exc:
        Criteria(symptoms=("stuck", "bogus", "wrong"))
    assert str(exc.value) == ("--fail-on: unknown failure symptom(s) bogus, wrong: use "
                              "not_settled, stuck, limit_cycle, diverged, growing")


def test_to_dict_round_trips_through_json():
    crit = Criteria(symptoms=("stuck", "growing"), max_settling_time=0.5, band=0.05, in_position=1e-3)
    d = json.loads(json.dumps(crit.to_dict()))
    assert d["symptoms"] == ["stuck", "growing"] and d["max_settling_time"] == 0.5
    assert set(d) == {"symptoms", "max_settling_time", "max_overshoot", "max_torque", "max_final_error", "band",
                      "stuck_tol", "in_position", "max_chatter", "max_sensitivity"}
    assert Criteria(**d) == crit


# ----------------------------------------------------------------------------- window and tolerances
def test_window_is_two_percent_of_the_step_by_default_with_no_floor():
    assert Criteria().window([1.0, -0.5]).tolist() == [0.02, 0.01]
    assert Criteria(band=0.05).window([2.0]).tolist() == [0.1]
    assert Criteria(in_position=1e-3).window([1.0, 0.01]).tolist() == [0.02, 1e-3]


def test_window_is_in_double_precision_for_a_single_precision_step():
    w = Criteria(band=0.1).window(np.array([0.3], np.float32))
    assert w.dtype == np.float64


def test_tolerances_a_band_alone_leaves_the_stuck_tolerance_to_the_metrics():
    band, stuck = Criteria(band=0.05).tolerances([1.0, -2.0])
    assert band.tolist() == [0.05, 0.1] and stuck is None
    band, stuck = Criteria(in_position=1e-3, stuck_tol=1e-4).tolerances([1.0])
    assert band.tolist() == [0.02] and stuck == 1e-4  # a given stuck tolerance wins over the window
    band, stuck = Criteria(stuck_tol=1e-4).tolerances([1.0])
    assert band is None and stuck == 1e-4


# ----------------------------------------------------------------------------- input forms
def test_a_mapping_of_scalars_is_one_row():
    crit = Criteria(max_settling_time=0.5)
    assert crit.failed(_row()).tolist() == [False]
    assert crit.reasons(_row(settling_time=0.9, entry_time=0.9)) == [["settles in 0.9 s > 0.5 s"]]


def test_a_metrics_record_of_a_run_that_never_settles_is_not_settled():
    """:meth:`Metrics.to_dict` writes a never-settled time as None: read as NaN, not an error."""
    m = Metrics(settling_time=None, overshoot=0.0, final_error=0.5, max_torque=1.0, ise=1.0, itae=1.0,
                at_rest=False, stuck=False, limit_cycle=False, diverged=False, band=0.02)
    assert Criteria().reasons(m.to_dict(), horizon=2.0) == [["not in its 0.02 rad window for good within 2 s"]]


def test_flags_stored_as_numbers_are_read_as_booleans():
    """A table read back from CSV with gaps holds its flag columns as 0.0/1.0 floats."""
    rows = {k: [v, v] for k, v in _row().items()}
    rows.update(stuck=[1.0, 0.0], diverged=[0.0, 1.0], limit_cycle=[0.0, 0.0], at_rest=[1.0, 1.0])
    rows["final_error"] = [2e-3, 3.0]
    assert Criteria().failed(rows).tolist() == [True, True]
    why = Criteria().reasons(rows)
    assert why[0][0].startswith("stuck 0.002 rad from the target for good")
    assert why[1] == ["diverges (unstable loop)"]
    rows.update(limit_cycle=[1.0, 0.0], diverged=[0.0, 0.0], stuck=[0.0, 0.0], final_error=[1e-5, 1e-5])
    assert Criteria().reasons(rows)[0][0].startswith("hunting")


# ----------------------------------------------------------------------------- the trajectory's one reason
def test_a_non_finite_result_is_told_once_even_with_divergence_switched_off():
    crit = Criteria(symptoms=("not_settled", "stuck", "limit_cycle"), max_settling_time=0.5)
    row = _row(final_error=np.inf, diverged=False, limit_cycle=True, settling_time=np.nan, stuck=True)
    assert crit.reasons(row) == [["no finite result (the simulation blew up)"]]
    assert crit.failed(row).tolist() == [True]


def test_not_settled_by_the_end_or_within_the_horizon():
    row = _row(settling_time=np.nan, entry_time=np.nan, final_error=0.1, at_rest=False)
    assert Criteria().reasons(row) == [["not in its 0.02 rad window for good by the end"]]
    assert Criteria().reasons(row, horizon=30.0) == [["not in its 0.02 rad window for good within 30 s"]]
    # not_settled switched off: the same row passes
    assert Criteria(symptoms=("stuck",)).reasons(row) == [[]]
    assert not Criteria(symptoms=("stuck",)).failed(row)[0]


def test_an_unsettled_move_is_not_also_called_slow_or_growing():
    row = _row(settling_time=np.nan, entry_time=np.nan, final_error=0.1, at_rest=False, growing=True)
    crit = Criteria(symptoms=("not_settled", "growing"), max_settling_time=0.5)
    assert crit.reasons(row) == [["not in its 0.02 rad window for good by the end"]]


def test_growing_fails_only_when_switched_on_and_says_so():
    row = _row(growing=True)
    assert Criteria().reasons(row) == [[]] and not Criteria().failed(row)[0]
    on = Criteria(symptoms=SYMPTOMS)
    assert on.reasons(row) == [["the error grows at the end of the horizon"]]
    assert on.failed(row).tolist() == [True]


# ----------------------------------------------------------------------------- bounds: inclusive, each its words
def test_a_settling_time_equal_to_the_limit_passes():
    crit = Criteria(max_settling_time=0.5)
    assert crit.reasons(_row(settling_time=0.5)) == [[]]
    assert crit.reasons(_row(settling_time=0.5001, entry_time=0.5001)) == [["settles in 0.5 s > 0.5 s"]]


def test_entering_the_window_exactly_at_the_limit_then_leaving_is_stick_slip():
    crit = Criteria(max_settling_time=0.5)
    why = crit.reasons(_row(settling_time=0.9, entry_time=0.5))
    assert why == [["reaches its 0.02 rad window at 0.5 s but leaves it again (stick-slip around the target): "
                    "in it for good from 0.9 s > 0.5 s"]]


def test_the_final_error_bound_is_inclusive_and_names_a_stuck_or_moving_end():
    crit = Criteria(symptoms=(), max_final_error=1e-3)
    assert crit.reasons(_row(final_error=1e-3)) == [[]]
    assert crit.reasons(_row(final_error=-2e-3, at_rest=True)) == [["stuck -2.00e-03 rad beyond 0.001"]]
    assert crit.reasons(_row(final_error=2e-3, at_rest=False)) == [["final error 2.00e-03 rad beyond 0.001"]]
    # a diverged move is told as such, not also by its final error
    assert Criteria(max_final_error=1e-3).reasons(_row(final_error=5.0, diverged=True)) == [
        ["diverges (unstable loop)"]]


def test_the_torque_and_overshoot_bounds_are_inclusive():
    crit = Criteria(symptoms=(), max_torque=2.0, max_overshoot=20.0)
    assert crit.reasons(_row(max_torque=2.0, overshoot=20.0)) == [[]]
    assert crit.reasons(_row(max_torque=2.5, overshoot=25.0)) == [["|tau| reaches 2.5 > 2 N m",
                                                                    "overshoot 25 % > 20 %"]]


def test_the_sensitivity_bound_allows_a_tenth_of_a_percent():
    crit = Criteria(symptoms=(), max_sensitivity=1000.0)
    rows = {k: [v] * 4 for k, v in _row().items()}
    rows["ms"] = [1000.5, 1000.9, 1002.0, 1500.0]  # 0.05 %, 0.09 %, 0.2 %, 50 % above
    assert crit.failed(rows).tolist() == [False, False, True, True]
    assert crit.reasons(rows)[3] == ["sensitivity peak Ms 1.5e+03 > 1000"]
    rows["J"] = [0.026] * 4
    assert crit.reasons(rows)[2] == ["sensitivity peak Ms 1e+03 > 1000 at J=0.026"]


def test_chatter_bound_is_inclusive_and_a_never_settled_nan_is_left_to_the_other_rules():
    crit = Criteria(symptoms=(), max_chatter=2.0)
    rows = {k: [v] * 3 for k, v in _row().items()}
    rows["chatter"] = [2.0, 80.0, np.nan]
    assert crit.failed(rows).tolist() == [False, True, False]
    assert crit.reasons(rows)[1] == ["torque chatters after settling: 80 sign changes/s > 2"]
    rows["torque_rms"] = [0.1, 0.5, np.nan]
    assert crit.reasons(rows)[1] == ["torque chatters after settling: 80 sign changes/s > 2 (RMS 0.5 N m)"]


def test_reason_counts_takes_the_words_of_the_first_reason_only():
    from frictune.verification.verdict import reason_counts

    # a first reason with no number, parenthesis or colon ends at its ";"
    rows = ["the error grows at the end of the horizon; settles in 0.9 s > 0.5 s",
            "the error grows at the end of the horizon"]
    assert reason_counts(rows) == "2 the error grows at the end of the horizon"
    # the words are stripped of spaces and commas up to the first number
    assert reason_counts(["overshoot, 30 % > 20 %", "overshoot 25 % > 20 %"]) == "2 overshoot"
