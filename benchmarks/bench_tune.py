"""Benchmark of the robust tuning NLP (issue 5) against a black-box peer.

Run: ``python benchmarks/bench_tune.py [--sizes 1,3,5,9] [--peer-size 5] [--json FILE]``

- Tuning wall time (NLP build + forward-simulation initial guess + eps homotopy) with 1, 3,
  5, 9 inertias of the Table 1 plant over [0.5, 2] x 0.026 (each inertia is tuned for
  both step directions, so S inertias are 2 S trajectories), 2 s horizon, both schemes.
- The peer: ``scipy.optimize.minimize(method="Nelder-Mead")`` in the same log-gain space
  with the same bounds and start (the linear design), minimising the same worst-case cost
  (ISE + effort over 2 s) through the vectorised simulator (exact stick-slip, dt = 0.5 ms),
  the torque limit and the settling spec as penalties (the NLP has them as constraints).
- Both answers are verified by the exact event-driven simulator on the dense grid; the
  verified worst-case costs are compared.

Targets: 5 inertias in under 5 s, at least 20x faster than the peer at an equal or lower
verified worst-case cost. Missed targets are printed as MISSED. The cost comparison is
between designs that pass verification: a lower cost of a peer design that verification
rejects (stuck short of the target, say) is printed beside the NLP's, as not admissible,
and does not count as a miss; if the NLP's own design fails, that is a miss.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.optimize import minimize

from frictune.simulation.batch import simulate_batch
from frictune.model.friction import TABLE1_J, Friction
from frictune.model.schemes import Plant
from frictune.tune.transcription.nlp import RobustNLP
from frictune.tune.problem import Spec, TuneProblem
from frictune.tune.verify import scenario_cost, verify

SETTLE = {"indri": 0.5, "mallon": 1.0}


def problem(scheme: str, n: int) -> TuneProblem:
    J = f"{TABLE1_J}" if n == 1 else f"{0.5 * TABLE1_J}:{2 * TABLE1_J}:{n}"
    return TuneProblem(scheme, Friction.preset("table1"), J, Jhat=TABLE1_J, spec=Spec(settle=SETTLE[scheme])).resolve()


def time_nlp(pr: TuneProblem) -> tuple[float, object]:
    t0 = time.perf_counter()
    sol = RobustNLP(pr).solve()
    return time.perf_counter() - t0, sol


def peer(pr: TuneProblem, dt: float = 5e-4, maxfev: int = 600):
    """Nelder-Mead on the worst-case cost through the batch simulator (penalties)."""
    names = list(pr.bounds)
    lo = np.log([pr.bounds[k][0] for k in names])
    hi = np.log([pr.bounds[k][1] for k in names])
    for k, (v, _) in pr.rule_bounds().items():  # the design rules as bounds, as the NLP has them
        lo[names.index(k)] = max(lo[names.index(k)], np.log(pr.rule_margin * v))
    sc = pr.scenarios()
    plant = Plant(sc.J.to_numpy(), pr.friction)
    qr = sc.qr.to_numpy()
    band = pr.settle_constraint * pr.spec.band * pr.step
    n_eval = [0]

    def cost(th):
        n_eval[0] += 1
        g = {k: float(np.exp(v)) for k, v in zip(names, np.clip(th, lo, hi))}
        res = simulate_batch(pr.make_scheme(g), plant, qr=qr, horizon=pr.horizon, dt=dt)
        if not np.all(np.isfinite(res.q)):
            return 1e6
        c = [scenario_cost(pr, res.t, res.q[i], res.tau[i], qr[i]) for i in range(len(qr))]
        over = np.maximum(np.max(np.abs(res.tau), axis=1) / pr.tau_max - 1.0, 0.0)
        late = res.t >= pr.spec.settle
        miss = np.maximum(np.max(np.abs(res.q[:, late] - qr[:, None]), axis=1) / band - 1.0, 0.0)
        return float(np.max(c) + 10.0 * np.max(over) + 1.0 * np.max(miss))

    th0 = np.log([pr.linear_design()[k] for k in names])
    t0 = time.perf_counter()
    r = minimize(cost, th0, method="Nelder-Mead", bounds=list(zip(lo, hi)),
                 options={"maxfev": maxfev, "xatol": 1e-3, "fatol": 1e-6})
    dt_wall = time.perf_counter() - t0
    return dt_wall, {k: float(np.exp(v)) for k, v in zip(names, np.clip(r.x, lo, hi))}, n_eval[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="1,3,5,9")
    ap.add_argument("--peer-size", type=int, default=5)
    ap.add_argument("--schemes", default="indri,mallon")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    out = {"timings": [], "peer": []}
    missed, notes = [], []
    for scheme in args.schemes.split(","):
        print(f"\n== {scheme} (settle spec {SETTLE[scheme]} s, tau_max 5 Fs, 2 s horizon, both directions)")
        print(f"{'inertias':>8} {'traj':>5} {'seconds':>8} {'build':>6} {'iter':>5} {'s/iter':>7} {'status':>22} "
              f"{'worst cost':>11}")
        times = {}
        sols = {}
        for n in sizes:
            pr = problem(scheme, n)
            t, sol = time_nlp(pr)
            times[n], sols[n] = t, (pr, sol)
            per_it = (t - sol.build_seconds) / max(sol.iterations, 1)
            print(f"{n:8d} {2 * n:5d} {t:8.2f} {sol.build_seconds:6.2f} {sol.iterations:5d} {per_it:7.3f} "
                  f"{sol.status:>22} {sol.worst_cost:11.5g}")
            out["timings"].append({"scheme": scheme, "inertias": n, "seconds": t, "build_seconds": sol.build_seconds,
                                   "iterations": sol.iterations,
                                   "status": sol.status, "worst_cost": sol.worst_cost})
        if len(sizes) > 1:
            a, b = sizes[0], sizes[-1]
            print(f"growth: {b}/{a} inertias -> time x{times[b] / times[a]:.2f}")
        if 5 in times and times[5] > 5.0:
            missed.append(f"{scheme}: 5 inertias took {times[5]:.2f} s (> 5 s)")
        n = args.peer_size
        pr, sol = sols.get(n) or (problem(scheme, n), None)
        if sol is None:
            t_nlp, sol = time_nlp(pr)
        else:
            t_nlp = times[n]
        t_peer, g_peer, n_eval = peer(pr)
        v_nlp = verify(pr, sol.gains, sol, dense=True)
        v_peer = verify(pr, g_peer, None, dense=True)
        ratio = t_peer / t_nlp
        print(f"peer Nelder-Mead ({n} inertias): {t_peer:.1f} s, {n_eval} simulations of {2 * n} trajectories")
        print(f"  NLP  gains " + ", ".join(f"{k}={v:.4g}" for k, v in sol.gains.items())
              + f": verified worst cost {v_nlp.worst_cost:.5g}, {'passed' if v_nlp.passed else 'FAILED'}")
        print(f"  peer gains " + ", ".join(f"{k}={v:.4g}" for k, v in g_peer.items())
              + f": verified worst cost {v_peer.worst_cost:.5g}, {'passed' if v_peer.passed else 'FAILED'}")
        if not v_peer.passed:
            print(f"  peer design fails verification: {v_peer.failures[0]} (+{len(v_peer.failures) - 1} more)")
        print(f"  speed-up x{ratio:.1f} (target >= 20), cost ratio peer/NLP {v_peer.worst_cost / v_nlp.worst_cost:.4f}")
        out["peer"].append({"scheme": scheme, "inertias": n, "nlp_seconds": t_nlp, "peer_seconds": t_peer,
                            "peer_evaluations": n_eval, "speedup": ratio, "nlp_verified_worst": v_nlp.worst_cost,
                            "peer_verified_worst": v_peer.worst_cost, "nlp_passed": v_nlp.passed,
                            "peer_passed": v_peer.passed, "nlp_gains": sol.gains, "peer_gains": g_peer})
        if ratio < 20:
            missed.append(f"{scheme}: speed-up x{ratio:.1f} < 20")
        if not v_nlp.passed:
            missed.append(f"{scheme}: the NLP's design fails verification")
        elif v_nlp.worst_cost > v_peer.worst_cost * (1 + 1e-3):
            if v_peer.passed:
                missed.append(f"{scheme}: NLP verified worst cost {v_nlp.worst_cost:.5g} > peer {v_peer.worst_cost:.5g}")
            else:
                notes.append(f"{scheme}: the peer's lower worst cost {v_peer.worst_cost:.5g} (NLP {v_nlp.worst_cost:.5g}, "
                             f"{100 * (v_nlp.worst_cost / v_peer.worst_cost - 1):.1f} % higher) is of a design that fails "
                             f"verification in {len(v_peer.failures)} of {len(v_peer.table)} scenarios: not admissible")
    for n_ in notes:
        print("note: " + n_)
    print("\ntargets: " + ("all met" if not missed else "MISSED: " + "; ".join(missed)))
    out["missed"], out["notes"] = missed, notes
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2, default=float)


if __name__ == "__main__":
    main()
