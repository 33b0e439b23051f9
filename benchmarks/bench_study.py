"""Throughput of a robustness study on each backend: scenario-steps per second.

A 10,000-sample Monte Carlo study (Indri, hand gains, J uniform over [0.013, 0.052],
Fs/Fc spread +-20 %, 2 s horizon at 1 kHz: 2,000 steps per case, 2e7 scenario-steps),
run in-process, on a local process pool of 1 and 2 workers and on a 2-worker Dask
LocalCluster. Every run writes nothing to disk (the store's cost is measured separately,
with the pool). Reported: wall time of the study (backend already started), start-up time
of the backend, scenario-steps/s, overhead over in-process (time / in-process time - 1)
and whether the target holds: 10,000 two-second 1 kHz simulations in under 10 s.
Results of all backends are checked identical. Best of ``--repeat`` runs each (the pool
row with the CSV store includes starting its pool).

Run: python benchmarks/bench_study.py [--samples N] [--chunk-size C] [--repeat R]
"""

from __future__ import annotations

import argparse
import importlib
import os
import tempfile
import time

import pandas as pd

from frictune.backends import DaskBackend, InProcessBackend, ProcessPoolBackend
from frictune.model.schemes import Indri
from frictune.studies.study import Study

TARGET_S = 10.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--chunk-size", type=int, default=500)
    ap.add_argument("--repeat", type=int, default=2, help="best of this many runs per backend")
    a = ap.parse_args()
    study = Study(Indri(900.0, 60.0, 50.0), [0.013, 0.052], a.samples, friction_spread="0.2",
                  horizon=2.0, dt=1e-3, chunk_size=a.chunk_size, seed=1)
    steps = a.samples * 2000
    print(f"study: {study}\n{steps:.3g} scenario-steps, chunks of {a.chunk_size}, {os.cpu_count()} CPUs\n")
    backends = {
        "in-process": lambda: InProcessBackend(),
        "pool, 1 worker": lambda: ProcessPoolBackend(1),
        "pool, 2 workers": lambda: ProcessPoolBackend(2),
        "dask local, 2 workers": lambda: DaskBackend("local", workers=2, processes=True),
    }
    print(f"{'backend':24} {'start [s]':>9} {'run [s]':>8} {'Msteps/s':>9} {'overhead':>9} {'< 10 s':>7}")
    ref_time, ref_table = None, None
    for name, make in backends.items():
        t0 = time.perf_counter()
        be = make()
        start = time.perf_counter() - t0
        try:
            # start the workers (and import frictune in them) before timing
            if isinstance(be, ProcessPoolBackend):
                list(be.imap_unordered(abs, range(be.workers)))
            elif isinstance(be, DaskBackend):
                be.client.run(importlib.import_module, "frictune.studies.study")
            start = time.perf_counter() - t0
            el = float("inf")
            for _ in range(a.repeat):
                t0 = time.perf_counter()
                table = study.run(backend=be, progress=False).table
                el = min(el, time.perf_counter() - t0)
        finally:
            be.close()
        if ref_time is None:
            ref_time, ref_table = el, table
        same = table.equals(ref_table)
        over = el / ref_time - 1
        print(f"{name:24} {start:9.2f} {el:8.2f} {steps / el / 1e6:9.2f} {100 * over:8.1f}% "
              f"{'yes' if el < TARGET_S else 'NO':>7}{'' if same else '  RESULTS DIFFER'}")
    el = float("inf")
    for _ in range(a.repeat):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            res = study.run(os.path.join(d, "r.csv"), backend="pool", workers=2, progress=False)
            el = min(el, time.perf_counter() - t0)
    print(f"{'pool 2 + CSV store':24} {'':9} {el:8.2f} {steps / el / 1e6:9.2f} "
          f"{100 * (el / ref_time - 1):8.1f}% {'yes' if el < TARGET_S else 'NO':>7}"
          f"{'' if pd.DataFrame.equals(res.table, ref_table) else '  RESULTS DIFFER'}")
    print(f"\nfailure rate: {res.failure_rate()}; load average {os.getloadavg()[0]:.2f} (other processes compete)")


if __name__ == "__main__":
    main()
