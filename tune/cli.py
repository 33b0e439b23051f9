"""``frictune tune``: a thin click layer over :func:`frictune.tune.tune`.

Exit codes: 0 the tuned gains pass verification, 3 they do not (or the NLP failed; the
report and GAINS.json are still written), 2 bad input (before any solve).
"""

from __future__ import annotations

import math
import sys

import click

from ..cli.options import make_sampling, note, parse_in_position, progress, sampling_options, standstill_option
from ..errors import InputError, VerificationError
from ..model.schemes import parse_gains
from ..outputs import OutputPlan


def _eps(text: str) -> tuple[float, ...]:
    """``--eps``: smoothing widths [rad/s], each a positive number of drive-sized magnitude."""
    from ..validate import list_items, real_text

    if not text.strip():
        raise InputError(f"--eps '{text}': give a comma-separated list of widths in rad/s, e.g. 0.05,0.02,0.01")
    eps = tuple(real_text(x, f"--eps {text}", positive=True, unit="rad/s")
                for x in list_items(text, "--eps", "0.05,0.02,0.01"))
    if any(b > a for a, b in zip(eps, eps[1:])):
        raise InputError(f"--eps {text}: the homotopy goes from wide to narrow; give the widths largest first, "
                         "e.g. 0.05,0.02,0.01")
    return eps


#: the sampling rates [Hz] --drive-rate takes
DRIVE_RATES = (1.0, 1e6)


@click.command("tune")
@click.option("--scheme", type=click.Choice(["indri", "mallon"]), required=True, help="Control scheme.")
@click.option("--friction", "friction", default="table1", show_default=True,
              help="Plant friction: a friction JSON (from 'frictune identify') or a preset (table1, table1-symmetric).")
@click.option("--inertia", required=True, help="Inertia set [kg m^2]: lo:hi:n (geometric), a list a,b,c or a file.")
@click.option("--jhat", type=float, default=None, help="Controller's model inertia Jhat [kg m^2]  [default: geometric mean of the set's ends]")
@click.option("--bhat", type=float, default=None, help="Mallon: observer's viscous coefficient [N m s/rad]  [default: mean of the friction's B+ and B-]")
@click.option("--r", "r", type=float, default=None,
              help="Mallon: compensation scale [-]  [default: 1; with --friction-uncertainty the lowest level]")
@click.option("--friction-uncertainty", default=None, help="Also tune for the plant's Fs, Fc scaled: 10% (factors 0.9, 1, 1.1) or a list of factors 0.9,1,1.1  "
                   "[default: the nominal friction only]")
@click.option("--step", type=float, default=1.0, show_default=True,
              help="The largest move q_r - q_0 [rad]; the default move set spans 1e-3 x it to it.")
@click.option("--moves", default=None,
              help="Move sizes [rad]: lo:hi:n (n geometric sizes) or a list a,b,c; each is tuned and verified in both "
                   "--direction(s)  [default: 4 sizes from 1e-3 x --step to --step]")
@click.option("--direction", type=click.Choice(["both", "+", "-"]), default="both", show_default=True,
              help="Step directions tuned and verified (friction is asymmetric).")
@click.option("--horizon", type=float, default=2.0, show_default=True, help="Horizon of the tuning NLP [s] (verification runs --verify-horizon).")
@click.option("--tau-max", type=float, default=None, help="Actuator limit [N m]  [default: 5 max(Fs)]")
@click.option("--saturation", type=click.Choice(["clip", "avoid"]), default="clip", show_default=True,
              help="clip: the drive clips the torque at --tau-max and feeds the observer the clipped torque "
                   "(anti-windup); avoid: the design keeps |tau| below --tau-max on its own (the old behaviour).")
@click.option("--cost", type=click.Choice(["ise", "itae"]), default="ise", show_default=True,
              help="Cost of a scenario: ise (integral of e^2 dt) or itae (integral of t |e| dt), plus --effort.")
@click.option("--objective", type=click.Choice(["worst", "mean"]), default="worst", show_default=True,
              help="What is minimised over the scenarios: the worst cost (min-max) or the mean cost.")
