"""The exact verification's scenarios on each backend of frictune.backends.

``frictune.tune.verify`` simulates every scenario with the compiled event-driven engine,
whose kernels release the GIL, on a :class:`~frictune.backends.ThreadBackend`. This script
measures that choice against its peers in the same run: the same verification (Indri and
Mallon with the demo's gains, continuous and sampled loop, 5 tuning inertias and the dense
grid of 20, both directions: 46 runs of 5 s each) with the scenarios mapped serially
(in-process), on 2 threads and on a 2-process pool (started before timing). Reported: the
wall time of ``verify`` (best of ``--repeat``), its ratio to the serial run, and whether
the tables are identical to the serial one. The engine is compiled (or loaded from its
cache) before any timing.

Run: python benchmarks/bench_backends.py [--repeat R] [--workers W]
"""

from __future__ import annotations

import argparse
import importlib
import os
import time

from frictune.backends import InProcessBackend, ProcessPoolBackend, ThreadBackend
from frictune.model.friction import TABLE1_J, Friction
from frictune.model.sampling import Sampling
from frictune.tune import TuneProblem, verify

V = importlib.import_module("frictune.tune.verify")  # the module (``verify`` is also its function)
TABLE1 = Friction.preset("table1")
#: the demo's tuned gains for the 1 kHz, 16-bit drive (tests/test_export.py)
GAINS = {"indri": {"Kp": 76.176, "Kv": 14.436, "mu": 52.128}, "mallon": {"n1": 2.3445, "n2": 0.30565, "L": 585.11}}


def timed(problem, gains, sampling, backend, repeat):
    """Best wall time of ``verify`` with its scenarios mapped on ``backend``, and the table."""
    real = V._simulate_all
    V._simulate_all = lambda jobs, workers: backend.map(V._run, jobs)
    try:
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            v = verify(problem, gains, dense=True, sampling=sampling)
            best = min(best, time.perf_counter() - t0)
    finally:
        V._simulate_all = real
    return best, v.table


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs per backend")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    w = a.workers
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} before the run\n")
    print(f"{'case':28} {'runs':>4} {'serial [s]':>10} {f'{w} threads':>10} {f'{w} processes':>12} "
          f"{'threads/serial':>14} {'processes/serial':>16}")
    for name in ("indri", "mallon"):
        pr = TuneProblem(name, TABLE1, [0.5 * TABLE1_J, TABLE1_J, 2 * TABLE1_J, 1.5 * TABLE1_J, 0.75 * TABLE1_J],
                         verify_horizon=5.0)
        for loop, sampling in (("continuous", None), ("sampled", Sampling(1e-3, counts=65536))):
            verify(pr, GAINS[name], dense=False, sampling=sampling, workers=1)  # compile / load the engine
            backends = {"serial": InProcessBackend(), "threads": ThreadBackend(w), "processes": ProcessPoolBackend(w)}
            try:
                backends["processes"].map(abs, range(w))  # start the workers before timing
                res = {k: timed(pr, GAINS[name], sampling, be, a.repeat) for k, be in backends.items()}
            finally:
                for be in backends.values():
                    be.close()
            ref = res["serial"]
            same = all(t.equals(ref[1]) for _, t in res.values())
            print(f"{name + ', ' + loop:28} {len(ref[1]):4d} {ref[0]:10.3f} {res['threads'][0]:10.3f} "
                  f"{res['processes'][0]:12.3f} {res['threads'][0] / ref[0]:14.2f} "
                  f"{res['processes'][0] / ref[0]:16.2f}{'' if same else '  TABLES DIFFER'}")
    print(f"\nload average {os.getloadavg()[0]:.2f} after the run (other processes compete)")


if __name__ == "__main__":
    main()
