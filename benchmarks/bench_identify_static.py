"""Benchmark: the CasADi static fit against scipy.optimize.least_squares.

Same model (asymmetric Stribeck, beta = 1), same data (Table 1 + 1 % noise, seeded), same
data-derived starting points (frictune's profile starts), 10 to 10,000 points. The CasADi
path is ``_solve`` of identify/static/solver.py: MX model, exact Hessian and Jacobian by
CasADi, bounded Newton steps with DAQP box QPs (IPOPT only as a fallback), covariance
included.

* ``casadi cold``: first fit of this size in the process with every cached CasADi function
  cleared, so *including* the set-up (symbolic model, exact Hessian, Jacobian, QP solver);
  the functions are then cached per model and size. Plugins (DAQP, IPOPT) are loaded by then;
* ``casadi warm``: a later fit of the same size (new data, cached functions);
* ``scipy``: ``least_squares`` (trust-region reflective, bounds, finite-difference
  Jacobian: what a user would write) from the same starts; nothing to set up;
* ``scipy grid``: scipy from 8 naive starts (vs on a log grid), for the optimum only;
* ``fit_static``: the whole API call (both fits, covariances, table), cold.

Below the table, the very first call in a fresh process (after the imports, so CasADi's
plugin loading and scipy's lazy first-call work are counted) at ``--first-size`` points.
The target compares ``casadi cold`` with ``scipy``: best of ``--repeat`` each.

    python benchmarks/bench_identify_static.py [--repeat 3] [--sizes 10 100 1000] [--first-size 1000]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np
from scipy.optimize import least_squares

from frictune.data.make_table1_data import NOISE_STD, make
from frictune.identify import StaticData, fit_static
from frictune.identify.static import solver as st
from frictune.identify.models import ModelSpec

SPEC = ModelSpec(kind="stribeck", beta=1.0)


def scipy_fit(v, tau, starts):
    """Best cost of scipy fits of the same model from ``starts``, and the seconds taken."""
    lb, ub = SPEC.lower_bounds(), SPEC.upper_bounds()
    pos, neg = v > 0, v < 0

    def res(theta):
        hp, hn = st.residual_model(SPEC, theta, v[pos], v[neg])
        return np.concatenate([tau[pos] - hp, tau[neg] - hn])

    t0 = time.perf_counter()
    best = np.inf
    for th0 in starts:
        sol = least_squares(res, np.clip(th0, lb + 1e-12, ub), bounds=(lb, ub), x_scale="jac")
        best = min(best, sol.cost)
    return best, time.perf_counter() - t0


def casadi_fit(v, tau, starts, cold):
    if cold:
        st._clear_caches()
    t0 = time.perf_counter()
    sol = st._solve(SPEC, v, tau, starts)
    return sol.cost, time.perf_counter() - t0


def grid_starts(v, tau):
    fp, fn = np.mean(tau[v > 0]), -np.mean(tau[v < 0])
    return [np.array([fp, 0.1 * fp, vs, 0.0, fn, 0.1 * fn, vs, 0.0])
            for vs in np.geomspace(np.min(np.abs(v)), np.max(np.abs(v)), 8)]


def data(n):
    return make(seed=n, noise_std=NOISE_STD, speeds=np.geomspace(0.01, 3.0, n // 2))


def first_call(which: str, n: int) -> None:
    """Time one fit, the first of the process (run in a fresh interpreter by ``main``)."""
    v, tau = data(n)
    starts = st._starts(SPEC, v, tau)
    cost, t = casadi_fit(v, tau, starts, False) if which == "casadi" else scipy_fit(v, tau, starts)
    print(f"{t:.6f} {cost:.16e}")


def fresh(which: str, n: int) -> tuple[float, float]:
    out = subprocess.run([sys.executable, __file__, "--first", which, "--sizes", str(n)], capture_output=True,
                         text=True, check=True).stdout.split()
    return float(out[0]), float(out[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of N timings")
    ap.add_argument("--sizes", type=int, nargs="*", default=[10, 30, 100, 300, 1000, 3000, 10000])
    ap.add_argument("--first-size", type=int, default=1000, help="size for the first-call-in-process timing (0: skip)")
    ap.add_argument("--first", choices=("casadi", "scipy"), help=argparse.SUPPRESS)  # internal: one first call
    args = ap.parse_args()
    if args.first:
        return first_call(args.first, args.sizes[0])
    print(f"{'n':>6} {'starts':>6} | {'casadi cold':>11} {'warm':>8} | {'scipy':>8} | {'scipy/cold':>10} "
          f"{'scipy/warm':>10} | {'cost casadi':>13} {'rel to scipy':>12} {'rel to grid':>12} | {'fit_static':>10}")
    for n in args.sizes:
        v, tau = data(n)
        starts = st._starts(SPEC, v, tau)
        cold = min((casadi_fit(v, tau, starts, True) for _ in range(args.repeat)), key=lambda t: t[1])
        v2, tau2 = make(seed=n + 1, noise_std=NOISE_STD, speeds=np.geomspace(0.01, 3.0, n // 2))
        casadi_fit(v, tau, starts, True)  # build for this size, then time new data of the same size
        warm = min((casadi_fit(v2, tau2, st._starts(SPEC, v2, tau2), False) for _ in range(args.repeat)),
                   key=lambda t: t[1])
        sp = min((scipy_fit(v, tau, starts) for _ in range(args.repeat)), key=lambda t: t[1])
        grid = scipy_fit(v, tau, grid_starts(v, tau))
        st._clear_caches()
        t0 = time.perf_counter()
        fit_static(StaticData(v, tau))
        t_api = time.perf_counter() - t0
        print(f"{n:>6} {len(starts):>6} | {cold[1]:>11.4f} {warm[1]:>8.4f} | {sp[1]:>8.4f} | {sp[1] / cold[1]:>10.2f} "
              f"{sp[1] / warm[1]:>10.2f} | {cold[0]:>13.7e} {(cold[0] - sp[0]) / sp[0]:>+12.1e} "
              f"{(cold[0] - grid[0]) / grid[0]:>+12.1e} | {t_api:>10.4f}")
    print("times in s; ratio > 1: CasADi faster; rel < 0: CasADi's optimum lower (better), ~1e-15 is round-off")
    if args.first_size:
        n = args.first_size
        ca_t, ca_c = min((fresh("casadi", n) for _ in range(args.repeat)), key=lambda t: t[0])
        sp_t, sp_c = min((fresh("scipy", n) for _ in range(args.repeat)), key=lambda t: t[0])
        print(f"first call in a fresh process, n = {n} (best of {args.repeat} processes): casadi {ca_t:.4f} s, "
              f"scipy {sp_t:.4f} s, scipy/casadi {sp_t / ca_t:.2f}, cost rel to scipy {(ca_c - sp_c) / sp_c:+.1e}")


if __name__ == "__main__":
    main()
