"""Benchmark (issue 15): dynamic identification judged by what the model predicts.

1. **EMPS, the recommended fit** (``frictune identify dynamic emps``: closed loop, Coulomb +
   viscous + offset, exact friction law by homotopy after a prediction-error start): wall
   time of ``fit_dynamic`` split into set-up and IPOPT, with the iterations of every stage;
   the same fit from a start 10x off in every parameter (it must end at the same optimum);
   the wall time of the command itself in a fresh process (imports, reading, the fit, the
   exact check, the JSON); and the EMPS protocol score (open-loop exact simulation from the
   measured force, 1000 x position RMSE [mm], 20 samples skipped) on DATA_EMPS and
   DATA_EMPS_PULSES beside the published IDIM-LS parameters' (5.27 / 8.39 mm) and the
   brute-force 4-parameter model's (3.27 / 4.68 mm). Target: the fit under 3 s wall.
2. **Far-start sweep**: ``--records`` EMPS-like synthetic records
   (:mod:`frictune.identify.readers.synthetic`: random parameters in physical ranges, multisine
   force, exact stick-slip, encoder quantisation 1 um), each fitted from a start 10x off in
   every parameter (J, Fc, offset x10, B / 10; no data-driven start) by

   * multiple shooting (``fit_dynamic``, exact law, open loop, 8-sample intervals, 8 steps
     per sample: at 4 the first-order error of the stick and breakaway instants puts one
     near-zero offset more than 1 % off: docs/performance.md, "figures behind the tests"),
     and, with ``--ablation``, the same without its
     prediction-error start;
   * the peer: ``scipy.optimize.least_squares`` single shooting of the *same* discrete
     model (the exact law's steps at the homotopy's final width, the same measured start,
     residual = position at every sample), default finite-difference Jacobian,
     ``x_scale="jac"``, from the same start.

   Success: every parameter within 1 % of the truth. Printed: success rates, median and
   total wall time of each method.

Run: ``python benchmarks/bench_identify_dynamic.py [--records 50] [--ablation]`` (minutes).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from frictune.model.friction import Friction
from frictune.identify import emps_record, fit_dynamic
from frictune.identify.dynamic.model import simulate
from frictune.identify.dynamic.solve import HOMOTOPY
from frictune.identify.models import DYNAMIC_DEFAULT as SPEC
from frictune.identify.dynamic.protocol import simulation_score
from frictune.identify.readers.synthetic import emps_like_record

TARGET_S = 3.0
#: Steps per sample of the sweep's discrete model (both methods).
SUBSTEPS = 8
PUBLISHED = {"IDIM-LS (published)": (95.1089, Friction.symmetric(20.3935, 20.3935, 1.0, 1.0, 203.5034, -3.1648)),
             "brute force, 4 parameters": (92.2, Friction.symmetric(20.96, 20.96, 1.0, 1.0, 205.1, -3.30))}


def _stages(s: dict) -> str:
    pe = s["prediction_start"]
    head = f"prediction error {pe['iterations']}, " if pe else ""
    return head + ", ".join(f"{h['width']:.2g} N: {h['iterations']}" for h in s["homotopy"])


def _cli_wall() -> float:
    """``frictune identify dynamic emps --out F.json`` in a fresh process, wall time [s]."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "frictune", "identify", "dynamic", "emps", "--out",
                        str(Path(tmp) / "F.json")], check=True, capture_output=True)
        return time.perf_counter() - t0


def emps() -> dict:
    train, test = emps_record(), emps_record("validation")
    t0 = time.perf_counter()
    fit = fit_dynamic(train, SPEC, closed_loop=True, exact_check=False)
    wall = time.perf_counter() - t0
    s = fit.stats
    print(f"EMPS recommended fit (closed loop, exact law): wall {wall:.2f} s = set-up {s['setup_time']:.2f} s + IPOPT "
          f"{s['solve_time']:.2f} s ({s['iterations']} iterations: {_stages(s)}) + rest "
          f"{wall - s['setup_time'] - s['solve_time']:.2f} s; target < {TARGET_S:g} s")
    J, fr = PUBLISHED["IDIM-LS (published)"]
    t0 = time.perf_counter()
    far = fit_dynamic(train, SPEC, closed_loop=True, exact_check=False, **dict(zip(("J0", "init"), _far(J, fr))))
    wall_far = time.perf_counter() - t0
    same = bool(np.allclose(far.values, fit.values, rtol=1e-6))
    print(f"  from 10x the published values: wall {wall_far:.2f} s ({far.stats['iterations']} iterations: "
          f"{_stages(far.stats)}), {'the same optimum' if same else 'ANOTHER optimum'} "
          f"(max relative difference {np.max(np.abs(far.values / fit.values - 1)):.1e})")
    cli = _cli_wall()
    print(f"  `frictune identify dynamic emps --out F.json` in a fresh process: wall {cli:.2f} s (imports, fit, "
          "exact check, JSON)")
    rows = {"frictune (recommended)": (fit.J, fit.friction), **PUBLISHED}
    out = {"wall": wall, "setup": s["setup_time"], "solve": s["solve_time"], "iterations": s["iterations"],
           "wall_far": wall_far, "same_optimum_far": same, "cli_wall": cli}
    print(f"{'parameters':30}{'DATA_EMPS [mm]':>16}{'DATA_EMPS_PULSES [mm]':>24}")
    for name, (J, fr) in rows.items():
        a, b = simulation_score(J, fr, train).score, simulation_score(J, fr, test).score
        print(f"{name:30}{a:16.3f}{b:24.3f}")
        out[name] = [a, b]
    return out


