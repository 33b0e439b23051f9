"""Step-response metrics (:mod:`frictune.simulation.metrics`) on hand-made trajectories whose
values follow from the module's definitions by hand: settling and entry times, overshoot,
the trapezoidal integrals, rest, stuck, divergence, the fast and the slow limit cycle, the
torque after settling. Grids are dyadic (exact in floats) so that a bound can be hit exactly
and the inclusive side of each definition is tested. Every case is a batch of rows with
different values, so a metric taken over the whole batch instead of per row is seen.
Written against the survivors of a mutation run (docs/performance.md, "mutation testing")."""

import warnings

import numpy as np
import pytest

from frictune.simulation.metrics import METRIC_NAMES, Metrics, metrics_of, step_metrics

# t0 = 1 (not 0: times are measured from the first sample), dt = 1/4, horizon T = 2
T9 = 1.0 + 0.25 * np.arange(9)


def _run(e, qr, q0, v=None, tau=None, t=T9, **kw):
    """Metrics of rows with error ``e`` (q = qr + e) about targets ``qr`` from ``q0``."""
    e = np.atleast_2d(np.asarray(e, float))
    qr = np.asarray(qr, float)
    q = qr.reshape(-1, 1) + e if qr.ndim else qr + e
    v = np.ones_like(e) if v is None else np.atleast_2d(np.asarray(v, float))
    tau = np.ones_like(e) if tau is None else np.atleast_2d(np.asarray(tau, float))
    return step_metrics(t, q, v, tau, qr, q0, **kw)


# ----------------------------------------------------------------------------- settling, overshoot, integrals
def test_settling_entry_overshoot_final_error_and_integrals_by_hand():
    e = [[-1.0, -0.5, 0.25, 0.01, 0.03, 0.01, 0.0, 0.0, 0.0],        # enters at 0.75, leaves, in for good at 1.25
         [0.5, 0.25, -0.05, 0.005, 0.02, 0.02, 0.02, 0.02, 0.02],    # step -0.5 (band 0.01): enters, never settles
         [0.03125, -0.03125, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],     # step 2 (band 0.04): inside from the start
         [-1.0, -0.75, -0.5, -0.25, -0.125, -0.0625, 0.0625, 0.03125, 0.0]]  # in its band at the last sample only
    qr, q0 = np.array([1.0, 0.0, 2.0, 1.0]), np.array([0.0, 0.5, 0.0, 0.0])
    tau = np.array([[3.0, -1.0] + [0.0] * 7, [-2.0] + [0.5] * 8, [0.25] * 9, [-4.0] + [0.0] * 8])
    m = _run(e, qr, q0, tau=tau)
    assert m["band"].tolist() == [0.02, 0.01, 0.04, 0.02]
    st = m["settling_time"]
    assert st[0] == 1.25 and np.isnan(st[1]) and st[2] == 0.0 and st[3] == 2.0
    assert m["entry_time"].tolist() == [0.75, 0.75, 0.0, 2.0]
    # overshoot in % of |step|: 0.25 of 1; 0.05 past -0.5 of 0.5; 0.03125 of 2; 0.0625 of 1
    assert m["overshoot"] == pytest.approx([25.0, 10.0, 1.5625, 6.25], rel=1e-12)
    assert m["final_error"] == pytest.approx([0.0, 0.02, 0.0, 0.0], abs=1e-15)
    assert m["max_torque"].tolist() == [3.0, 2.0, 0.25, 4.0]
    # trapezoidal ISE and ITAE, dt = 1/4: dt (y0/2 + y1 + ... + y7 + y8/2), t measured from t0
    ise = [0.25 * (0.5 + 0.25 + 0.0625 + 1e-4 + 9e-4 + 1e-4),
           0.25 * (0.125 + 0.0625 + 0.0025 + 2.5e-5 + 4 * 4e-4 + 2e-4),
           0.25 * (0.5 * 0.03125**2 + 0.03125**2),
           0.25 * (0.5 + 0.5625 + 0.25 + 0.0625 + 0.015625 + 0.00390625 + 0.00390625 + 0.0009765625)]
    itae = [0.25 * (0.125 + 0.125 + 0.0075 + 0.03 + 0.0125),
            0.25 * (0.0625 + 0.025 + 0.00375 + 0.02 + 0.025 + 0.03 + 0.035 + 0.02),
            0.25 * (0.25 * 0.03125),
            0.25 * (0.1875 + 0.25 + 0.1875 + 0.125 + 0.078125 + 0.09375 + 0.0546875)]
    assert m["ise"] == pytest.approx(ise, rel=1e-12)
    assert m["itae"] == pytest.approx(itae, rel=1e-12)


