"""Time to a verified answer (issue 13): the whole CLI as a user runs it, against a peer.

Run: ``python benchmarks/bench_verified.py [--repeat 3] [--schemes indri,mallon] [--loops continuous,sampled]``

- **Ours**: ``frictune tune --scheme S --friction table1 --inertia 0.013:0.052:5 --settle
  T --out F.json -q`` (and ``--sample-time 0.001 --encoder-counts 65536`` for the drive),
  in a fresh process: NLP, exact verification on the dense grid (both loops for a drive),
  verification in the loop, the interval search, the linear certificate and the
  comparison with the hand / seed gains, everything a user gets. Wall time of the
  subprocess, best of ``--repeat`` after one untimed run that fills numba's disk cache.
- **Peer**: a fresh process that runs Nelder-Mead through the batch simulator (the peer of
  ``bench_tune.py``: the same log-gain space, bounds, start and worst-case cost, the torque
  limit and the settling spec as penalties) and then the same exact verification of its
  answer (``frictune.tune.verify`` on the dense grid; the sampled loop too for a drive).
  Both pay the interpreter start-up and their imports.
- **Quality**: the verified worst-case ISE of our answer (from GAINS.json: every verified
  scenario's ISE over the 5 s verification horizon, which can only exceed the 2 s one)
  against the time-optimal bound for the same torque limit: bang-bang (full torque, then
  full braking until the axis stops, then no torque) with the best switching time at the
  largest inertia, both directions, computed here with the exact simulator.

Targets: continuous, both schemes under 2 s and at least 20x faster than the peer
(including its verification); worst ISE within 15 % (Indri) and 25 % (Mallon) of the
bound. Missed targets are printed as MISSED.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SETTLE = {"indri": 0.5, "mallon": 1.0}
J_SET = "0.013:0.052:5"
DRIVE = ["--sample-time", "0.001", "--encoder-counts", "65536"]
ISE_TARGET = {"indri": 1.15, "mallon": 1.25}


def ours(scheme: str, loop: str, out: Path) -> tuple[float, int, dict]:
    cmd = ["frictune", "tune", "--scheme", scheme, "--friction", "table1", "--inertia", J_SET, "--settle",
           str(SETTLE[scheme]), "--out", str(out), "--force", "-q"] + (DRIVE if loop == "sampled" else [])
    t0 = time.perf_counter()
    rc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
    return time.perf_counter() - t0, rc, json.loads(out.read_text())


def peer_main(scheme: str, loop: str) -> None:
    """The peer, run in its own process (``--peer``): Nelder-Mead + the same verification."""
    sys.path.insert(0, str(HERE))
    from bench_tune import peer

    from frictune.model.friction import Friction
    from frictune.model.sampling import Sampling
    from frictune.tune import TuneProblem, verify
    from frictune.tune.problem import Spec

    sampling = Sampling(Ts=1e-3, counts=65536) if loop == "sampled" else None
    pr = TuneProblem(scheme, Friction.preset("table1"), J_SET, spec=Spec(settle=SETTLE[scheme]),
                     sampling=sampling).resolve()
    t_nm, gains, n_eval = peer(pr)
    vers = [verify(pr, gains, None)]
    if sampling is not None:
        vers.append(verify(pr, gains, None, sampling=sampling))
    print(json.dumps({"gains": gains, "evaluations": n_eval, "nelder_mead_seconds": t_nm,
                      "passed": all(v.passed for v in vers), "failures": sum(len(v.failures) for v in vers),
                      "worst_cost": max(v.worst_cost for v in vers)}))


def peer(scheme: str, loop: str) -> tuple[float, dict]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--peer", scheme, loop],
                       capture_output=True, text=True, check=True)
    return time.perf_counter() - t0, json.loads(r.stdout.strip().splitlines()[-1])


def bangbang_bound(tau_max: float, J: float = 0.052, horizon: float = 2.0) -> float:
    """Worst (over both directions) ISE of the best bang-bang step at ``J``: +tau_max until
    the switching time, -tau_max until the axis stops, then no torque (it sticks)."""
    from scipy.optimize import minimize_scalar

    from frictune.model.friction import Friction
    from frictune.model.schemes import HeldTorque, Plant
    from frictune.simulation.simulate import simulate

    plant = Plant(J, Friction.preset("table1"))

    def ise(ts: float, qr: float) -> float:
        d = np.sign(qr)
        a = simulate(HeldTorque(d * tau_max), plant, qr=qr, horizon=ts, dt_out=ts / 400)
        out = np.trapezoid((a.q - qr) ** 2, a.t)
        b = simulate(HeldTorque(-d * tau_max), plant, qr=qr, q0=a.q[-1], v0=a.v[-1], horizon=1.0, dt_out=1e-4)
        t_stop = next(t for t, k in b.events if k in ("stick", "reversal"))
        b = simulate(HeldTorque(-d * tau_max), plant, qr=qr, q0=a.q[-1], v0=a.v[-1], horizon=t_stop,
                     dt_out=t_stop / 400)
        out += np.trapezoid((b.q - qr) ** 2, b.t)
        return out + max(horizon - ts - t_stop, 0.0) * (b.q[-1] - qr) ** 2

    return max(minimize_scalar(lambda ts: ise(ts, qr), bounds=(0.05, 0.6), method="bounded",
                               options={"xatol": 1e-6}).fun for qr in (1.0, -1.0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--schemes", default="indri,mallon")
    ap.add_argument("--loops", default="continuous,sampled")
    ap.add_argument("--peer", nargs=2, metavar=("SCHEME", "LOOP"), help=argparse.SUPPRESS)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    if args.peer:
        peer_main(*args.peer)
        return
    missed, rows = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for scheme in args.schemes.split(","):
            for loop in args.loops.split(","):
                out = Path(tmp) / f"{scheme}-{loop}.json"
                ours(scheme, loop, out)  # fills numba's cache (a first run compiles: docs/performance.md)
                runs = [ours(scheme, loop, out) for _ in range(args.repeat)]
                t_ours = min(r[0] for r in runs)
                rc, doc = runs[-1][1], runs[-1][2]
                t_peer, p = peer(scheme, loop)
                ratio = t_peer / t_ours
                tau_max = doc["task"]["tau_max"]
                scen = doc["verification"]["scenarios"] + doc.get("continuous_verification", {}).get("scenarios", [])
                ise = max(s["ise"] for s in scen)
                bound = bangbang_bound(tau_max)
                row = {"scheme": scheme, "loop": loop, "ours_seconds": t_ours, "ours_runs": [r[0] for r in runs],
                       "exit": rc, "passed": doc["passed"], "rounds": len(doc["refinement"]),
                       "peer_seconds": t_peer, "peer_nelder_mead_seconds": p["nelder_mead_seconds"],
                       "peer_passed": p["passed"], "peer_failures": p["failures"], "speedup": ratio,
                       "worst_ise": ise, "bound_ise": bound, "ise_ratio": ise / bound}
                rows.append(row)
                verdict = "passed" if p["passed"] else f"FAILED in {p['failures']} scenarios"
                print(f"{scheme:6} {loop:10}: ours {t_ours:6.2f} s (exit {rc}, {row['rounds']} round(s), "
                      f"{'passed' if doc['passed'] else 'FAILED'}); peer {t_peer:6.1f} s (Nelder-Mead "
                      f"{p['nelder_mead_seconds']:.1f} s, {p['evaluations']} simulations; verified {verdict}) "
                      f"-> x{ratio:.1f}; worst ISE {ise:.4f} vs bang-bang bound {bound:.4f} at {tau_max:g} N m: "
                      f"ratio {ise / bound:.3f}")
                if loop == "continuous":
                    if t_ours > 2.0:
                        missed.append(f"{scheme} continuous: {t_ours:.2f} s > 2 s")
                    if ratio < 20:
                        missed.append(f"{scheme} continuous: x{ratio:.1f} < 20 against the peer")
                    if ise / bound > ISE_TARGET[scheme]:
                        missed.append(f"{scheme}: worst ISE {ise / bound:.3f} x the bound > {ISE_TARGET[scheme]:g}")
                if rc != 0:
                    missed.append(f"{scheme} {loop}: exit {rc}")
    print(f"\nmachine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the end")
    print("targets: " + ("all met" if not missed else "MISSED: " + "; ".join(missed)))
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "missed": missed}, indent=2))


if __name__ == "__main__":
    main()
