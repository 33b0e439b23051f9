"""What the rigid model leaves out (issue 23): the tuned design and its cost per axis variant.

Run: ``python benchmarks/bench_variants.py [--schemes indri,mallon]
[--variants rigid,resonance,delay2,presliding] [--json out.json]``

The drive: Table 1 friction, J 0.013-0.052 (5 inertias), Jhat 0.026, 1 kHz, 16-bit
encoder, the torque clipped at 5 max(Fs); Indri settle 0.5 s, Mallon 1.0 s with chatter 2.
Per variant (rigid; a first resonance at 100 Hz, zeta 0.05, load/motor 1; two samples of
delay; LuGre presliding of 10 counts in the verification) ``tune`` runs as the CLI does
(verification in both loops, the interval search, the reference comparison), and the
script prints whether it verified, the worst settling time per move size in the sampled
loop (on the variant's axis where the verification ran one), the largest Ms and the wall
time against the rigid case measured in the same run. Target: at most 2x the rigid time.
Missed targets print MISSED. ``delay2`` takes minutes (its frontier); leave it out for a
quick run.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

SETTLE = {"indri": 0.5, "mallon": 1.0}
VARIANTS = ("rigid", "resonance", "delay2", "presliding")
COUNT = 2 * math.pi / 65536


def _run(scheme: str, variant: str):
    from frictune.model.friction import Friction
    from frictune.model.lugre import Presliding
    from frictune.model.resonance import Resonance
    from frictune.model.sampling import Sampling
    from frictune.tune import Spec, tune

    kw = {}
    smp = Sampling(1e-3, counts=65536, delay=2 if variant == "delay2" else 0)
    if variant == "resonance":
        kw["resonance"] = Resonance(2 * math.pi * 100.0, 0.05, 1.0)
    if variant == "presliding":
        kw["presliding"] = Presliding(10 * COUNT)
    spec = Spec(settle=SETTLE[scheme], chatter=2.0 if scheme == "mallon" else None)
    t0 = time.perf_counter()
    res = tune(scheme, Friction.preset("table1"), "0.013:0.052:5", Jhat=0.026, sampling=smp, spec=spec, **kw)
    return res, time.perf_counter() - t0


def _slowest(ver) -> dict:
    t = ver.table
    col = "variant_settling" if "variant_settling" in t else "settling_time"
    out = {}
    for m, g in t.groupby("move"):
        st = np.fmax(g.settling_time.to_numpy(float), g[col].to_numpy(float))  # NaN: never
        out[float(m)] = float(np.inf if np.isnan(st).any() else st.max())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--schemes", default="indri,mallon")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    variants = [v for v in args.variants.split(",") if v]
    if "rigid" not in variants:
        variants.insert(0, "rigid")  # the peer of every other variant
    missed, report = [], {}
    for scheme in args.schemes.split(","):
        print(f"\n{scheme} (settle {SETTLE[scheme]:g} s), sampled loop, worst settling per move [s] (inf: never):")
        rows = {}
        for variant in variants:
            res, secs = _run(scheme, variant)
            ver = res.sampled if res.sampled is not None else res.verification
            per = _slowest(ver)
            ms = max((m.ms for m in ver.margins), default=math.nan)
            rows[variant] = {"passed": bool(res.passed), "seconds": secs, "ms": ms, "gains": res.gains,
                             "slowest": {f"{m:g}": s for m, s in per.items()}}
            ratio = secs / rows["rigid"]["seconds"]
            print(f"  {variant:11s} {'passed' if res.passed else 'FAILED':6s} "
                  + "  ".join(f"{m:g} rad {s:.3g}" for m, s in sorted(per.items(), reverse=True))
                  + f"  Ms {ms:.3g}  {secs:.1f} s (x{ratio:.2f} the rigid)")
            if variant != "rigid" and ratio > 2.0:
                missed.append(f"{scheme} {variant}: x{ratio:.2f} the rigid tuning time (target <= 2)")
        report[scheme] = rows
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1, default=float)
    print()
    for m in missed:
        print(f"MISSED: {m}")
    if not missed:
        print("every target met")
    sys.exit(0)


if __name__ == "__main__":
    main()
