"""Every move on a drive that saturates (issue 20): per move size, side by side.

Run: ``python benchmarks/bench_moves.py [--schemes indri,mallon] [--json out.json]``

The drive: Table 1 friction, J 0.013-0.052 (5 inertias), Jhat 0.026, 1 kHz, 16-bit
encoder, the torque clipped at tau_max = 5 max(Fs) = 2.869 N m. Settling spec Indri
0.5 s, Mallon 1.0 s with ``chatter 2``. Four designs per scheme, each verified in the
sampled loop on the new problem's dense grid (the move set 1, 0.1, 0.01, 0.001 rad,
both directions, 30 s):

- **new**: ``tune`` with the defaults (the move set, the clip, Ms <= 2);
- **one move**: the same with ``moves=[1]`` (its time is the peer of the new design's);
- **today's**: the last round's tuner as an option of this one: ``moves=[1]``,
  ``saturation="avoid"`` (the design never reaches the limit), its final-error spec of
  1e-3 rad and no sensitivity bound;
- **hand**: the issue's hand-picked designs (Indri 4900 / 140 / 70, Mallon 20 / 1 / 600,
  exact switching law).

Per move: the worst settling time into the window (inf: never for good) and the worst
final error in counts. Then the worst ISE of the 1 rad moves at J = 0.052 (over the 30 s
verification, at rest long before 2 s) against the bang-bang bound over 2 s
(``bench_verified.bangbang_bound``), and the time of one 30 s sampled
scenario against 5 s (best of 5, the new Indri design, J = 0.052, 1 mrad).

Targets: the new designs meet their spec on every move; Indri's worst settling time of
the moves <= 10 mrad within 2x the hand design's 0.15 s; ISE within 1.10x (Indri) and
1.20x (Mallon) of the bound; time with the move set at most 3x one move; a 30 s
verification of one scenario at most 1.5x a 5 s one. Missed targets print MISSED.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SETTLE = {"indri": 0.5, "mallon": 1.0}
HAND = {"indri": {"Kp": 4900.0, "Kv": 140.0, "mu": 70.0}, "mallon": {"n1": 20.0, "n2": 1.0, "L": 600.0}}
ISE_TARGET = {"indri": 1.10, "mallon": 1.20}
J_SET = "0.013:0.052:5"


def _problem_args(scheme):
    from frictune.model.friction import Friction
    from frictune.model.sampling import Sampling
    from frictune.tune import Spec

    chatter = 2.0 if scheme == "mallon" else None
    return dict(friction=Friction.preset("table1"), inertias=J_SET, Jhat=0.026, sampling=Sampling(1e-3, counts=65536),
                spec=Spec(settle=SETTLE[scheme], chatter=chatter))


def _tuned(scheme, spec=None, **kw):
    from dataclasses import replace

    from frictune.tune import tune

    a = _problem_args(scheme)
    t0 = time.perf_counter()
    res = tune(scheme, a["friction"], a["inertias"], Jhat=a["Jhat"], sampling=a["sampling"],
               spec=replace(a["spec"], **(spec or {})), compare=False, **kw)
    return res, time.perf_counter() - t0


def _per_move(ver, count):
    t = ver.table
    out = {}
    for m, g in t.groupby("move"):
        st = g.settling_time.fillna(np.inf)
        out[float(m)] = (float(st.max()), float(g.final_error.abs().max() / count), bool(g.passed.all()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--schemes", default="indri,mallon")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    sys.path.insert(0, str(HERE))
    from bench_verified import bangbang_bound

    from frictune.model.schemes import Plant
    from frictune.simulation.simulate import simulate
    from frictune.tune import verify

    missed, report = [], {}
    count = 2 * np.pi / 65536
    for scheme in args.schemes.split(","):
        new, t_new = _tuned(scheme)
        one, t_one = _tuned(scheme, moves=[1.0])
        old, _ = _tuned(scheme, spec={"final_error": 1e-3, "max_sensitivity": None}, moves=[1.0], saturation="avoid")
        pr = new.problem
        smp = pr.sampling
        # every design on the new problem's drive (the clip, the move set, the windows); each
        # keeps its own controller model (Mallon's standstill band: the tuned one, the hand
        # design the exact law)
        designs = {"new": (pr, new.gains), "one move": (pr.with_(standstill=one.problem.standstill), one.gains),
                   "today's": (pr.with_(standstill=old.problem.standstill), old.gains),
                   "hand": (pr.with_(standstill=0.0), HAND[scheme])}
        print(f"\n{scheme}: settle spec {SETTLE[scheme]:g} s, windows max(2 % of the move, 2 counts), sampled loop, "
              f"{len(pr.dense_inertias())} inertias x {len(pr.moves)} moves x 2 directions, 30 s")
        print(f"  {'design':10s} " + "  ".join(f"{m:>8.3g} rad: t_s [s] / |e| [counts]" for m in pr.moves[::-1]))
        rows = {}
        for name, (p, g) in designs.items():
            v = verify(p, g, None, sampling=smp, check_gap=False)
            per = _per_move(v, count)
            rows[name] = {"gains": g, "per_move": {str(k): x for k, x in per.items()}, "passed": v.passed}
            one_rad = v.table[(v.table.move == 1.0) & np.isclose(v.table.J, 0.052)]
            rows[name]["ise_1rad"] = float(one_rad.ise.max())
            print(f"  {name:10s} " + "  ".join(f"{per[m][0]:>8.3g} / {per[m][1]:<6.2g}{'' if per[m][2] else '(fail)':6s}"
                                               f"{'':16s}" for m in pr.moves[::-1]) + f"  passed: {v.passed}")
        bound = bangbang_bound(pr.tau_max)
        ratio = rows["new"]["ise_1rad"] / bound
        small = max(float(x[0]) for m, x in ((float(k), v) for k, v in rows["new"]["per_move"].items())
                    if m <= 0.0100001)
        hand_small = max(float(x[0]) for m, x in ((float(k), v) for k, v in rows["hand"]["per_move"].items())
                         if m <= 0.0100001)
        print(f"  worst ISE of the 1 rad moves at J = 0.052: new {rows['new']['ise_1rad']:.4f}, bang-bang bound "
              f"{bound:.4f} at {pr.tau_max:.4g} N m -> x{ratio:.3f} (target x{ISE_TARGET[scheme]:.2f})")
        print(f"  time to the verified answer: move set {t_new:.1f} s, one move {t_one:.1f} s -> x{t_new / t_one:.2f} "
              f"(target <= 3)")
        if not rows["new"]["passed"]:
            missed.append(f"{scheme}: the new design fails some move")
        if ratio > ISE_TARGET[scheme]:
            missed.append(f"{scheme}: ISE x{ratio:.3f} > x{ISE_TARGET[scheme]:.2f}")
        if t_new > 3 * t_one:
            missed.append(f"{scheme}: time x{t_new / t_one:.2f} > 3")
        if scheme == "indri":
            print(f"  moves <= 10 mrad: worst settling new {small:.3g} s, hand {hand_small:.3g} s -> "
                  f"x{small / hand_small:.2f} (target <= 2)")
            if small > 2 * hand_small:
                missed.append(f"indri: small moves x{small / hand_small:.2f} of the hand design's")
            sch, plant = pr.make_scheme(new.gains), Plant(0.052, pr.friction)
            times = {}
            for h in (5.0, 30.0):
                simulate(sch, plant, 1e-3, horizon=h, sampling=smp)
                best = np.inf
                for _ in range(5):
                    t0 = time.perf_counter()
                    simulate(sch, plant, 1e-3, horizon=h, sampling=smp)
                    best = min(best, time.perf_counter() - t0)
                times[h] = best
            r = times[30.0] / times[5.0]
            print(f"  one sampled 1 mrad scenario at J = 0.052: 30 s {1e3 * times[30.0]:.2f} ms, 5 s "
                  f"{1e3 * times[5.0]:.2f} ms -> x{r:.2f} (target <= 1.5)")
            if r > 1.5:
                missed.append(f"30 s verification x{r:.2f} of 5 s")
            rows["horizon_ratio"] = r
        report[scheme] = {"designs": rows, "bound": bound, "ise_ratio": ratio, "t_moves": t_new, "t_one": t_one}
    print("\n" + ("\n".join(f"MISSED: {m}" for m in missed) if missed else "every target met"))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1, default=float))


if __name__ == "__main__":
    main()