def test_a_zero_step_has_no_overshoot_and_the_band_is_inclusive():
    e = [[0.0, 0.03125, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],   # exactly on its band at 0.25: inside
         [0.5, 0.0625, 0.03125, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # q0 == qr: no step, no overshoot
         [-0.5] * 9]                                             # never in its band: no entry
    m = _run(e, np.array([1.0, 3.0, 1.0]), np.array([0.0, 3.0, 0.0]), band=0.03125)
    assert m["band"].tolist() == [0.03125] * 3
    assert m["settling_time"][:2].tolist() == [0.0, 0.5] and m["entry_time"][:2].tolist() == [0.0, 0.5]
    assert np.isnan(m["settling_time"][2]) and np.isnan(m["entry_time"][2])
    assert m["overshoot"].tolist() == [3.125, 0.0, 0.0]


def test_metric_names_are_the_keys_and_metrics_of_reads_row_i():
    e = [[-1.0, -0.5, 0.25, 0.01, 0.03, 0.01, 0.0, 0.0, 0.0],
         [0.5, 0.25, -0.05, 0.005, 0.02, 0.02, 0.02, 0.02, 0.02]]
    m = _run(e, np.array([1.0, 0.0]), np.array([0.0, 0.5]))
    assert set(m) == set(METRIC_NAMES) | {"band"}
    row = metrics_of(m, 1)
    assert row.settling_time is None and row.band == 0.01 and row.final_error == pytest.approx(0.02)
    assert row.overshoot == pytest.approx(10.0) and row.entry_time == 0.75
    for i in (0, 1):
        row = metrics_of(m, i)
        for k in METRIC_NAMES:
            if k != "settling_time":
                assert getattr(row, k) == pytest.approx(m[k][i], nan_ok=True), (i, k)
    first = metrics_of(m)
    assert first.settling_time == 1.25 and first.to_dict()["settling_time"] == 1.25
    assert set(first.to_dict()) == set(METRIC_NAMES) | {"band"}
    assert isinstance(first.at_rest, bool) and isinstance(first.ise, float)


def test_the_metrics_card_reads_in_words():
    m = Metrics(settling_time=0.25, overshoot=12.5, final_error=-1e-3, max_torque=2.5, ise=0.5, itae=0.125,
                at_rest=True, stuck=False, limit_cycle=False, diverged=False, band=0.02, chatter=4.0,
                torque_rms=0.75)
    assert str(m).splitlines() == [
        "settling time      0.25 s (band 0.02 rad)",
        "overshoot          12.5 %",
        "final error        -1.000e-03 rad",
        "max |tau|          2.5 N m",
        "ISE                5.0000e-01 rad^2 s",
        "ITAE               1.2500e-01 rad s^2",
        "at rest at end     True",
        "stuck with error   False",
        "limit cycle        False",
        "diverged           False",
        "chatter            4 sign changes/s after settling",
        "torque RMS         0.75 N m after settling"]
    never = Metrics(None, 0.0, 0.5, 1.0, 1.0, 1.0, False, False, False, False, 0.02)
    assert str(never).splitlines()[0] == "settling time      never (within horizon) (band 0.02 rad)"


# ----------------------------------------------------------------------------- rest, stuck, divergence
def test_rest_window_stuck_and_divergence():
    """rest_window 1/8 of T = 2 s: the last 0.25 s, i.e. the samples at 2.75 s and 3 s."""
    moving = [1.0] * 7
    v = [moving + [0.0, 0.0],                 # at rest over the window
         moving[:6] + [0.0, 1.0, 0.0],        # still moving at the window's first sample
         moving + [0.0, 0.0],                 # at rest exactly on the stuck tolerance
         moving + [0.0, 0.0],                 # at rest after diverging (|e| 5.25 > 10 |step|)
         moving + [0.0, 0.0],                 # |e| reaches exactly 10 |step|: not diverged
         moving + [0.0, 0.0]]                 # NaN: diverged
    tol = 2.0**-10
    e = np.zeros((6, 9))
    e[:, 0] = -0.5
    e[0, -2:] = e[1, -2:] = 2 * tol
    e[2, -2:] = tol
    e[3, 3], e[3, -2:] = 5.25, 1.0
    e[4, 3], e[4, -2:] = 5.0, 1.0
    e[5, 3], e[5, -2:] = np.nan, 1.0
    m = _run(e, 0.5, 0.0, v=v, stuck_tol=tol, rest_window=0.125)
    assert m["at_rest"].tolist() == [True, False, True, False, True, False]
    assert m["stuck"].tolist() == [True, False, False, False, True, False]
    assert m["diverged"].tolist() == [False, False, False, True, False, True]
    assert m["limit_cycle"].tolist() == [False] * 6
    rest, blown = metrics_of(m, 0), metrics_of(m, 3)
    assert rest.at_rest is True and rest.stuck is True and blown.diverged is True


def test_a_diverged_run_is_flagged_without_a_warning():
    # inf - inf (the tail's peak-to-peak) and 0 * inf would warn "invalid value"
    e = np.array([[-1.0, 0.5] + [np.inf] * 7, [-1.0, 0.5, np.nan] + [np.inf] * 6, [-1.0] + [0.0] * 8])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = _run(e, 1.0, 0.0, tau=np.where(np.isfinite(e), 1.0, np.nan))
    assert m["diverged"].tolist() == [True, True, False]


def test_default_stuck_tolerance_is_a_ten_thousandth_of_the_step():
    v = [[1.0] * 6 + [0.0] * 3] * 2
    e = np.zeros((2, 9))
    e[:, 0] = -0.5
    e[0, -3:], e[1, -3:] = 1e-4, 2e-5  # step 0.5: tolerance 5e-5
    m = _run(e, 0.5, 0.0, v=v)
    assert m["stuck"].tolist() == [True, False] and m["at_rest"].tolist() == [True, True]


# ----------------------------------------------------------------------------- the fast limit cycle (tail)
T257 = np.arange(257) / 64.0  # 0 .. 4 s; tail 0.4: t >= 2.4 (from 2.40625), halves split at 3.203125


def _tail_rows():
    t = T257
    half = 3.203125
    s, c = np.sin(4 * np.pi * t), np.cos(4 * np.pi * t)
    a = 2.0**-7
    rows = {
        "sustained": (a * s, c),
        "decays below half": (np.where(t < half, a, 0.96875 * a / 2) * s, c),
        "keeps exactly half": (np.where(t < half, a, a / 2) * s, c),
        "two reversals": None, "one reversal": None,
        "creep": (a * (t - 2.0), np.ones_like(t)),
        "final stick": (np.where(t < 1.0, t - 1.0, a), np.where(t < 1.0, 1.0, 0.0)),
        "on the tolerance": (np.where(t < half, 2.0**-11, 2.0**-11) * np.sign(s), c),
    }
    # a triangle in the tail: up until 2.8, down until 3.6, up again: two reversals
    tri = np.interp(t, [0.0, 2.8, 3.6, 4.0], [-a, a, -a, 0.0])
    rows["two reversals"] = (tri, np.gradient(tri, t))
    one = np.interp(t, [0.0, 3.0, 4.0], [-a, a, 0.0])
    rows["one reversal"] = (one, np.gradient(one, t))
    return rows


def test_limit_cycle_in_the_tail_reverses_twice_exceeds_the_tolerance_and_does_not_decay():
    rows = _tail_rows()
    e = np.array([r[0] for r in rows.values()])
    v = np.array([r[1] for r in rows.values()])
    tol = np.full(len(rows), 1e-4)
    tol[list(rows).index("on the tolerance")] = 2.0**-10  # its peak-to-peak is exactly the tolerance
    m = step_metrics(T257, e, v, np.zeros_like(e), 0.0, -1.0, stuck_tol=tol)
    got = dict(zip(rows, m["limit_cycle"].tolist()))
    assert got == {"sustained": True, "decays below half": False, "keeps exactly half": True,
                   "two reversals": True, "one reversal": False, "creep": False, "final stick": False,
                   "on the tolerance": False}
    assert not m["diverged"].any()
    assert metrics_of(m, 0).limit_cycle is True


def test_a_run_kept_only_up_to_its_rest_is_judged_on_its_whole_tail():
    """Two samples: the tail holds one, so neither half is empty-handed."""
    t = np.array([0.0, 1.0])
    m = step_metrics(t, np.array([[0.0, 1.0], [0.0, 0.5]]), np.zeros((2, 2)), np.zeros((2, 2)), 1.0, 0.0)
    assert m["limit_cycle"].tolist() == [False, False] and m["stuck"].tolist() == [False, True]


# ----------------------------------------------------------------------------- the slow limit cycle (rests)
def _rests(plan, n, dt=0.25):
    """Error and velocity of a run of ``n`` samples from ``plan``, after a start at rest at
    e = -1 (the rest at the start is no hunting): ("rest", e, k) holds e with v = 0 for k
    samples; ("move", k) goes linearly to the next entry's e over k samples (v != 0)."""
    e, v = [], []
    for k, step in enumerate(plan):
        if step[0] == "rest":
            e += [step[1]] * step[2]
            v += [0.0] * step[2]
        else:
            a, b = (e[-1] if e else -1.0), next(s[1] for s in plan[k + 1:] if s[0] == "rest")
            m = step[1]
            e += list(a + (b - a) * np.arange(1, m + 1) / (m + 1))
            v += [(b - a) / ((m + 1) * dt)] * m
    pad = n - len(e)
    assert pad >= 2
    return np.r_[[-1.0] * pad, e], np.r_[[0.0] * pad, v]


def _slow_rows(n):
    h = 0.125
    plans = {
        # two rests, then a single v = 0 sample on the first side: no third rest
        "two rests": [("move", 2), ("rest", h, 6), ("move", 2), ("rest", -h, 6), ("move", 4), ("rest", 0.5, 1)],
        # rests on alternating sides, the moves between them one sample long
        "hunts": [("move", 3), ("rest", h, 8), ("move", 1), ("rest", -h, 8), ("move", 1), ("rest", h, 8)],
        "decays": [("move", 2), ("rest", h, 4), ("move", 2), ("rest", -h, 4), ("move", 2), ("rest", h, 4),
                   ("move", 2), ("rest", -0.05, 4), ("move", 2), ("rest", 0.05, 4)],
        "keeps half": [("move", 2), ("rest", h, 4), ("move", 2), ("rest", -h, 4), ("move", 2),
                       ("rest", h / 2, 4), ("move", 2), ("rest", -h / 2, 4)],
        # the last sample in position, exactly on the tolerance (a single v = 0 sample is no
        # rest), the one before not
        "ends in position": [("move", 2), ("rest", h, 6), ("move", 2), ("rest", -h, 6), ("move", 2),
                             ("rest", h, 6), ("move", 3), ("rest", 1e-3, 1)],
        "last rest two samples": [("move", 2), ("rest", h, 6), ("move", 2), ("rest", -h, 6), ("move", 2),
                                  ("rest", h, 2)],
        "a far stop, then hunting": [("move", 2), ("rest", 1.0, 4), ("move", 2), ("rest", h, 4), ("move", 2),
                                     ("rest", -h, 4), ("move", 2), ("rest", h, 4)],
        "a bigger middle rest": [("move", 2), ("rest", h / 2, 4), ("move", 2), ("rest", -h / 2, 4), ("move", 2),
                                 ("rest", 0.5, 4), ("move", 2), ("rest", -h / 2, 4), ("move", 2),
                                 ("rest", h / 2, 4)],
    }
    rows = {"never stops": (np.linspace(-1.0, 0.5, n), np.full(n, 1.5 / ((n - 1) * 0.25)))}
    rows.update({name: _rests(plan, n) for name, plan in plans.items()})
    return rows


def test_slow_hunting_alternating_rests_that_do_not_decay():
    n = 64
    rows = _slow_rows(n)
    e = np.array([r[0] for r in rows.values()])
    v = np.array([r[1] for r in rows.values()])
    t = 0.25 * np.arange(n)
    m = step_metrics(t, e, v, np.zeros_like(e), 0.0, -1.0, stuck_tol=1e-3, tail=0.05)
    got = dict(zip(rows, m["limit_cycle"].tolist()))
    assert got == {"never stops": False, "two rests": False, "hunts": True, "decays": False, "keeps half": True, "ends in position": False,
                   "last rest two samples": True, "a far stop, then hunting": True,
                   "a bigger middle rest": True}


# ----------------------------------------------------------------------------- torque after settling
def test_chatter_and_rms_windows_by_hand():
    """stuck_tol 1/64, band 2 % of 1: row 0 in position from 1.25 s on (one reversal in
    0.75 s; RMS of the held 0.5 over the window 0.5, not the last sample's 0.75); row 1 settles into the band at 0.5 s but
    never into position (window from 0.5 s: 6 reversals of a -0.25/+0.25 torque); row 2 in
    position at the last sample only (a zero window: no chatter, RMS |tau| there); row 3
    in position from the first sample."""
    tol = 2.0**-6
    e = np.array([[-1.0, -0.5, 0.0, 0.0, 0.03, 2.0**-6, 0.0, 0.0, 0.0],  # exactly on the tolerance at 1.25 s
                  [-1.0, -0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                  [-1.0, -0.5, -0.25, -0.125, -0.0625, 0.05, -0.03, -0.0625, 0.0],
                  [0.0] * 9])
    e[1, 2:] = 9 / 512  # in the 2 % band, outside the 1/64 tolerance, for good from 0.5 s
    e[1, 7] = 0.0  # in position at the sample before the last only: the window still from 0.5 s
    tau = np.array([[9.0, 9.0, 9.0, 9.0, 0.5, -0.5, 0.5, 0.5, 0.75],
                    [9.0, 9.0, -0.25, 0.25, -0.25, 0.25, -0.25, 0.25, -0.25],
                    [9.0, 9.0, 9.0, 9.0, 9.0, 9.0, 9.0, 2.0, -3.0],
                    [-0.5, 0.5, 0.5, 0.5, 0.5, -0.5, 0.5, 0.5, 0.5]])
    m = _run(e, 1.0, 0.0, tau=tau, stuck_tol=tol)
    assert m["settling_time"].tolist() == [1.25, 0.5, 2.0, 0.0]
    assert m["chatter"].tolist() == [1 / 0.75, 6 / 1.5, 0.0, 3 / 2.0]
    assert m["torque_rms"] == pytest.approx([0.5, 0.25, 3.0, 0.5], rel=1e-12)


def test_chatter_counts_a_negative_first_torque_and_ignores_a_torque_floor():
    """Before the window the torque is no sign: a window that starts negative has only its
    own reversals; a torque of 1e-4 N m against a 1000 N m peak has no sign either, the
    sign carries across it (and across an exact zero), and the floor is each run's own."""
    e = np.zeros((4, 9))
    e[:, :2] = [-1.0, -0.5]
    tau = np.array([[1.0, 1.0, -0.5, -0.5, 0.5, 0.5, 0.5, 0.5, 0.5],
                    [1000.0, 1000.0, -0.5, 1e-4, -1e-4, -0.5, -0.5, -0.5, -0.5],
                    [1.0, 1.0, -0.5, 0.0, 0.5, 0.5, 0.5, 0.5, 0.5],      # a reversal across an exact zero
                    [0.01, 0.01] + [-5e-4, 5e-4] * 3 + [-5e-4]])        # small, but its own peak is small
    m = _run(e, 1.0, 0.0, tau=tau, stuck_tol=2.0**-6)
    assert m["settling_time"].tolist() == [0.5] * 4
    assert m["chatter"].tolist() == [1 / 1.5, 0.0, 1 / 1.5, 6 / 1.5]