@click.option("--effort", type=float, default=1e-3, show_default=True, help="Weight [-] of the effort term int (tau/tau_max)^2 dt.")
@click.option("--bounds", default=None, help="Gain bounds NAME=LO:HI,... (e.g. L=1:500)  [default: from --drive-rate]")
@click.option("--drive-rate", type=float, default=None,
              help="Drive sampling rate [Hz] for the gain bounds  [default: 1/TS with --sample-time, else 1000]")
@click.option("--rule-margin", type=float, default=1.2, show_default=True, help="Margin [-] on the design rules (observer rule, frozen poles).")
@click.option("--settle", type=float, default=0.5, show_default=True,
              help="Spec: every move in its in-position window within this time [s], and for good.")
@click.option("--in-position", "in_position", default=None,
              help="Spec: the in-position window's floor, in rad or encoder counts (2counts); each move's window is "
                   "max(--band % of the move, this)  [default: 2 encoder counts, or a tenth of the smallest move "
                   "(at most the largest move's band) without an encoder]")
@click.option("--band", type=float, default=2.0, show_default=True,
              help="Spec: the in-position window's part that scales with the move [% of the move].")
@click.option("--max-sensitivity", type=float, default=2.0, show_default=True,
              help="Spec: largest sensitivity peak Ms of the linearised loop at every inertia (with the hold and the "
                   "delay for a drive); inf: not bounded.")
@click.option("--resonance", default=None,
              help="The axis's first resonance, FREQ[,zeta=Z,ratio=R,encoder=motor|load] with FREQ in Hz or rad/s "
                   "(e.g. 100Hz): the Ms bound, the margins and a run of every verified move (the drive's Indri loop on "
                   "the exact sampled simulator, else the batch one) are of this two-mass axis (zeta 0.05, load/motor "
                   "inertia 1, encoder on the motor by default)  "
                   "[default: a rigid axis]")
@click.option("--presliding", default=None,
              help="LuGre presliding the verification also runs every move with: the presliding displacement Fs / "
                   "sigma0 in rad or encoder counts (10counts), bristle damping 0.1 of critical; on the batch "
                   "simulator (the exact one's stiff runs are slower; the NLP keeps the set-valued law, its limit)  "
                   "[default: none]")
@click.option("--final-error", type=float, default=None,
              help="Spec: an extra bound on |final error| [rad]  [default: none, the in-position window]")
@click.option("--overshoot", type=float, default=None, help="Spec: largest overshoot [%]  [default: not checked]")
@click.option("--chatter", type=float, default=None,
              help="Spec: largest number of torque sign changes per second [1/s] after settling, in the sampled loop  "
                   "[default: not checked]")
@click.option("--gap-tol", type=float, default=0.15, show_default=True, help="Largest relative gap [-] between the NLP's cost and the verified one.")
@click.option("--intervals", type=int, default=80, show_default=True,
              help="Shooting intervals per scenario (half of them before the settling time).")
@click.option("--eps", "eps", default="0.05,0.02,0.01", show_default=True, help="Smoothing widths of sgn(v) [rad/s], largest first (the homotopy).")
@click.option("--verify-horizon", type=float, default=None,
              help="Simulated time of the exact verification [s], long enough to see hunting  [default: max(30, 2.5 "
                   "--horizon)]")
@click.option("--start", default=None, help="Starting gains KEY=VALUE,... (e.g. Kp=900,Kv=60,mu=50)  [default: a linear design]")
@click.option("--no-compare", is_flag=True, help="Skip the comparison with the seed / hand gains.")
@click.option("--max-rounds", type=int, default=4, show_default=True,
              help="Rounds of verification in the loop: re-solves acting on what exact verification found.")
@click.option("--no-search", is_flag=True, help="Skip the search between the verification grid's inertias.")
@click.option("--frontier", "frontier", default=None, metavar="AXES",
              help="For a request that cannot be met: trace the trade-off settle:tau_max (worst verified settling "
                   "time against the torque limit); with --plot, plot it.")
@click.option("--verbose", "-v", is_flag=True, help="Print every verification table, not only the summary.")
@click.option("--out", "-o", "out", default=None,
              help="Write the gains JSON here (GAINS.json: read by simulate, study and export).")
@click.option("--table", "table", default=None,
              help="Write the per-scenario verification table (CSV) here.")
@click.option("--plot", "plot", default=None,
              help="Plot all verified responses and torques to this file (PNG, PDF or SVG).")
