"""The whole pipeline on shipped data: identify -> tune over an inertia set -> verify.

The gains are tuned for a drive that runs the controller at 1 kHz on a 16-bit encoder
(:data:`DEMO_SAMPLING`) and verified both in continuous time and in that sampled,
quantised loop. Writes into one folder: the identified friction (JSON, table, Fig. 6-style
plot), for each scheme the tuned gains (JSON), the full tuning report with every
verification table (``report-<scheme>.txt``), the per-scenario verification, continuous
and sampled side by side (CSV), the responses (PNG), and ``report.md`` summarising it all.
What it prints is a summary of at most about 25 lines (:func:`run_demo`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import data as shipped
from ..model.friction import TABLE1_J
from ..model.sampling import Sampling
from ..outputs import OutputPlan

#: Inertia set of the demo: the seed's J = 0.026 with a payload range of 0.5x to 2x
#: (verification adds a 4x denser grid; every inertia gets the default move set, 1 mrad to
#: 1 rad, in both directions, on a drive that clips the torque at its limit).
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
        names += [f"gains_{s}.json", f"report-{s}.txt", f"verification_{s}.csv", f"responses_{s}.png"]
    return [out / n for n in names]


class _Lines:
    """Progress as plain lines through ``echo`` (the library default; the CLI passes a
    :class:`frictune.cli.options.Progress`)."""

    def __init__(self, echo: Callable) -> None:
        self.step, self.detail = echo, (lambda msg: None)


def run_demo(out_dir: str | Path = "frictune-demo", force: bool = False, echo: Callable = print,
             schemes: tuple[str, ...] = ("mallon", "indri"), progress: Any = None, verbose: bool = False) -> int:
    """Run the demo pipeline; returns the exit code (0 when every tuned design verifies).

    Parameters
    ----------
    out_dir : path
        Output folder (created). Existing files in it are kept unless ``force``.
    force : bool
        Overwrite the files of an earlier demo.
    echo : callable
        Where the summary goes (at most about 25 lines: what was found and where the full
        reports were written).
    schemes : tuple of str
        Schemes to tune.
    progress : object, optional
        ``progress.step(msg)`` gets one line per step, ``progress.detail(msg)`` the tuning's
        own messages within a step (a :class:`frictune.cli.options.Progress`). Default:
        the step lines through ``echo``.
    verbose : bool
        Also print the full reports (the identification table, every verification table).
    """
    from ..identify import fit_static, read_static
    from ..tune import Spec, tune

    progress = progress or _Lines(echo)
    out = Path(out_dir)
    # every file checked now and written together at the end (the folder is created then):
    # a failure on the way leaves no half-filled demo folder
    plan = OutputPlan(force, folder=out)
    for p in _outputs(out, schemes):
        plan.add(p.name, p.name, figure=p.suffix == ".png", label="--out")
    t_start = time.perf_counter()
    n = 1 + len(schemes)

    # 1. identify friction from the shipped Table-1-style steady-state measurements
    src = shipped.path("table1_steady_state.csv")
    progress.step(f"[1/{n}] identifying friction from {src.name} ...")
    fit = fit_static(read_static(src), beta=1.0)
    friction = fit.friction
    plan.put_json("friction.json", fit.to_dict())
    plan.put_text("identification.txt", str(fit) + "\n")
    plan.put("identification.png", fit.plot)
    full = [str(fit)]

    # 2.-3. tune each scheme over the inertia set, verify by exact simulation
    results = {}
    for i, name in enumerate(schemes):
        progress.step(f"[{2 + i}/{n}] tuning {name} over J = {', '.join(f'{j:.4g}' for j in DEMO_INERTIAS)} "
                      f"for a drive at {DEMO_SAMPLING.describe()} ...")
        res = tune(name, friction, list(DEMO_INERTIAS), spec=Spec(chatter=DEMO_CHATTER[name]),
                   settle=DEMO_SETTLE[name], Jhat=TABLE1_J, sampling=DEMO_SAMPLING, standstill=DEMO_STANDSTILL[name],
                   progress=progress.detail)
        plan.put_json(f"gains_{name}.json", res.to_dict())
        plan.put_text(f"report-{name}.txt", res.report() + "\n")
        plan.put(f"verification_{name}.csv", lambda p, table=res.side_by_side(): table.to_csv(p, index=False))
        plan.put(f"responses_{name}.png", res.plot)
        results[name] = res
        full.append(res.report())

    elapsed = time.perf_counter() - t_start
    summary = _summary(fit, results, out, elapsed)
    report = ["# frictune demo", "", "```", *summary, "```", ""]
    for name, res in results.items():
        report += [f"## {name}: tuned gains and verification", "", "```", str(res), "```", "",
                   f"Every verification table: report-{name}.txt.", ""]
    report += ["## Verdict", ""]
    report += [f"- {k}: {'verified' if r.passed else 'FAILED verification: ' + r.reason}" for k, r in results.items()]
    report += ["", f"Total time {elapsed:.1f} s.", ""]
    plan.put_text("report.md", "\n".join(report))
    written = plan.commit()
    for line in (full if verbose else []) + summary:
        echo(line)
    echo(f"wrote {len(written)} files to {out}/")
    return 0 if all(r.passed for r in results.values()) else 3


def _summary(fit, results: dict, out: Path, elapsed: float) -> list[str]:
    """What the demo found, in a screen: the friction, per scheme the verdict, the gains,
    each loop's verification, the comparison with the reference gains and the robustness
    card's line; where the full
    reports are."""
    from ..tune.problem import moves_text

    J = ", ".join(f"{j:.4g}" for j in DEMO_INERTIAS)
    lines = [f"frictune demo ({elapsed:.1f} s): friction identified from shipped data; both schemes tuned over "
             f"J = {J} kg m^2 (Jhat = {TABLE1_J:g}) for a drive at {DEMO_SAMPLING.describe()}, each design "
             "verified by exact simulation, continuous and sampled",
             f"friction: static fit of {len(fit.data.velocity)} steady-state points, beta = 1, per direction [N m, "
             "rad/s, N m s/rad]:"]
    lines += [f"  {row}" for row in str(fit.friction).splitlines()]
    for name, res in results.items():
        lines.append(f"{name}: {'PASSED' if res.passed else 'FAILED: ' + res.reason}; {res.scheme}")
        m, ts = res.slowest_move()
        lines.append(f"  slowest move ({res.final.loop} loop): {m:.3g} rad, "
                     + ("never in its window for good" if ts is None else f"in its window for good within {ts:.3g} s")
                     + f" (spec {res.problem.spec.settle:g} s); moves {moves_text(res.problem.moves)}, both directions")
        lines += [f"  {v.loop} loop: {v.summary()}" for v in res.loops]
        if res.comparison is not None:
            lines.append(f"  {res.comparison.summary()}")
        if res.card is not None:
            lines.append(f"  {res.card.summary()}")
        if res.note:
            lines.append(f"  note: {res.note}")
    names = list(results)
    lines.append(f"full reports: {out / 'identification.txt'}, "
                 + ", ".join(str(out / f"report-{s}.txt") for s in names) + f" (every verification table); "
                 f"summary {out / 'report.md'}; tables verification_<scheme>.csv and figures *.png in {out}/")
    return lines
