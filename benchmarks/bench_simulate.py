"""Throughput of the simulators: scenario-steps per second.

Vectorised batch simulator on 1,000 and 10,000 scenarios (2 s horizon, 1 kHz: 2,000 steps
each; inertias spread over [0.5, 2] x 0.026), both schemes; and the event-driven exact
simulator on single runs (its compiled engine; steps are adaptive: reported per simulated
1 kHz sample so the figures compare). Target: >= 5 million scenario-steps/s for the batch
simulator. The event-driven engines before/after, with compile and load costs:
benchmarks/bench_exact.py.

Run: python benchmarks/bench_simulate.py
"""

from __future__ import annotations

import time

import numpy as np

from frictune.simulation.batch import simulate_batch
from frictune.model.friction import Friction
from frictune.model.schemes import Indri, Mallon, Plant
from frictune.simulation.simulate import simulate

TARGET = 5e6


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    f = Friction.preset("table1")
    horizon, dt = 2.0, 1e-3
    steps = int(horizon / dt)
    schemes = {"mallon": lambda: Mallon(0.4, 0.02, 150.0, Jhat=0.026), "indri": lambda: Indri(900.0, 60.0, 50.0, Jhat=0.026)}
    print(f"{'simulator':12} {'scheme':7} {'scenarios':>9} {'time [s]':>9} {'Msteps/s':>9} {'vs target':>9}")
    for name, mk in schemes.items():
        for n in (1000, 10000):
            plant = Plant(np.linspace(0.5, 2.0, n) * 0.026, f)
            el = best_of(lambda: simulate_batch(mk(), plant, qr=1.0, horizon=horizon, dt=dt), repeat=3 if n < 5000 else 2)
            rate = n * steps / el
            print(f"{'batch':12} {name:7} {n:9d} {el:9.3f} {rate / 1e6:9.2f} {rate / TARGET:8.2f}x")
        runs = 5
        simulate(mk(), Plant(0.026, f), horizon=0.01)  # compile or load the engine before timing
        el = best_of(lambda: [simulate(mk(), Plant(0.026 * (0.5 + 1.5 * i / (runs - 1)), f), qr=1.0, horizon=horizon)
                              for i in range(runs)], repeat=1)
        rate = runs * steps / el
        print(f"{'event-driven':12} {name:7} {runs:9d} {el:9.3f} {rate / 1e6:9.4f} {rate / TARGET:8.4f}x")


if __name__ == "__main__":
    main()