@click.option("--plot-margins", "plot_margins", default=None,
              help="Plot the sensitivity |S| per inertia (rigid, and with --resonance) against the Ms spec to this "
                   "file (PNG, PDF or SVG).")
@click.option("--force", is_flag=True, help="Overwrite existing output files.")
@click.option("--quiet", "-q", is_flag=True, help="No progress display (the summary is still printed).")
@standstill_option
@sampling_options
@click.pass_context
def tune_cmd(ctx, scheme, friction, inertia, jhat, bhat, r, friction_uncertainty, step, moves, direction, horizon, tau_max,
             saturation, cost, objective, effort, bounds, drive_rate, rule_margin, settle, in_position, band,
             max_sensitivity, resonance, presliding, final_error, overshoot, chatter,
             gap_tol, intervals, eps, verify_horizon, start, no_compare, max_rounds, no_search, frontier, verbose, out,
             table, plot, plot_margins, force, quiet, standstill, sample_time, encoder_counts, encoder_resolution, delay,
             velocity_filter, observer):
    """Tune SCHEME's gains over an inertia set; re-verify them by exact stick-slip simulation.

    With --sample-time the NLP keeps every pole of the loop within 0.6/TS and the gains are
    verified in the sampled, quantised loop too (continuous and sampled side by side).
    Exit code 0 when every verified scenario meets the spec, 3 when not (the report says
    which scenarios fail and why), 2 for bad input.
    """
    from . import tune as run_tune
    from .problem import (Spec, check_verification_size, check_verify_horizon, default_bounds, default_verify_horizon,
                          parse_bounds)

    from ..model.lugre import Presliding
    from ..model.resonance import Resonance
    from ..model.schemes import check_scheme_options
    from ..shooting.method import TuneMethod
    from ..validate import check_band, check_tuning_size, option
    from .problem import parse_inertia_set, parse_scale_set

    if ctx.get_parameter_source("friction") == click.core.ParameterSource.DEFAULT:
        note("tuning for the seed's Table 1 friction (preset table1, the default); give --friction FILE from "
             "'frictune identify' for your drive")
    plan = OutputPlan(force, inputs=(friction, inertia))
    plan.add("--out", out, suffixes=(".json",))
    plan.add("--table", table, suffixes=(".csv",))
    plan.add("--plot", plot, figure=True)
    plan.add("--plot-margins", plot_margins, figure=True)
    from ..model.friction import load_friction

    load_friction(friction)  # the friction file checked (key paths) before anything is built
    option("--step", step, what="rad")  # its sign and zero: TuneProblem says what a step of 0 means
    for name, val in (("--jhat", jhat), ("--horizon", horizon), ("--tau-max", tau_max),
                      ("--drive-rate", drive_rate), ("--settle", settle), ("--final-error", final_error),
                      ("--gap-tol", gap_tol), ("--verify-horizon", verify_horizon)):
        option(name, val, positive=True)
    for name, val in (("--bhat", bhat), ("--r", r), ("--effort", effort), ("--overshoot", overshoot),
                      ("--chatter", chatter)):
        option(name, val, nonnegative=True)
    option("--rule-margin", rule_margin, lo=1.0)
    from ..validate import check_window_floor
    from .problem import parse_moves

    move_set = parse_moves(moves, step if step else 1.0)
    if max_sensitivity is not None and math.isinf(max_sensitivity) and max_sensitivity > 0:
        max_sensitivity = None  # inf: not bounded (Spec checks the rest)
    option("--max-rounds", max_rounds, lo=1, hi=100, integer_=True, what="rounds of verification")
    check_tuning_size(len(parse_inertia_set(inertia, option="--inertia"))
                      * len(parse_scale_set(friction_uncertainty, option="--friction-uncertainty"))
                      * (2 if direction == "both" else 1) * len(move_set), intervals)
    method = TuneMethod(intervals, _eps(eps))
    if max_rounds < 1:
        raise InputError(f"--max-rounds {max_rounds}: give at least 1 round of verification in the loop")
    if frontier is not None:
        from .strategies.frontier import AXES

        axes = [a.strip() for a in frontier.split(":")]
        if len(axes) != 2 or any(a not in AXES for a in axes) or axes[0] == axes[1]:
            raise InputError(f"--frontier '{frontier}': the trade-off curve is settle:tau_max (axes: {', '.join(AXES)})")
    check_scheme_options(scheme, bhat=bhat, r=r, velocity_filter=velocity_filter)
    sampling = make_sampling(sample_time, encoder_counts, encoder_resolution, delay, velocity_filter, observer)
    if chatter is not None and sampling is None:
        raise InputError("--chatter is checked in the sampled loop: it needs --sample-time (the drive's period)")
    check_verify_horizon(verify_horizon or default_verify_horizon(horizon), horizon)
    check_verification_size(verify_horizon or default_verify_horizon(horizon), sampling, horizon)  # before the NLP runs
    spec = Spec(settle=settle, final_error=final_error, band=check_band(band), overshoot=overshoot, chatter=chatter,
                gap_tol=gap_tol, in_position=parse_in_position(in_position, sampling), max_sensitivity=max_sensitivity)
    check_window_floor(spec.in_position, move_set)  # the problem's rule, before the NLP is built
    dirs = {"both": (1.0, -1.0), "+": (1.0,), "-": (-1.0,)}[direction]
    start_gains = parse_gains(start, scheme, option="--start") if start else None
    opts = dict(Jhat=jhat, bhat=bhat, r=r, step=step, moves=None if moves is None else move_set, directions=dirs,
                horizon=horizon, tau_max=tau_max, saturation=saturation, cost=cost,
                objective=objective, effort=effort, drive_rate=drive_rate, rule_margin=rule_margin,
                verify_horizon=verify_horizon, standstill=standstill or 0.0,
                resonance=None if resonance is None else Resonance.parse(resonance),
                presliding=None if presliding is None else Presliding.parse(presliding, sampling.step if sampling else 0.0))
    if drive_rate is not None and not DRIVE_RATES[0] <= drive_rate <= DRIVE_RATES[1]:
        raise InputError(f"--drive-rate {drive_rate:g} Hz: a servo drive samples at {DRIVE_RATES[0]:g} Hz to "
                         f"{DRIVE_RATES[1]:g} Hz (the gain bounds follow it); check the unit")
    if bounds or start_gains:
        # parse against the default bounds so the names and ranges are checked before the solve
        from ..model.friction import load_friction
        from .problem import TuneProblem

        pr0 = TuneProblem(scheme, load_friction(friction), inertia, Jhat=jhat, drive_rate=drive_rate,
                          sampling=sampling).resolve()  # the defaults filled in (a spec keeps them None)
        box = default_bounds(scheme, pr0.Jhat, pr0.drive_rate)
        if bounds:
            box = opts["bounds"] = parse_bounds(bounds, scheme, box)
        outside = [f"{k}={v:g} (bounds {box[k][0]:g}:{box[k][1]:g})" for k, v in (start_gains or {}).items()
                   if k in box and not box[k][0] <= v <= box[k][1]]
        if outside:
            raise InputError(f"--start {', '.join(outside)}: a starting gain outside its bounds; give one inside "
                             "--bounds, or widen them")
    with progress(quiet, "tuning...") as shown:
        res = run_tune(scheme, friction, inertia, spec=spec, friction_uncertainty=friction_uncertainty,
                       start=start_gains, compare=not no_compare, progress=shown, sampling=sampling,
                       max_rounds=max_rounds, search=not no_search, frontier=frontier is not None,
                       method=method, **opts)
    click.echo(res.report() if verbose else str(res))
    if out:
        plan.put_json("--out", res.to_dict())
    if table:
        tab = res.verification.table if res.sampled is None else res.side_by_side()
        plan.put("--table", lambda tmp: tab.to_csv(tmp, index=False))
    plan.put("--plot", lambda tmp: res.plot_frontier(tmp) if frontier is not None else res.plot(tmp))
    plan.put("--plot-margins", lambda tmp: res.plot_margins(tmp))
    for p in plan.commit():
        click.echo(f"wrote {p}")
    sys.stdout.flush()
    if not res.passed:  # the outputs are written; the reason goes to stderr with exit 3
        raise VerificationError(f"the tuned gains do not pass verification: {res.reason or 'see the report above'}")
    return 0


def register(app) -> None:
    """Add ``tune`` to the ``frictune`` command group."""
    app.add_command(tune_cmd)
