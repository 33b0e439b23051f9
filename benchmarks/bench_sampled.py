"""The digital loop (issue 7): sampled-data simulation throughput and tuning time.

1. Batch simulator, 1,000 scenarios (inertias over [0.5, 2] x 0.026), 2 s, plant step
   dt = 0.1 ms: continuous controller against the sampled one (Ts = 1 ms, 65,536
   counts/rev, zero-order hold), both schemes, in scenario-steps per second (plant steps).
   Also the exact event-driven simulator, continuous and sampled, on single runs (per
   simulated 1 ms sample).
2. Tuning time with and without ``--sample-time 0.001 --encoder-counts 65536`` (Table 1,
   [0.5, 2] x 0.026, 3 and 5 inertias, both step directions): the NLP alone (build +
   homotopy, plus any torque back-off re-solve) and the whole ``tune()`` (with the exact
   re-verification: continuous only, or continuous + sampled; no reference comparison).

Run: python benchmarks/bench_sampled.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from frictune.simulation.batch import simulate_batch
from frictune.model.friction import TABLE1_J, Friction
from frictune.model.sampling import Sampling
from frictune.model.schemes import Indri, Mallon, Plant
from frictune.simulation.simulate import simulate
from frictune.tune import tune

from bench_simulate import best_of  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

TS, COUNTS = 1e-3, 65536
SETTLE = {"indri": 0.5, "mallon": 1.0}


def throughput(n: int = 1000) -> None:
    f = Friction.preset("table1")
    horizon, dt = 2.0, 1e-4
    steps = int(round(horizon / dt))
    s = Sampling(TS, counts=COUNTS)
    schemes = {"indri": Indri(82.9, 15.1, 52.4, Jhat=TABLE1_J),
               "mallon": Mallon(2.37, 0.306, 585.0, Jhat=TABLE1_J, bhat=0.0809, model_friction=f)}
    print(f"batch simulator, {n} scenarios x {horizon:g} s, plant step {dt * 1e3:g} ms")
    print(f"{'scheme':7} {'loop':10} {'time [s]':>9} {'M steps/s':>10} {'sampled/continuous':>19}")
    for name, sch in schemes.items():
        plant = Plant(np.geomspace(0.5, 2.0, n) * TABLE1_J, f)
        rates = {}
        for loop, samp in (("continuous", None), ("sampled", s)):
            el = best_of(lambda: simulate_batch(sch, plant, qr=1.0, horizon=horizon, dt=dt, sampling=samp), repeat=2)
            rates[loop] = n * steps / el
            ratio = "" if loop == "continuous" else f"{rates['sampled'] / rates['continuous']:.2f}"
            print(f"{name:7} {loop:10} {el:9.3f} {rates[loop] / 1e6:10.2f} {ratio:>19}")
    print(f"\nevent-driven exact simulator, 1 run x 5 s (per simulated {TS * 1e3:g} ms sample)")
    print(f"{'scheme':7} {'loop':10} {'time [s]':>9} {'k samples/s':>12}")
    for name, sch in schemes.items():
        for loop, samp in (("continuous", None), ("sampled", s)):
            el = best_of(lambda: simulate(sch, Plant(TABLE1_J, f), qr=1.0, horizon=5.0, dt_out=TS, sampling=samp), 1)
            print(f"{name:7} {loop:10} {el:9.3f} {5.0 / TS / el / 1e3:12.2f}")


def tuning(sizes) -> None:
    s = Sampling(TS, counts=COUNTS)
    print(f"\ntuning, Table 1, J over [0.5, 2] x {TABLE1_J}, both directions; sampled: {s.describe()}")
    print(f"{'scheme':7} {'inertias':>8} {'loop':10} {'NLP [s]':>8} {'re-solves':>9} {'tune() [s]':>10} "
          f"{'passed':>6}  gains")
    for scheme in ("indri", "mallon"):
        for n in sizes:
            J = f"{0.5 * TABLE1_J}:{2 * TABLE1_J}:{n}"
            for loop, samp in (("continuous", None), ("sampled", s)):
                t0 = time.perf_counter()
                res = tune(scheme, "table1", J, settle=SETTLE[scheme], Jhat=TABLE1_J, compare=False, sampling=samp)
                total = time.perf_counter() - t0
                resolves = len({st["backoff"] for st in res.nlp.stages if st.get("backoff", 1.0) != 1.0})
                gains = ", ".join(f"{k}={v:.4g}" for k, v in res.gains.items())
                print(f"{scheme:7} {n:8d} {loop:10} {res.seconds['tune']:8.2f} {resolves:9d} {total:10.2f} "
                      f"{str(res.passed):>6}  {gains}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 inertias only, 200 batch scenarios")
    a = ap.parse_args()
    throughput(200 if a.quick else 1000)
    tuning((3,) if a.quick else (3, 5))


if __name__ == "__main__":
    main()
