"""What Indri's PID can reach on an axis with a first resonance and more delay (issue 23).

Run: ``python benchmarks/bench_reach.py [--resonance 100Hz] [--delay 2] [--top 12]``

The question a failed ``tune --resonance 100Hz --delay 2`` leaves: is it the tuner, or the
structure? A second method, apart from the NLP: for each shape of the gains
(``Kp = a Kv^2``, ``mu = b Kv``; a on 6 and b on 6 geometric points, a 0.05-1, b 0.1-3) the
largest bandwidth ``Kv`` (60 geometric points, 1-1000 rad/s) that keeps ``Ms <= 2`` of the sampled two-mass
loop (1 kHz, 16-bit encoder, the given delay; zeta 0.05, load/motor 1, encoder on the
motor) at every one of the 5 inertias of J 0.013-0.052 (Jhat 0.026): the fastest design of
that shape the spec allows (the good designs sit on that edge; a coarse grid of gains misses
them). The ``--top`` fastest (largest ``Kp mu``, the integral action that breaks a small
move's stick) run the default moves (1, 0.1, 0.01, 0.001 rad) at J 0.013, 0.026, 0.052
over 30 s in the batch simulator on the two-mass axis with Table 1 friction. It prints the
designs and the slowest settling time per move into the in-position window ``max(2 % of
the move, 2 counts)`` (``inf``: never within 30 s), and the time taken. With ``--delay 0``
it should find designs like the tuner's (which settle every move): the method's check.
"""

from __future__ import annotations

import argparse
import itertools
import math
import time

import numpy as np

COUNT = 2 * math.pi / 65536
MOVES = (1.0, 0.1, 0.01, 0.001)
#: the bandwidths scanned per shape [rad/s]
KV = np.geomspace(1.0, 1000.0, 60)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resonance", default="100Hz")
    ap.add_argument("--delay", type=int, default=2, help="computation delay [samples] (the CLI default is 0)")
    ap.add_argument("--top", type=int, default=12)
    a = ap.parse_args()
    from frictune.model.frequency import peak_sensitivity
    from frictune.model.friction import Friction
    from frictune.model.resonance import Resonance
    from frictune.model.sampling import Sampling
    from frictune.model.schemes import Indri, Plant
    from frictune.simulation.batch import simulate_batch

    fr = Friction.preset("table1")
    S = Sampling(1e-3, counts=65536, delay=a.delay)
    R = Resonance.parse(a.resonance)
    inertias = np.geomspace(0.013, 0.052, 5)
    t0 = time.perf_counter()

    def ms_of(Kp, Kv, mu):
        sch = Indri(Kp=Kp, Kv=Kv, mu=mu, Jhat=0.026)
        return max(peak_sensitivity(sch.for_plant(Plant(J, fr)), Plant(J, fr), S, resonance=R)[0] for J in inertias)

    kept = []
    for ka, kb in itertools.product(np.geomspace(0.05, 1.0, 6), np.geomspace(0.1, 3.0, 6)):
        # Ms is not monotone in the bandwidth on a resonant axis (a crossover near the
        # antiresonance is worse than one above it): scan, keep the fastest that holds
        ok = [(ka * kv * kv, kv, kb * kv, m) for kv in KV for m in [ms_of(ka * kv * kv, kv, kb * kv)] if m <= 2.0]
        if ok:
            kept.append(max(ok, key=lambda k: k[1]))
    t_sweep = time.perf_counter() - t0
    print(f"{len(kept)} of 36 shapes have a design with Ms <= 2 at every inertia ({R.describe()}, delay {a.delay}); "
          f"largest Kv {max(k[1] for k in kept):.4g} rad/s" if kept else "no design keeps Ms <= 2")
    kept.sort(key=lambda k: -k[0] * k[2])
    J, Q = (x.ravel() for x in np.meshgrid([0.013, 0.026, 0.052], MOVES))
    W = np.maximum(0.02 * Q, 2 * COUNT)
    print(f"{'Kp':>8} {'Kv':>7} {'mu':>7} {'Ms':>5}  " + "  ".join(f"{m:>8g} rad" for m in MOVES))
    best = {m: math.inf for m in MOVES}
    for Kp, Kv, mu, ms in kept[: a.top]:
        n = J.size
        sch = Indri(Kp=np.full(n, Kp), Kv=np.full(n, Kv), mu=np.full(n, mu), Jhat=0.026)
        res = simulate_batch(sch, Plant(J, fr), qr=Q, horizon=30.0, dt=2e-4, sampling=S, resonance=R, dt_out=1e-3)
        st = res.metrics(band=W, stuck_tol=W).settling_time.to_numpy(float)
        st = np.where(np.isnan(st), np.inf, st)
        worst = {m: float(np.max(st[Q == m])) for m in MOVES}
        for m in MOVES:
            best[m] = min(best[m], worst[m])
        print(f"{Kp:8.4g} {Kv:7.4g} {mu:7.4g} {ms:5.3g}  " + "  ".join(f"{worst[m]:10.3g} s" for m in MOVES))
    print("best slowest settling per move over these designs: "
          + ", ".join(f"{m:g} rad: {best[m]:.3g} s" for m in MOVES))
    print(f"sweep {t_sweep:.1f} s, total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
