"""The whole pipeline on shipped data: identify -> tune over an inertia set -> verify.

The gains are tuned for a drive that runs the controller at 1 kHz on a 16-bit encoder
(:data:`DEMO_SAMPLING`) and verified both in continuous time and in that sampled,
quantised loop. Writes into one folder: the identified friction (JSON, table, Fig. 6-style
plot), for each scheme the tuned gains (JSON), the per-scenario verification, continuous
and sampled side by side (CSV), the responses (PNG), the comparison with the seed's/hand
gains, and ``report.md`` summarising it all.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import numpy as np

from . import data as shipped
from .friction import TABLE1_J
from .outputs import OutputPlan
from .sampling import Sampling

#: Inertia set of the demo: the seed's J = 0.026 with a payload range of 0.5x to 2x
#: (three tuning scenarios; verification adds a 4x denser grid and both step directions).
DEMO_INERTIAS = TABLE1_J * np.array([0.5, 1.0, 2.0])
#: Settling-time spec [s] per scheme: Mallon's scheme sees only q and cannot meet 0.5 s
#: under the torque limit over this range (the tuning reports it infeasible).
DEMO_SETTLE = {"indri": 0.5, "mallon": 1.0}
#: The drive: controller every 1 ms, 65,536 counts/rev encoder, torque held between samples.
DEMO_SAMPLING = Sampling(1e-3, counts=65536)
#: Mallon's standstill band: "auto" sizes it from the tuned gains so that the axis rests
#: within the final-error spec instead of creeping a count at a time with its compensation
#: flipping between +-Fs (Indri's law does not switch).
DEMO_STANDSTILL = {"indri": 0.0, "mallon": "auto"}
#: Chatter spec [torque sign changes per second after settling, sampled loop]: Mallon's
#: exact law flips tens of times a second at standstill on this drive; with the band, none.
DEMO_CHATTER = {"indri": None, "mallon": 1.0}

FILES = ("friction.json", "identification.txt", "identification.png", "report.md")


def _outputs(out: Path, schemes) -> list[Path]:
    names = list(FILES)
    for s in schemes:
        names += [f"gains_{s}.json", f"verification_{s}.csv", f"responses_{s}.png"]
    return [out / n for n in names]


def run_demo(out_dir: str | Path = "frictune-demo", force: bool = False, echo: Callable = print,
             schemes: tuple[str, ...] = ("mallon", "indri")) -> int:
    """Run the demo pipeline; returns the exit code (0 when every tuned design verifies).

    Parameters
    ----------
    out_dir : path
        Output folder (created). Existing files in it are kept unless ``force``.
    force : bool
        Overwrite the files of an earlier demo.
    echo : callable
        Where progress lines go.
    schemes : tuple of str
        Schemes to tune.
    """
    from .identify import fit_static, read_static
    from .tune import Spec, tune

    out = Path(out_dir)
    # every file checked now and written together at the end (the folder is created then):
    # a failure on the way leaves no half-filled demo folder
    plan = OutputPlan(force, folder=out)
    for p in _outputs(out, schemes):
        plan.add(p.name, p.name, figure=p.suffix == ".png", label="--out")
    t_start = time.perf_counter()
    report = ["# frictune demo", ""]

    # 1. identify friction from the shipped Table-1-style steady-state measurements
    src = shipped.path("table1_steady_state.csv")
    echo(f"[1/3] identifying friction from {src.name} ...")
    fit = fit_static(read_static(src), beta=1.0)
    friction = fit.friction
    plan.put_json("friction.json", fit.to_dict())
    plan.put_text("identification.txt", str(fit) + "\n")
    plan.put("identification.png", fit.plot)
    echo(str(fit))
    report += ["## 1. Identified friction (steady-state data, beta = 1)", "", "```", str(fit), "```", ""]

    # 2.-3. tune each scheme over the inertia set, verify by exact simulation
    verdicts = {}
    for i, name in enumerate(schemes):
        echo(f"[{2 + i}/{1 + len(schemes)}] tuning {name} over J = {', '.join(f'{j:.4g}' for j in DEMO_INERTIAS)} "
             f"for a drive at {DEMO_SAMPLING.describe()} ...")
        res = tune(name, friction, list(DEMO_INERTIAS), spec=Spec(chatter=DEMO_CHATTER[name]),
                   settle=DEMO_SETTLE[name], Jhat=TABLE1_J, sampling=DEMO_SAMPLING, standstill=DEMO_STANDSTILL[name])
        plan.put_json(f"gains_{name}.json", res.to_dict())
        plan.put(f"verification_{name}.csv", lambda p, table=res.side_by_side(): table.to_csv(p, index=False))
        plan.put(f"responses_{name}.png", res.plot)
        echo(str(res))
        verdicts[name] = bool(res.passed)
        report += [f"## {2 + i}. {name}: tuned gains and verification", "", "```", str(res), "```", ""]

    elapsed = time.perf_counter() - t_start
    report += ["## Verdict", ""]
    report += [f"- {k}: {'verified' if v else 'FAILED verification'}" for k, v in verdicts.items()]
    report += ["", f"Total time {elapsed:.1f} s.", ""]
    plan.put_text("report.md", "\n".join(report))
    written = plan.commit()
    echo(f"wrote {len(written)} files to {out}/ in {elapsed:.1f} s")
    return 0 if all(verdicts.values()) else 3
