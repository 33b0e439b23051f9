"""One execution module (issue 16): the thread backend keeps the item order whatever the
completion order, every backend's ``map`` does, and the exact verification runs on it with
its behaviour kept (threads, results in job order, a stopped run a failed row)."""

import importlib
import threading

import pandas as pd
import pytest

from frictune.backends import InProcessBackend, ProcessPoolBackend, ThreadBackend, get_backend
from frictune.errors import InputError
from frictune.model.friction import TABLE1_J, Friction
from frictune.model.schemes import Indri
from frictune.studies.study import Study
from frictune.tune import TuneProblem, verify
from frictune.tune.problem import Spec

verify_module = importlib.import_module("frictune.tune.verify")  # the module, not the function

TABLE1 = Friction.preset("table1")
INDRI = Indri(76.176, 14.436, 52.128, Jhat=0.026)


def reversed_finisher(n):
    """``fn(i)`` that cannot finish before ``fn(i + 1)`` has: completion order n-1, ..., 0."""
    done = [threading.Event() for _ in range(n + 1)]
    done[n].set()
    finished = []

    def fn(i):
        assert done[i + 1].wait(10), "the pool does not run the items concurrently"
        finished.append(i)
        done[i].set()
        return 10 * i

    return fn, finished


def test_thread_backend_map_keeps_item_order():
    fn, finished = reversed_finisher(4)
    with ThreadBackend(4) as be:
        assert be.map(fn, range(4)) == [0, 10, 20, 30]
    assert finished == [3, 2, 1, 0]


def test_thread_backend_imap_unordered_yields_in_completion_order():
    # fn(i) may finish only once the consumer has *received* item i + 1, so the only order
    # in which every item can arrive is 3, 2, 1, 0 (an item yielded late would deadlock,
    # caught by the timeout). Gating on fn(i + 1)'s return instead raced with the pool's
    # marking of its future as done.
    received = [threading.Event() for _ in range(5)]
    received[4].set()

    def fn(i):
        assert received[i + 1].wait(10), f"item {i + 1} was not yielded while {i} waited"
        return 10 * i

    with ThreadBackend(4) as be:
        order = []
        for i, r in be.imap_unordered(fn, range(4)):
            order.append((i, r))
            received[i].set()
        assert order == [(3, 30), (2, 20), (1, 10), (0, 0)]
        assert be.map(abs, [-1, 2, -3]) == [1, 2, 3]  # the pool is reused until close()


def test_every_backend_map_keeps_order_and_raises():
    for be in (InProcessBackend(), ThreadBackend(2), ProcessPoolBackend(2)):
        with be:
            assert be.map(abs, [-3, 1, -2, 5, -4]) == [3, 1, 2, 5, 4], be
            with pytest.raises(TypeError):
                be.map(abs, [1, "x"])


def test_get_backend_thread_and_bad_names():
    assert isinstance(get_backend("thread", workers=3), ThreadBackend) and get_backend("thread", 3).workers == 3
    with pytest.raises(InputError, match="thread"):
        get_backend("threads")
    with pytest.raises(InputError, match="--workers"):
        ThreadBackend(-1)


def test_study_on_threads_equals_in_process():
    st = Study(INDRI, inertia=(0.013, 0.052), samples=60, horizon=0.5, chunk_size=20, seed=3)
    a = st.run(backend="inprocess", progress=False).table
    b = st.run(backend="thread", workers=2, progress=False).table
    pd.testing.assert_frame_equal(a, b)


def test_verification_on_threads_equals_serial_and_a_stopped_run_is_a_failed_row(monkeypatch):
    pr = TuneProblem("indri", TABLE1, [0.5 * TABLE1_J, TABLE1_J, 2 * TABLE1_J], spec=Spec(settle=0.5), moves=[1.0])
    gains = INDRI.gains()
    serial = verify(pr, gains, dense=False, workers=1)
    threads = verify(pr, gains, dense=False, workers=2)
    pd.testing.assert_frame_equal(serial.table, threads.table)
    # a run that stops (an accumulation of events it cannot resolve: the simulator says so
    # in its result) becomes its own failed row, the others stay in order
    real = verify_module.simulate

    def stops_at_heavy_J(scheme, plant, **kw):
        res = real(scheme, plant, **kw)
        if float(plant.J) > 1.5 * TABLE1_J and kw["qr"] < 0:
            res.info["stopped"] = "dense switching at t=0.1 s"
        return res

    monkeypatch.setattr(verify_module, "simulate", stops_at_heavy_J)
    v = verify(pr, gains, dense=False, workers=2)
    bad = (v.table.J > 1.5 * TABLE1_J) & (v.table.qr < 0)
    assert bad.sum() == 1 and not v.passed
    assert v.table.reason[bad].iloc[0] == "simulation stopped: dense switching at t=0.1 s"
    keep = ["J", "qr", "settling_time", "final_error", "max_torque", "passed"]
    pd.testing.assert_frame_equal(v.table[~bad][keep], serial.table[~bad][keep])
