"""The exported controller's cost per sample (issue 17): target under 1 microsecond.

For each scheme (the demo's tuned gains for the 1 kHz, 16-bit drive; Mallon with its
``auto`` standstill band and with the exact law) the export is compiled with ``cc -std=c99
-Wall -Wextra -Werror -pedantic -O2`` together with a small C driver that calls
``step`` 10^6 times on the encoder readings of the export's own test vectors (a sampled
closed-loop run, replayed cyclically, ``init`` at the start of every cycle; the torques are
summed so the calls cannot be optimised away). The driver times the loop with
``clock_gettime`` and keeps the best of 5 loops. Printed: ns per call, the ratio to the
1 microsecond target, and the peer measured in the same run, the Python
``SampledController.step`` that verification runs (per call, scalar, 20,000 calls).

Run: python benchmarks/bench_export.py
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


from frictune.codegen.export import export_gains
from frictune.model.friction import Friction
from frictune.model.sampling import SampledController
from frictune.model.schemes import Indri, Mallon

CALLS, REPEATS, TARGET_NS = 1_000_000, 5, 1000.0
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2"]
FRICTION = Friction.preset("table1")
SAMPLING = {"Ts": 1e-3, "counts": 65536, "resolution": None, "delay": 0, "velocity_filter": None, "observer": "exact"}
DESIGNS = {
    "indri": (Indri(74.514, 14.280, 52.168, Jhat=0.026), None),
    "mallon (band)": (Mallon(2.3467, 0.30537, 585.11, Jhat=0.026, bhat=0.08073), "auto"),
    "mallon (exact)": (Mallon(2.3467, 0.30537, 585.11, Jhat=0.026, bhat=0.08073), None),
}

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "{name}.h"

static const double Q_REF = {q_ref};
static const double Q_MEAS[{n}] = {{ {values} }};

int main(void)
{{
    {name}_state st;
    double best = 1e300, sum = 0.0;
    int rep;
    for (rep = 0; rep < {repeats}; ++rep) {{
        struct timespec a, b;
        long i;
        int k = 0;
        double el;
        clock_gettime(CLOCK_MONOTONIC, &a);
        {name}_init(&st, Q_MEAS[0]);
        for (i = 0; i < {calls}L; ++i) {{
            sum += {name}_step(&st, Q_REF, Q_MEAS[k]);
            if (++k == {n}) {{
                k = 0;
                {name}_init(&st, Q_MEAS[0]);
            }}
        }}
        clock_gettime(CLOCK_MONOTONIC, &b);
        el = (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec);
        if (el < best) best = el;
    }}
    printf("%.6e %.17g\n", best, sum);
    return 0;
}}
"""


def doc(scheme):
    return {**scheme.to_dict(), "friction": FRICTION.to_dict(),
            "task": {"inertias": [0.026], "step": 1.0, "directions": [1.0], "verify_horizon": 2.0,
                     "spec": {"final_error": 1e-3}, "sampling": SAMPLING}}


def c_ns_per_call(res, tmp: Path) -> tuple[float, float]:
    out = res.write(tmp / "export")
    v = res.vectors
    drv = DRIVER.format(name=res.name, q_ref=repr(float(v.q_ref.iloc[0])), n=len(v), repeats=REPEATS, calls=CALLS,
                        values=", ".join(repr(float(x)) for x in v.q_meas))
    (out / "driver.c").write_text(drv)
    exe = tmp / "bench"
    subprocess.run(["cc", *CFLAGS, "-c", str(out / f"{res.name}.c"), "-o", str(tmp / "ctrl.o")], check=True)
    subprocess.run(["cc", "-std=c99", "-O2", f"-I{out}", str(out / "driver.c"), str(tmp / "ctrl.o"), "-o", str(exe),
                    "-lm"], check=True)
    best, total = (float(x) for x in subprocess.run([str(exe)], capture_output=True, text=True,
                                                     check=True).stdout.split())
    return best / CALLS * 1e9, total


def python_us_per_call(res, n: int = 20_000) -> float:
    v = res.vectors
    qm = v.q_meas.to_numpy()
    ctrl = SampledController(res.scheme, res.sampling, 0.0, float(v.q_ref.iloc[0]))
    t0 = time.perf_counter()
    for k in range(n):
        ctrl.step(qm[k % len(qm)])
    return (time.perf_counter() - t0) / n * 1e6


def main() -> int:
    if shutil.which("cc") is None:
        print("no C compiler (cc) on PATH")
        return 1
    print(f"exported step, C loop of {CALLS:,} calls (best of {REPEATS}), cc {' '.join(CFLAGS)}")
    print(f"{'design':16} {'C [ns/call]':>12} {'/ 1 us target':>14} {'Python step [us/call]':>22} {'Python / C':>11}")
    ok = True
    for label, (sch, standstill) in DESIGNS.items():
        res = export_gains(doc(sch), standstill=standstill)
        with tempfile.TemporaryDirectory() as d:
            ns, _ = c_ns_per_call(res, Path(d))
        us = python_us_per_call(res)
        ratio = ns / TARGET_NS
        ok &= ratio < 1.0
        print(f"{label:16} {ns:12.1f} {ratio:14.3f} {us:22.2f} {us * 1e3 / ns:11.0f}"
              + ("" if ratio < 1.0 else "  MISSED"))
    print(f"target: under {TARGET_NS:g} ns per call: {'met' if ok else 'MISSED'}")
    return 0 if ok else 3


if __name__ == "__main__":
    sys.exit(main())
