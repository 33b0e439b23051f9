"""``frictune study``: Monte Carlo / grid robustness study of a GAINS.json, resumable."""

from __future__ import annotations

import os

import click
import numpy as np

from .options import make_sampling, out_option, quiet_option, sampling_options, standstill_option, verbose_option
from ..errors import InputError, VerificationError
from ..model.friction import Friction, load_friction
from ..outputs import OutputPlan
from ..simulation.metrics import METRIC_NAMES
from ..studies.store import description_path
from ..studies.study import SYMPTOMS, Criteria, Study, summary_dict, task_moves
from ..validate import (MAX_SET_SIZE, check_band, check_disk, check_move, check_simulation, check_window_floor,
                        list_items, option, parse_pairs, real_text)


def parse_gain_grid(items: tuple[str, ...]) -> dict[str, np.ndarray]:
    """``("Kp=100:4000:8", "mu=10,50,200")`` -> gain -> values (``lo:hi:n`` geometric)."""
    def values(spec: str, where: str) -> np.ndarray:
        if ":" in spec:
            lo, hi, n = spec.split(":")  # ValueError: not the form
            n = int(n)
            if not 2 <= n <= MAX_SET_SIZE:  # refused before the values are made
                raise InputError(f"{where}={spec}: the count {n:,} must be from 2 to {MAX_SET_SIZE} (one value: "
                                 f"{where}=a)")
            a, b = real_text(lo, f"{where} lo", positive=True), real_text(hi, f"{where} hi", positive=True)
            if a == b:
                raise InputError(f"{where}={spec}: lo = hi makes {n} equal values; give lo != hi, or one value {where}=a")
            return np.geomspace(a, b, n)
        parts = list_items(spec, where, "Kp=100,200,400")
        if len(parts) > MAX_SET_SIZE:
            raise InputError(f"{where}: {len(parts):,} values; a grid axis holds at most {MAX_SET_SIZE}")
        if not parts:
            raise InputError(f"{where}: no values; use NAME=lo:hi:n or NAME=a,b,c")
        return np.array([real_text(x, where, positive=True) for x in parts])

    return parse_pairs(items, "--gain-grid", None, values, form="NAME=lo:hi:n (positive lo, hi; integer n) or NAME=a,b,c",
                       example="Kp=100:4000:8")


def _step(text: str | None, task: dict) -> "float | tuple[float, float] | list[float]":
    """``--step``: a size, a range ``lo:hi`` or a list of signed moves ``a,b,c`` (a list); by
    default the moves of GAINS.json's task in both directions, else its ``step``."""
    if text is None:
        return list(task_moves(task)) or float(task.get("step", 1.0))
    if "," in text:
        return [check_move(real_text(x, f"--step {text}", unit="rad"), f"--step {text}")
                for x in list_items(text, "--step", "0.001,-0.001,1,-1")]
    try:
        parts = [float(x) for x in text.split(":")]
    except ValueError:
        raise InputError(f"--step {text!r}: give a size (1.0) or a range lo:hi (0.1:2)") from None
    if len(parts) > 2:
        raise InputError(f"--step {text!r}: give a size (1.0) or a range lo:hi (0.1:2)")
    for x in parts:
        check_move(x, f"--step {text}")
    if len(parts) == 2 and (parts[0] >= parts[1] or parts[0] * parts[1] < 0):
        raise InputError(f"--step {text!r}: a range lo:hi needs lo < hi of one sign (e.g. 0.1:2)")
    return parts[0] if len(parts) == 1 else tuple(parts)


#: Bytes per results row of --out on disk (about 30 columns of up to 20 characters),
#: for the free-space check before a study starts.
ROW_BYTES = 600


