"""Linear stability certificate over an inertia interval (issue 13, point 2): time per call.

The tuner certifies every design it verifies, continuous and (for a drive) sampled, so a
call must stay cheap: target under 20 ms per loop. Peer, measured in the same run: the
brute-force check a user would write, eigenvalues of the loop matrix on 10,000 inertias
(vectorised numpy), which is not a certificate (it can miss an unstable window between
grid points) but is the cheapest honest alternative.

Cases: Table 1 plant, J in [0.013, 0.052], the tuned gains of bench_sampled (both schemes),
continuous, sampled at 1 kHz, and sampled with a one-sample delay and a 200 Hz velocity
filter; then 40 random designs per loop (median and worst).

Run: python benchmarks/bench_certificate.py
"""

from __future__ import annotations

import time

import numpy as np

from frictune.verification.certificate import _margin, certify, sampled_matrix
from frictune.model.friction import TABLE1_J, Friction
from frictune.model.sampling import Sampling, linear_matrix
from frictune.model.schemes import Indri, Mallon, Plant

TARGET_MS = 20.0
INTERVAL = (0.013, 0.052)
LOOPS = {"continuous": None, "sampled": Sampling(1e-3), "delay+filter": Sampling(1e-3, delay=1, velocity_filter=200.0)}


def brute_force(sch, f, sampling, n=10_000) -> bool:
    J = np.geomspace(*INTERVAL, n)
    if sampling is None:
        A = linear_matrix(sch, Plant(J, f))
        M = np.moveaxis(np.array([np.broadcast_arrays(*row, J)[:-1] for row in A], float), -1, 0)
    else:
        M = sampled_matrix(sch, f, J, sampling)
    return bool(np.all(_margin(np.linalg.eigvals(M), "continuous" if sampling is None else "sampled") > 0))


def best_ms(fn, repeat=5) -> tuple[float, float]:
    """Best wall and best CPU time [ms] (CPU time shows the cost on a shared machine)."""
    wall = cpu = np.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return wall * 1e3, cpu * 1e3


def main() -> None:
    f = Friction.preset("table1")
    schemes = {"indri": Indri(82.9, 15.1, 52.4, Jhat=TABLE1_J),
               "mallon": Mallon(2.37, 0.306, 585.0, Jhat=TABLE1_J, bhat=0.0809, model_friction=f)}
    certify(schemes["indri"], f, INTERVAL)  # imports and first-call set-up out of the timing
    print(f"certify vs brute force (10,000 J), Table 1, J in {list(INTERVAL)}; target < {TARGET_MS:g} ms per loop")
    print(f"{'scheme':7} {'loop':13} {'certify [ms]':>12} {'(CPU)':>6} {'brute [ms]':>10} {'(CPU)':>6} {'ratio':>6} "
          f"{'verdict':>8}  target")
    for name, sch in schemes.items():
        for loop, s in LOOPS.items():
            tc, cc = best_ms(lambda: certify(sch, f, INTERVAL, sampling=s))
            tb, cb = best_ms(lambda: brute_force(sch, f, s), repeat=3)
            ok = certify(sch, f, INTERVAL, sampling=s).linear_stable
            assert ok == brute_force(sch, f, s)
            print(f"{name:7} {loop:13} {tc:12.2f} {cc:6.2f} {tb:10.2f} {cb:6.2f} {tc / tb:6.2f} {str(ok):>8}  "
                  f"{'met' if tc < TARGET_MS else 'MISSED'}")
    rng = np.random.default_rng(0)
    print("\n40 random designs per loop (log-uniform gains around the stability boundary)")
    print(f"{'loop':13} {'median [ms]':>11} {'worst [ms]':>10} {'CPU median':>10} {'unstable':>8}")
    for loop, s in LOOPS.items():
        times, cpu, bad = [], [], 0
        for k in range(40):
            w = float(np.exp(rng.uniform(np.log(5), np.log(300))))
            sch = (Indri(w * w, 2 * w * float(np.exp(rng.uniform(np.log(0.01), 0))), w * float(np.exp(rng.uniform(-1.6, 2.3))),
                         Jhat=TABLE1_J) if k % 2 else
                   Mallon(TABLE1_J * w * w, TABLE1_J * w * float(np.exp(rng.uniform(-3, 0.7))), w * float(np.exp(rng.uniform(-0.7, 3))),
                          Jhat=TABLE1_J, bhat=0.0809, model_friction=f))
            t0, c0 = time.perf_counter(), time.process_time()
            bad += not certify(sch, f, INTERVAL, sampling=s).linear_stable
            times.append((time.perf_counter() - t0) * 1e3)
            cpu.append((time.process_time() - c0) * 1e3)
        print(f"{loop:13} {np.median(times):11.2f} {max(times):10.2f} {np.median(cpu):10.2f} {bad:8d}")


if __name__ == "__main__":
    main()
