"""Throughput of the exact event-driven simulator: the scipy/DOP853 reference ("before",
Python callbacks, the implementation verification used until the compiled engine) against
the compiled engine ("after", frictune.simulation.engine), in one run, on the same scenarios.

Both schemes (Mallon 0.4/0.02/150, Indri 900/60/50), the Table 1 plant at J = 0.013,
0.026, 0.052, steps +1 and -1 rad, 5 s each; continuous loop and the drive's sampled loop
(1 kHz, 16-bit encoder). Throughput is simulated 1 kHz samples per second of wall time
(the steps are adaptive, so this is the unit that compares) and output samples per second.
Target: the compiled engine at least 20x the reference. The results of the two engines are
compared in the same run (max |dq|), so the figure times correct work.

Compile and load costs are measured apart, in fresh processes: numba's import, the first
call with an empty cache (compilation) and with the cache on disk (what every later
process pays).

Run: python benchmarks/bench_exact.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from frictune.model.friction import Friction
from frictune.model.sampling import Sampling
from frictune.model.schemes import Indri, Mallon, Plant
from frictune.simulation.simulate import simulate

TARGET = 20.0
HORIZON = 5.0
SCHEMES = {"mallon": Mallon(0.4, 0.02, 150.0, Jhat=0.026), "indri": Indri(900.0, 60.0, 50.0, Jhat=0.026)}
LOOPS = {"continuous": None, "sampled": Sampling(1e-3, counts=65536)}

_FIRST_CALL = """
import time
t0 = time.perf_counter()
import numba
t1 = time.perf_counter()
from frictune.model.schemes import Mallon, table1_plant
from frictune.model.sampling import Sampling
from frictune.simulation.simulate import simulate
import frictune.simulation.engine
t2 = time.perf_counter()
simulate(Mallon(0.4, 0.02, 150.0), table1_plant(), horizon=0.01)
t3 = time.perf_counter()
simulate(Mallon(0.4, 0.02, 150.0), table1_plant(), horizon=0.01, sampling=Sampling(1e-3, counts=65536))
t4 = time.perf_counter()
print(t1 - t0, t3 - t2, t4 - t3)
"""


def first_calls(cache_dir: str) -> list[float]:
    """numba import, first continuous and first sampled call, in a fresh process."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL], capture_output=True, text=True, env=env, check=True)
    return [float(x) for x in out.stdout.split()]


def scenarios():
    f = Friction.preset("table1")
    return [(Plant(J, f), qr) for J in (0.013, 0.026, 0.052) for qr in (1.0, -1.0)]


def run_all(sch, sampling, engine):
    return [simulate(sch, plant, qr=qr, horizon=HORIZON, sampling=sampling, engine=engine) for plant, qr in scenarios()]


def best_of(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    with tempfile.TemporaryDirectory() as cache:
        cold = first_calls(cache)
        warm = first_calls(cache)
    print("compile and load (fresh processes; not inside the throughput figures):")
    print(f"  numba import                      {warm[0]:7.3f} s")
    print(f"  first call, empty cache (compile) {cold[1]:7.3f} s continuous, {cold[2]:7.3f} s sampled")
    print(f"  first call, cache on disk (load)  {warm[1]:7.3f} s continuous, {warm[2]:7.3f} s sampled")
    print()
    for loop in LOOPS.values():  # compile/load in this process before timing
        simulate(SCHEMES["mallon"], scenarios()[0][0], horizon=0.01, sampling=loop)
    n_runs = len(scenarios())
    samples = n_runs * round(HORIZON * 1e3)  # simulated 1 kHz samples
    print(f"{n_runs} runs of {HORIZON:g} s per row ({samples} samples at 1 kHz); throughput in M samples/s")
    head = f"{'scheme':7} {'loop':10} {'before':>8} {'after':>8} {'ratio':>7} {'out/s before':>12} {'out/s after':>11} " \
           f"{'max|dq|':>8}  target {TARGET:g}x"
    print(head)
    for name, sch in SCHEMES.items():
        for loop_name, loop in LOOPS.items():
            t_ref, ref = best_of(lambda: run_all(sch, loop, "reference"), 1)
            t_fast, fast = best_of(lambda: run_all(sch, loop, "compiled"), 5)
            outputs = sum(r.t.size for r in fast)
            dq = max(float(np.max(np.abs(a.q - b.q))) for a, b in zip(fast, ref))
            ratio = t_ref / t_fast
            print(f"{name:7} {loop_name:10} {samples / t_ref / 1e6:8.4f} {samples / t_fast / 1e6:8.3f} {ratio:6.1f}x "
                  f"{outputs / t_ref / 1e6:12.4f} {outputs / t_fast / 1e6:11.3f} {dq:8.1e}  "
                  f"{'met' if ratio >= TARGET else 'NOT MET'}")
    print("max|dq|: largest position difference between the engines [rad]; continuous runs agree to the")
    print("integrator tolerance, sampled runs with a 16-bit encoder until a round-off-sized difference crosses")
    print("a count edge (then both are valid trajectories of a discontinuous loop).")


if __name__ == "__main__":
    main()