def register(app: click.Group) -> None:
    @app.command("study")
    @click.argument("gains_path", metavar="GAINS.json", type=click.Path(dir_okay=False))
    @click.option("--inertia", help="Inertia set [kg m^2]: lo:hi:n, a,b,c or a file  [default: the tuning set in "
                  "GAINS.json]")
    @click.option("--friction", "friction_spec", help="Nominal plant friction: a friction JSON or a preset  [default: the "
                  "one stored in GAINS.json, else table1]")
    @click.option("--friction-spread", default="", help="Relative spreads [-] of the plant friction: 0.2 (Fs and Fc) or "
                  "Fs=0.2,Fc=0.2,B=0.3,vs=0.3  [default: none, the nominal friction]")
    @click.option("--samples", type=int, default=1000, show_default=True, help="Number of cases (result rows).")
    @out_option("out_path", "Results CSV (one row per case), written chunk by chunk; an existing one of the same "
                "study is resumed.", required=True)
    @click.option("--seed", type=int, default=0, show_default=True, help="Seed of the random design.")
    @click.option("--scheduler", help="Run on Dask: 'local' (a LocalCluster) or a scheduler address tcp://host:port  "
                  "[default: none, --backend on this machine]")
    @click.option("--backend", type=click.Choice(["pool", "inprocess", "dask"]), help="Execution backend  [default: pool; dask with --scheduler]")
    @click.option("--workers", type=int, help="Worker processes of the pool or local Dask workers  [default: one per "
                  "CPU; 2 for Dask]")
    @click.option("--design", type=click.Choice(["random", "grid"]), default="random", show_default=True,
                  help="Inertias drawn over the set's range, or the set's values in turn.")
    @click.option("--inertia-sampling", type=click.Choice(["uniform", "log"]), default="uniform", show_default=True,
                  help="Distribution of random inertias over [min, max].")
    @click.option("--gain-grid", multiple=True, metavar="NAME=LO:HI:N|NAME=A,B,C",
                  help="Vary a gain over a grid (repeatable; lo:hi:n geometric), e.g. --gain-grid Kp=100:4000:8 "
                  "--gain-grid mu=10:300:8  [default: the gains of GAINS.json]")
    @click.option("--step", "step_text", help="Step size [rad], a range lo:hi, or signed moves a,b,c taken in turn  "
                  "[default: GAINS.json's moves in both directions, else its step, else 1]")
    @click.option("--horizon", type=float, help="Simulated time [s]  [default: GAINS.json's verification horizon, "
                  "else 5]")
    @click.option("--simulator", type=click.Choice(["exact", "batch"]), default="exact", show_default=True,
                  help="exact: the event-driven simulator every tuning answer is verified with; batch: the "
                       "vectorised first-order one (fast for large maps; torque peaks and event times off by O(dt)).")
    @click.option("--dt", type=float, help="Output step (exact) or step (batch) [s]  [default: 1e-3; sample time/10 with --sample-time]")
    @click.option("--chunk-size", type=int, default=500, show_default=True, help="Cases per chunk (unit of work and of the store).")
    @click.option("--fail-on", default=",".join(Criteria().symptoms), show_default=True,
                  help=f"Failure symptoms, from {', '.join(SYMPTOMS)}.")
    @click.option("--settle", "max_settling_time", type=float,
                  help="Spec: fail cases settling later [s]  [default: GAINS.json's spec, else not checked]")
    @click.option("--overshoot", "max_overshoot", type=float,
                  help="Spec: fail cases with more overshoot [%]  [default: not checked]")
    @click.option("--final-error", "max_final_error", type=float,
                  help="Spec: fail cases ending farther from the target [rad]  [default: GAINS.json's spec, else "
                  "not checked]")
    @click.option("--band", "band_pct", type=float, default=None,
                  help="Settling band [% of the step]  [default: GAINS.json's spec, else 2].")
    @click.option("--in-position", type=float, help="Spec: the in-position window's floor [rad]: a move settles in "
                  "max(band |move|, this)  [default: the window GAINS.json was verified in, else none]")
    @click.option("--tau-max", type=float, help="Actuator limit [N m]  [default: GAINS.json's task tau_max, else none]")
    @click.option("--confidence", type=float, default=0.95, show_default=True,
                  help="Level [-] of the failure-rate interval.")
    @click.option("--ci", type=click.Choice(["wilson", "exact"]), default="wilson", show_default=True,
                  help="Interval: Wilson or exact (Clopper-Pearson).")
    @click.option("--max-failure-rate", type=float,
                  help="Exit 3 when the estimated failure rate exceeds this fraction [-]  [default: never]")
    @click.option("--summary", "summary_path", type=click.Path(dir_okay=False),
                  help="Write the summary (failure rate, its interval, statistics) as JSON here.")
    @click.option("--plot", "plot_path", type=click.Path(dir_okay=False),
                  help="Figure of --metric against inertia and the failure rate per inertia bin (PNG, PDF or SVG).")
    @click.option("--metric", default="settling_time", show_default=True,
                  help=f"Metric of --plot: one of {', '.join(METRIC_NAMES)}.")
    @click.option("--map-plot", "map_path", type=click.Path(dir_okay=False),
                  help="Stability map over the two --gain-grid gains (PNG, PDF or SVG).")
    @click.option("--force", is_flag=True, help="Start --out afresh and overwrite --summary/--plot files.")
    @quiet_option("No progress bar (it shows on a terminal only); the summary is still printed.")
    @verbose_option("Also print the failure rate and median metrics per inertia bin.")
    @standstill_option
    @sampling_options
    def study_cmd(gains_path, inertia, friction_spec, friction_spread, samples, out_path, seed, scheduler, backend,
                   workers, design, inertia_sampling, gain_grid, step_text, horizon, simulator, dt, chunk_size, fail_on,
                   max_settling_time, max_overshoot, max_final_error, band_pct, in_position, tau_max, confidence, ci, max_failure_rate,
                   summary_path, plot_path, metric, map_path, force, quiet, verbose, sample_time, encoder_counts,
                   encoder_resolution, delay, velocity_filter, observer, standstill):
        """Robustness study of the gains in GAINS.json: Monte Carlo or grid over inertias, friction and steps.

        One row per case (its parameters and metrics) goes to --out as each chunk finishes;
        rerunning the same command after an interruption resumes. Prints a summary and the
        failure rate with its confidence interval; -v adds the rate per inertia bin. This is
        not the exact verification every tuned design passes in 'frictune tune' (a grid and
        an interval search): it samples what the gains meet over a wider or random range,
        each case with the exact event-driven simulator (--simulator batch: the first-order
        one, for large maps). Judged by GAINS.json's spec unless --settle, --band,
        --final-error or --tau-max say otherwise.
        """
        from ..model.schemes import check_scheme_options, load_gains

        option("--samples", samples, lo=1, integer_=True, what="cases")
        option("--chunk-size", chunk_size, lo=1, hi=1_000_000, integer_=True, what="cases per chunk")
        option("--workers", workers, lo=1, hi=1024, integer_=True, what="processes",
               hint="leave it out for one per CPU")
        option("--seed", seed, lo=0, hi=2**63 - 1, integer_=True, what="study seed")
        for name, val in (("--horizon", horizon), ("--dt", dt), ("--settle", max_settling_time),
                          ("--final-error", max_final_error), ("--in-position", in_position), ("--tau-max", tau_max)):
            option(name, val, positive=True)
        option("--overshoot", max_overshoot, nonnegative=True, what="%")
        check_band(band_pct)
        if inertia is not None:
            from ..tune.problem import parse_inertia_set

            parse_inertia_set(inertia, option="--inertia")  # its messages name the option
        plan = OutputPlan(force, inputs=(gains_path, friction_spec, inertia))
        plan.add("--out", out_path, suffixes=(".csv",), store=True, beside=description_path)
        plan.add("--summary", summary_path, suffixes=(".json",))
        plan.add("--plot", plot_path, figure=True)
        plan.add("--map-plot", map_path, figure=True)
        if not 0 < confidence < 1:
            raise InputError(f"--confidence must be in (0, 1), got {confidence}")
        if max_failure_rate is not None and not 0 <= max_failure_rate <= 1:
            raise InputError(f"--max-failure-rate is a fraction in [0, 1], got {max_failure_rate}")
        if metric not in METRIC_NAMES:  # also without --plot: a typo is not ignored
            raise InputError(f"--metric {metric}: use one of {', '.join(METRIC_NAMES)}")
        sampling = make_sampling(sample_time, encoder_counts, encoder_resolution, delay, velocity_filter, observer)
        if dt is None:
            dt = 1e-3 if sampling is None else sampling.Ts / 10
        grid = parse_gain_grid(gain_grid)
        if map_path and len(grid) != 2:
            raise InputError("--map-plot needs exactly two --gain-grid gains")
        scheme, doc = load_gains(gains_path)
        check_scheme_options(scheme.name, velocity_filter=velocity_filter)
        if standstill is not None:  # 'auto': the width rule at the file's gains (also for a --gain-grid)
            from ..codegen.export import standstill_from_doc

            scheme = standstill_from_doc(scheme, standstill, doc, 0.0 if sampling is None else sampling.step)
        task = doc.get("task") if isinstance(doc.get("task"), dict) else {}
        tuned_for = task.get("sampling") if isinstance(task.get("sampling"), dict) else None
        notes = []  # said once every check has passed: a refusal is one line
        if sampling is None and tuned_for:
            notes.append(f"note: {gains_path} was tuned for a drive sampling every {1e3 * tuned_for['Ts']:g} ms; this "
                         f"run verifies the continuous loop (give --sample-time {tuned_for['Ts']:g} for the drive's)")
        if inertia is None:
            if not task.get("inertias"):
                raise InputError(f"{gains_path} has no tuning inertia set: give --inertia lo:hi:n")
            inertia = task["inertias"]
        if friction_spec is not None:
            friction = load_friction(friction_spec)
        elif isinstance(doc.get("friction"), dict):
            friction = Friction.from_dict(doc["friction"])
        else:
            friction = load_friction("table1")
        spec = task.get("spec") if isinstance(task.get("spec"), dict) else {}
        floor_from = "--in-position"
        if in_position is None and spec:  # the window the gains were verified in (load_gains checked both)
            in_position = spec.get("in_position") or task.get("window_floor")
            key = "task.spec.in_position" if spec.get("in_position") else "task.window_floor"
            floor_from = f"{gains_path}: {key}"
        if spec:  # judged by the spec the gains were tuned for, unless told otherwise
            tol = 1.0 + float(spec.get("tau_tol") or 0.0)
            max_settling_time = spec.get("settle") if max_settling_time is None else max_settling_time
            max_final_error = spec.get("final_error") if max_final_error is None else max_final_error
            if tau_max is None and task.get("tau_max") is not None:
                tau_max = float(task["tau_max"]) * tol
            band_shown = band_pct if band_pct is not None else 100 * float(spec.get("band") or 0.02)

            def shown(x, unit):
                return "not checked" if x is None else f"{x:g} {unit}"

            floor = f" (at least {in_position:.3g} rad)" if in_position else ""
            notes.append(f"judged by the spec of {gains_path}: settle <= {shown(max_settling_time, 's')} in a "
                         f"{band_shown:g} % band{floor}, |final error| <= {shown(max_final_error, 'rad')}, |tau| <= "
                         f"{shown(tau_max, 'N m')} (options --settle, --band, --in-position, --final-error, --tau-max "
                         "override)")
        criteria = Criteria(tuple(list_items(fail_on, "--fail-on", "stuck,diverged")), max_settling_time,
                            max_overshoot, tau_max if tau_max is not None else task.get("tau_max"), max_final_error,
                            band=band_pct / 100.0 if band_pct is not None else spec.get("band"),
                            stuck_tol=None if in_position is not None else (max_final_error if spec else None),
                            in_position=in_position)
        horizon_from = "--horizon"
        if horizon is None:
            horizon = float(task.get("verify_horizon") or 5.0)
            if task.get("verify_horizon"):
                horizon_from = f"{gains_path}: task.verify_horizon"
        if sampling is not None and sampling.Ts > horizon:
            raise InputError(f"--sample-time {sampling.Ts:g} s is longer than the verification horizon {horizon:g} s; "
                             "give a longer --horizon")
        # a chunk's trajectories are held at once in every worker process
        procs = workers or (2 if (backend == "dask" or scheduler) else (os.cpu_count() or 1))
        check_simulation(horizon, dt, sampling=sampling, n_runs=min(chunk_size, samples) * max(1, procs),
                         fixed_step=True, dt_option="--dt", horizon_option=horizon_from)
        check_disk(samples * ROW_BYTES, plan.path("--out").parent, f"--samples {samples:,} result rows",
                   "give fewer --samples or an --out on a larger disk")
        step = _step(step_text, task)
        moves = step if isinstance(step, list) else ()
        check_window_floor(in_position, moves or np.atleast_1d(step), floor_from)
        study = Study(scheme, inertia, samples, friction, friction_spread, 1.0 if moves else step,
                      horizon, dt, design, grid, seed, chunk_size, criteria, inertia_sampling, sampling,
                      simulator=simulator, moves=moves)
        if simulator == "batch" and sampling is None:
            from ..model.schemes import Plant
            from ..simulation.batch import step_note

            note = step_note(scheme, [Plant(J, friction) for J in (min(study.inertia), max(study.inertia))], dt)
            if note:
                notes.append(note)

        def said():  # once the store and the backend passed their checks: a refusal is one line
            for note in notes:
                click.echo(note, err=True)
            click.echo(f"study: {study.samples} cases in {study.n_chunks} chunks -> {out_path}")

        res = study.run(out_path, backend, workers, scheduler, False if quiet else None, force, before=said)
        click.echo(str(res))
        if verbose:
            click.echo("per inertia bin:\n" + res.by("J").to_string(index=False, float_format=lambda x: f"{x:.4g}"))
        if summary_path:
            plan.put_json("--summary", summary_dict(res, confidence, ci))
        plan.put("--plot", lambda p: res.plot(metric, path=p))
        if map_path:
            x, y = grid
            plan.put("--map-plot", lambda p: res.plot_map(x, y, path=p))
        for p in plan.commit():
            click.echo(f"wrote {p}")
        fr = res.failure_rate(confidence, ci)
        if (confidence, ci) != (0.95, "wilson"):
            click.echo(f"failure rate: {fr}")
        if max_failure_rate is not None and fr.rate > max_failure_rate:
            raise VerificationError(f"failure rate {100 * fr.rate:.3g} % exceeds --max-failure-rate "
                                    f"{100 * max_failure_rate:.3g} % ({fr.failures} of {fr.n} cases fail)")

