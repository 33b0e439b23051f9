"""Benchmark: the CasADi/IPOPT static fit against scipy.optimize.least_squares.

Same model (asymmetric Stribeck, beta = 1), same data (Table 1 + 1 % noise), same
data-derived starting points, 10 to 10,000 points. Times include set-up: for CasADi the
NLP build (symbolic model, derivatives, IPOPT instance; cached per problem size, so the
"warm" column is a second fit of the same size), for scipy nothing is built. scipy uses
its default finite-difference Jacobian and the trust-region-reflective method with bounds.

    python benchmarks/bench_identify_static.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import least_squares

from frictune.data.make_table1_data import NOISE_STD, make
from frictune.identify import static as st
from frictune.identify.models import ModelSpec

SPEC = ModelSpec(kind="stribeck", beta=1.0)


def scipy_fit(v, tau, starts):
    """Multistart scipy fit of the same model; returns (cost, seconds)."""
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
        st._problem.cache_clear()
    t0 = time.perf_counter()
    sol = st._solve(SPEC, v, tau, starts)
    return sol.cost, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of N timings")
    ap.add_argument("--sizes", type=int, nargs="*", default=[10, 30, 100, 300, 1000, 3000, 10000])
    args = ap.parse_args()
    print(f"{'n':>6} {'starts':>6} | {'casadi cold [s]':>15} {'warm [s]':>9} {'cost':>13} | "
          f"{'scipy [s]':>9} {'cost':>13} | {'scipy/cold':>10} {'scipy/warm':>10} {'cost rel diff':>13}")
    for n in args.sizes:
        v, tau = make(seed=n, noise_std=NOISE_STD, speeds=np.geomspace(0.01, 3.0, n // 2))
        for label, starts in (("multi", st._starts(SPEC, v, tau)), ("single", st._starts(SPEC, v, tau, n_vs=1))):
            cold = min(casadi_fit(v, tau, starts, True) for _ in range(args.repeat))
            warm = min(casadi_fit(v, tau, starts, False) for _ in range(args.repeat))
            sp = min(scipy_fit(v, tau, starts) for _ in range(args.repeat))
            rel = (cold[0] - sp[0]) / sp[0]
            print(f"{n:>6} {label + f'({len(starts)})':>6} | {cold[1]:>15.4f} {warm[1]:>9.4f} {cold[0]:>13.7e} | "
                  f"{sp[1]:>9.4f} {sp[0]:>13.7e} | {sp[1] / cold[1]:>10.2f} {sp[1] / warm[1]:>10.2f} {rel:>+13.2e}")
    print("ratio > 1: CasADi faster; cost rel diff < 0: CasADi's optimum lower (better)")


if __name__ == "__main__":
    main()