def _far(J, fr):
    side = fr.positive
    return 10 * J, Friction.symmetric(10 * side.Fc, 10 * side.Fc, 1.0, 1.0, side.B / 10, 10 * float(fr.offset))


def scipy_single_shooting(rec, J0, fr0, width):
    """least_squares on the same discrete model (exact law at ``width``), same measured start."""
    P0 = np.r_[J0, SPEC.theta(fr0)]
    scale = np.abs(P0)
    x0 = (rec.q[0], (rec.q[1] - rec.q[0]) / rec.dt)

    def residual(z):
        P = z * scale
        fr = SPEC.friction(list(P[1:]))
        return simulate(P[0], fr, rec, "exact", width, SUBSTEPS, x0=x0)["q"] - rec.q

    lb = np.r_[1e-6, SPEC.lower_bounds()] / scale
    out = least_squares(residual, np.ones_like(P0), bounds=(lb, np.full_like(P0, np.inf)), x_scale="jac")
    return out.x * scale


def _ms(rec, J0, fr0, truth, prediction_start=True):
    t0 = time.perf_counter()
    try:
        fit = fit_dynamic(rec, SPEC, J0=J0, init=fr0, interval=8, substeps=SUBSTEPS, exact_check=False,
                          prediction_start=prediction_start)
        ok, width = bool(np.all(np.abs(fit.values / truth - 1) < 0.01)), fit.stats["width"]
    except Exception:  # noqa: BLE001 - a failed fit is a failure of the sweep, counted
        ok, width = False, float(np.std(rec.tau)) * HOMOTOPY[-1]
    return ok, time.perf_counter() - t0, width


def sweep(records: int, seed: int = 0, ablation: bool = False) -> dict:
    rng = np.random.default_rng(seed)
    methods = {"ms": "multiple shooting (IPOPT)", "scipy": "scipy least_squares single shooting"}
    if ablation:
        methods["ms_no_pe"] = "multiple shooting, no prediction start"
    res = {k: [] for k in methods} | {"t_" + k: [] for k in methods}
    for i in range(records):
        rec, J, fr = emps_like_record(rng, name=f"synthetic {i}")
        truth = np.r_[J, SPEC.theta(fr)]
        J0, fr0 = _far(J, fr)
        ok, sec, width = _ms(rec, J0, fr0, truth)
        res["ms"].append(ok)
        res["t_ms"].append(sec)
        if ablation:
            ok2, sec2, _ = _ms(rec, J0, fr0, truth, prediction_start=False)
            res["ms_no_pe"].append(ok2)
            res["t_ms_no_pe"].append(sec2)
        t0 = time.perf_counter()
        try:
            P = scipy_single_shooting(rec, J0, fr0, width)
            ok = bool(np.all(np.abs(P / truth - 1) < 0.01))
        except Exception:  # noqa: BLE001
            ok = False
        res["t_scipy"].append(time.perf_counter() - t0)
        res["scipy"].append(ok)
        line = "; ".join(f"{methods[k]} {'ok  ' if res[k][-1] else 'FAIL'} {res['t_' + k][-1]:6.2f} s" for k in methods)
        print(f"record {i:3d}: {line}", flush=True)
    for key, name in methods.items():
        t = np.array(res["t_" + key])
        print(f"{name:40}: success {100 * np.mean(res[key]):5.1f} % of {records} (every parameter within 1 %), "
              f"median {np.median(t):.2f} s, total {t.sum():.1f} s")
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--records", type=int, default=50, help="synthetic records in the far-start sweep (0: none)")
    ap.add_argument("--ablation", action="store_true", help="also fit the sweep without the prediction-error start")
    ap.add_argument("--json", help="also write the numbers to this file")
    args = ap.parse_args()
    out = {"emps": emps(), "sweep": sweep(args.records, ablation=args.ablation) if args.records else None}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
