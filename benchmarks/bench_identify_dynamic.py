"""Benchmark (issue 4): full DATA_EMPS identification, multiple shooting vs a scipy baseline.

Both fits solve the *same* problem: the symmetric Coulomb + viscous + offset model, the
same smoothing ``eps``, the same RK4 discretisation (one CasADi step function, evaluated
numerically for the baseline), the same residuals (every sample's position divided by
the same noise level), the same free initial state and the same initial guess (the
inverse-model least-squares guess from the data).

* multiple shooting: :func:`frictune.identify.fit_dynamic` (CasADi + IPOPT), wall time
  including building and compiling the NLP;
* baseline: :func:`scipy.optimize.least_squares` (trust-region reflective, default
  2-point finite-difference Jacobian, ``x_scale="jac"``) on a single-shooting
  output-error residual, run to its own default tolerances.

Three runs: the open-loop output-error fit from the data-driven guess and from a guess
3x off the reference values, and the closed-loop (force-error) fit of both methods.

Run: ``python benchmarks/bench_identify_dynamic.py`` (a few minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.optimize import least_squares

from frictune.identify import dynamic as D
from frictune.identify.models import ModelSpec
from frictune.identify.timeseries import emps_record

SPEC = ModelSpec(kind="coulomb-viscous", offset=True, symmetric=True)
TARGET_S = 20.0


#: A start 3x off the reference values (the PDF's IDIM-LS estimates): J, Fc, offset
#: times 3, B divided by 3.
OFF3 = {"J0": 3 * 95.11, "init": D.Friction.symmetric(Fs=3 * 20.39, Fc=3 * 20.39, vs=1.0, B=203.5 / 3, offset=-3 * 3.16)}


def multiple_shooting(rec, start: dict, threads: int = 1, closed_loop: bool = False):
    t0 = time.perf_counter()
    fit = D.fit_dynamic(rec, SPEC, threads=threads, closed_loop=closed_loop, **start)
    return fit, time.perf_counter() - t0


def scipy_closed_loop(rec, prob: D.DynamicProblem):
    """Closed-loop (force-error) single shooting with scipy: the same criterion as MS closed loop."""
    scale = prob.scale()
    st = D._noise_level(rec.tau, rec.dt, prob.window)

    def residual(z):
        J, fr = D._split(SPEC, z * scale)
        sim = D.simulate(float(J), D.Friction(fr.positive, fr.negative, fr.offset), rec, prob.eps, prob.substeps,
                         closed_loop=True)
        return (sim["tau"][:-1] - rec.tau[:-1]) / st

    lb, ub = prob.bounds()
    t0 = time.perf_counter()
    out = least_squares(residual, prob.P0 / scale, bounds=(lb / scale, ub / scale), x_scale="jac")
    return out.x * scale, float(out.cost), int(out.nfev), time.perf_counter() - t0, out.message


def scipy_single_shooting(rec, prob: D.DynamicProblem, max_nfev: int | None = None):
    """Output-error single shooting with scipy from ``prob``'s initial guess."""
    step = D._step_function(SPEC, prob.eps, prob.substeps).expand()
    sim = step.mapaccum("sim", len(rec) - 1)
    P0 = prob.P0
    scale = prob.scale()
    sq = D._noise_level(rec.q, rec.dt, prob.window)
    v0 = D._savgol(rec.q, rec.dt, prob.window, 1)[0]
    U = rec.tau[:-1].reshape(1, -1)
    vs = max(abs(v0), 1e-3)

    calls = [0]

    def residual(z):
        calls[0] += 1
        P = z[:4] * scale
        x0 = np.array([rec.q[0] + z[4] * sq, z[5] * vs])
        X = np.array(sim(x0, U, P, rec.dt))
        return np.r_[x0[0] - rec.q[0], X[0] - rec.q[1:]] / sq

    z0 = np.r_[P0 / scale, 0.0, v0 / vs]
    lb, ub = prob.bounds()
    lo = np.r_[lb / scale, -np.inf, -np.inf]
    hi = np.r_[ub / scale, np.inf, np.inf]
    t0 = time.perf_counter()
    out = least_squares(residual, z0, bounds=(lo, hi), x_scale="jac", max_nfev=max_nfev)
    wall = time.perf_counter() - t0
    return out.x[:4] * scale, float(out.cost), int(out.nfev), wall, f"{out.message} ({calls[0]} simulations with the " \
        f"finite-difference Jacobian, {wall / calls[0] * 1e3:.0f} ms each)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="also write the numbers to this file")
    ap.add_argument("--threads", type=int, default=1, help="threads for the mapped intervals")
    args = ap.parse_args()

    rec = emps_record()
    rec = rec.take(np.arange(24801))  # 496 intervals of 50 samples: both fits use the same samples
    results = {}
    for label, start, cl in (("data-driven guess", {}, False), ("3x-off guess", OFF3, False),
                             ("closed loop (force fitted), data-driven guess", {}, True)):
        fit, t_ms = multiple_shooting(rec, start, args.threads, cl)
        baseline = scipy_closed_loop if cl else scipy_single_shooting
        P_ss, cost_ss, nfev, t_ss, msg = baseline(rec, fit.problem)
        cost_ms = fit.stats["cost"]
        names = fit.names
        print(f"\n== start: {label} ==  DATA_EMPS, {len(rec)} samples, {SPEC.kind} symmetric + offset, "
              f"eps {fit.problem.eps:.3g}, {fit.problem.substeps} RK4 substep(s)/sample")
        print(f"{'':22}" + "".join(f"{n:>14}" for n in names) + f"{'cost':>16}{'wall [s]':>10}")
        print(f"{'multiple shooting':22}" + "".join(f"{v:14.6g}" for v in fit.values) + f"{cost_ms:16.6g}{t_ms:10.2f}")
        print(f"{'scipy single shooting':22}" + "".join(f"{v:14.6g}" for v in P_ss) + f"{cost_ss:16.6g}{t_ss:10.2f}")
        print(f"scipy: {nfev} residual evaluations, {msg}")
        ratio = t_ss / t_ms
        print(f"speed-up {ratio:.2f}x (target >= 10x at an equal or better cost); MS cost / scipy cost "
              f"{cost_ms / cost_ss:.6f}; MS wall {t_ms:.2f} s (target < {TARGET_S:g} s); "
              f"IPOPT {fit.stats['iterations']} iterations")
        setup, solve = fit.stats["setup_time"], fit.stats["solve_time"]
        print(f"MS wall = set-up {setup:.2f} s (transcription, derivatives, JIT) + IPOPT {solve:.2f} s "
              f"({solve / max(fit.stats['iterations'], 1):.3f} s/iteration) + covariance, trajectories, any refit "
              f"{t_ms - setup - solve:.2f} s; a 10x speed-up needs the whole fit in {t_ss / 10:.2f} s")
        results[label] = {"ms": {"values": fit.values.tolist(), "cost": cost_ms, "wall": t_ms},
                          "scipy": {"values": P_ss.tolist(), "cost": cost_ss, "wall": t_ss, "nfev": nfev},
                          "ratio": ratio, "ms_setup": setup, "ms_solve": solve}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)


if __name__ == "__main__":
    main()
