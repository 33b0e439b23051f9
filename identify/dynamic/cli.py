"""``frictune identify dynamic``: a thin click layer over :func:`fit_dynamic`."""

from __future__ import annotations

import click

from frictune.errors import InputError
from frictune.outputs import OutputPlan
from frictune.validate import option, parse_beta, parse_pairs

from ..models import DYNAMIC_DEFAULT as DEFAULT
from ..models import LAWS, MODELS, ModelSpec
from ..readers.timeseries import check_record, emps_record, read_timeseries
from .protocol import check_validation_record


#: Shorthands for the shipped EMPS benchmark records.
SHIPPED = {"emps": "estimation", "emps-pulses": "validation"}


def _read(spec: str, cols: dict, scale: float):
    if spec in SHIPPED:
        return emps_record(SHIPPED[spec])
    return read_timeseries(spec, **cols, torque_scale=scale)


def _segment(text: str | None):
    if text is None:
        return None
    from frictune.validate import real_text

    try:
        a, b = text.split(":")
        a, b = (float(a) if a.strip() else None, float(b) if b.strip() else None)
    except ValueError:
        raise InputError(f"--segment must be START:STOP in seconds (either may be empty), got '{text}'") from None
    a, b = (None if x is None else real_text(str(x), f"--segment {text}", unit="s") for x in (a, b))
    if a is not None and b is not None and not a < b:
        raise InputError(f"--segment {text}: the start must be before the end (START:STOP in seconds)")
    return a, b


def _fixed(items: tuple[str, ...]) -> dict[str, float]:
    return parse_pairs(items, "--fix", form="NAME=VALUE", example="J=95")


def _interval(text: str) -> int | None:
    if text == "single":
        return None
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k < 1:
        raise InputError(f"--interval must be a positive number of samples or 'single', got '{text}'")
    return k


@click.command("dynamic", no_args_is_help=True)
@click.argument("data", nargs=-1, required=True)
@click.option("--out", "-o", "out", type=click.Path(dir_okay=False), help="Write the friction JSON (+ J, stderr) here.")
@click.option("--time-col", "time_col", default=None, help="Time column [s]  [default: t]")
@click.option("--position-col", "position_col", default=None, help="Position column [rad or m]  [default: q]")
@click.option("--torque-col", "torque_col", default=None, help="Torque/force column [N m or N]  [default: tau]")
@click.option("--velocity-col", "velocity_col", default=None,
              help="Measured velocity column, if any  [default: none, differenced position]")
@click.option("--torque-scale", type=float, default=1.0, show_default=True, help="Factor on the torque column [-, or e.g. N/V].")
@click.option("--model", type=click.Choice(MODELS), default=None, help=f"Friction model.  [default: {DEFAULT.kind}]")
@click.option("--symmetric/--asymmetric", default=None,
              help="One parameter set for both directions, or one per direction.  "
                   f"[default: {'--symmetric' if DEFAULT.symmetric else '--asymmetric'}]")
@click.option("--offset/--no-offset", default=None,
              help="Identify a constant offset torque (an asymmetric model cannot have one).  "
                   "[default: --offset with --symmetric, else --no-offset]")
@click.option("--law", type=click.Choice(LAWS), default="exact", show_default=True,
              help="exact: set-valued stick reached by a homotopy; smooth: tanh(v/eps) as the tuning NLP.")
@click.option("--initial-state", "start", type=click.Choice(["measured", "free"]), default="measured", show_default=True,
              help="Initial state: measured position and first-difference velocity (as a simulation starts), or fitted.")
@click.option("--beta", default="1", show_default=True,
              help="Stribeck exponent [-]: a fixed number in (0, 10] or 'free' (fitted).")
@click.option("--fix", multiple=True, metavar="NAME=VALUE", help="Hold a parameter fixed (repeatable), e.g. J=95.")
@click.option("--init", "init", default=None,
              help="Starting friction JSON (e.g. a static fit); its J is used too  [default: a guess from the data]")
@click.option("--jhat", "J0", type=float, default=None,
              help="Starting value of the inertia being fitted [kg m^2, or kg]  [default: --init's J, else from "
                   "the data]")
@click.option("--segment", default=None, metavar="START:STOP",
              help="Time window [s] of each record (either end may be empty)  [default: the whole record]")
@click.option("--decimate", type=int, default=1, show_default=True, help="Keep every n-th sample.")
@click.option("--interval", "interval", default="50", show_default=True, help="Samples per shooting interval, or 'single'.")
@click.option("--eps", type=float, default=None,
              help="--law smooth: width of tanh(v/eps) [rad/s or m/s]  [default: 1 % of the 95th-percentile speed]")
@click.option("--substeps", type=int, default=None,
              help="Steps per sample  [default: 1 for the exact law, from the stiffness for the smooth law]")
@click.option("--hessian", type=click.Choice(["auto", "exact", "gauss-newton"]), default="auto", show_default=True,
              help="Hessian given to IPOPT: exact, or Gauss-Newton J_r^T J_r; auto is exact (fewest iterations "
                   "open and closed loop).")
@click.option("--closed-loop/--open-loop", "closed_loop", default=None,
              help="Fit in the record's known PD loop (reference in, force fitted: input error) or from the measured "
                   "torque (position fitted)  [default: --closed-loop when every record carries its loop (EMPS), "
                   "else --open-loop]")
@click.option("--max-iter", type=int, default=200, show_default=True, help="Largest number of IPOPT iterations per "
              "solve.")
@click.option("--plot", "plot", type=click.Path(dir_okay=False), default=None,
              help="Save the fit plot here (PNG, PDF or SVG).")
@click.option("--validate", "validate", default=None,
              help="A second record (same columns, units, sampling): its open-loop exact-simulation score is printed and stored.")
@click.option("--force", is_flag=True, help="Overwrite existing output files.")
def dynamic(data, out, time_col, position_col, torque_col, velocity_col, torque_scale, model, symmetric, offset, law,
            start, beta, fix, init, J0, segment, decimate, interval, eps, substeps, hessian, closed_loop, max_iter, plot,
            validate, force):
    """Identify inertia and friction from time series DATA (.csv or .mat) by multiple shooting.

    Several DATA files are fitted together (shared parameters). EMPS benchmark files are
    read with their own conventions (force = gtau*vir, the PD loop kept for validation);
    'emps' and 'emps-pulses' name the shipped ones.
    """
    from rich.console import Console

    from .solve import fit_dynamic

    plan = OutputPlan(force, inputs=(*data, init, validate))
    plan.add("--out", out, suffixes=(".json",))
    plan.add("--plot", plot, figure=True)
    # solver options checked before a solver sees them (0 is not "automatic", -5 not an IPOPT dump)
    option("--max-iter", max_iter, lo=1, hi=100_000, integer_=True, what="IPOPT iterations")
    option("--substeps", substeps, lo=1, hi=1000, integer_=True, what="RK4 steps per sample",
           hint="leave it out to choose it from the stiffness")
    option("--decimate", decimate, lo=1, hi=1_000_000, integer_=True, what="keep every n-th sample")
    option("--jhat", J0, positive=True, what="starting inertia")
    option("--eps", eps, positive=True, what="smoothing width of sgn(v)")
    if eps is not None and law != "smooth":  # the exact law has no width: it would be ignored
        raise InputError(f"--eps is the width of --law smooth; the {law} law has none: leave it out or give "
                         "--law smooth")
    option("--torque-scale", torque_scale, what="factor on the torque column")
    if torque_scale == 0:
        raise InputError("--torque-scale 0 would make the torque vanish; give the drive's factor (e.g. N/V)")
    if init is not None:  # checked before the records are read (its J is the starting inertia)
        from frictune.model.friction import load_friction

        load_friction(init)
    symmetric = DEFAULT.symmetric if symmetric is None else symmetric
    spec = ModelSpec(kind=model or DEFAULT.kind, beta=parse_beta(beta), offset=symmetric if offset is None else offset,
                     symmetric=symmetric)
    from .solve import check_fixed

    fixed = check_fixed(spec, _fixed(fix))  # before the records are read
    window = _segment(segment)
    cols = {"time": time_col, "position": position_col, "torque": torque_col, "velocity": velocity_col}
    records = [_read(d, cols, torque_scale) for d in data]
    if closed_loop is None:
        closed_loop = all(r.loop is not None for r in records)
    val_rec = _read(validate, cols, torque_scale) if validate else None
    if val_rec is not None:
        check_record(val_rec)
        check_validation_record(records[0], val_rec)
    err = Console(stderr=True)
    with err.status(f"multiple-shooting fit of {len(records)} record(s)..."):
        fit = fit_dynamic(
            records, spec, J0=J0, init=init, fixed=fixed, segment=window, decimate=decimate,
            interval=_interval(interval), law=law, eps=eps, substeps=substeps, hessian=hessian, max_iter=max_iter,
            closed_loop=closed_loop, start=start,
        )
        report = fit.validate(val_rec) if val_rec is not None else None
    click.echo(fit.fit_report())
    result = fit.to_dict()
    if report is not None:
        summary = {k: report[k] for k in ("record", "closed_loop", "position", "velocity", "force", "inverse_force")}
        summary["simulation"] = report["protocol"].summary()
        summary["estimation_simulation"] = fit.score(records[0]).summary()
        result["validation"] = summary
        click.echo(f"simulation score (exact simulator, open loop from the measured torque): "
                   f"{summary['estimation_simulation']['score_x1000']:.4g} on {records[0].name}; "
                   f"{report['protocol']}")
        if report["closed_loop"]:
            click.echo(
                f"closed-loop simulation of the fitted model in the record's PD loop, relative errors: position "
                f"{report['position']:.4g} %, velocity {report['velocity']:.4g} %, force {report['force']:.4g} % "
                f"(inverse model force {report['inverse_force']:.4g} %)"
            )
    plan.put("--plot", lambda tmp: fit.plot(tmp, validation=report))
    plan.put_json("--out", result)
    for p in plan.commit():
        click.echo(f"{'plot' if p == plan.path('--plot') else 'parameters'} written to {p}")
    return 0


def register(app: click.Group) -> None:
    """Add ``dynamic`` to the ``identify`` group."""
    app.add_command(dynamic)
