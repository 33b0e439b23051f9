"""``frictune identify static``: a thin click layer over :func:`read_static` and :func:`fit_static`."""

from __future__ import annotations

import click

from frictune.errors import VerificationError
from frictune.outputs import OutputPlan
from frictune.validate import option, parse_beta

from ..models import MODELS
from ..readers.steady import TORQUE_UNITS, VELOCITY_UNITS, read_static, suspicious_units
from .fit import fit_static


@click.command("static")
@click.argument("data", nargs=-1, required=True, metavar="DATA...")
@click.option("--out", "-o", type=click.Path(dir_okay=False),
              help="Write the friction JSON here (read by simulate, tune and study).")
@click.option("--table", "csv_out", type=click.Path(dir_okay=False), help="Write the parameter table (CSV) here.")
@click.option("--plot", "plot_out", type=click.Path(dir_okay=False),
              help="Draw data, fits and residuals (PNG, PDF or SVG).")
@click.option("--model", type=click.Choice(MODELS), default="stribeck", show_default=True,
              help="Friction model: stribeck (Stribeck + Coulomb + viscous) or coulomb-viscous.")
@click.option("--beta", "beta_", default="1", show_default=True,
              help="Stribeck exponent [-]: a fixed number in (0, 10] or 'free' (fitted).")
@click.option("--offset/--no-offset", default=False, show_default=True, help="Fit a constant offset torque [N m].")
@click.option("--symmetric/--asymmetric", default=False, show_default=True,
              help="One curve for both directions (also for one-direction data), or one per direction.")
@click.option("--velocity-col", help="Velocity column  [default: the first of velocity, vel, v, qd, dq, omega, speed "
              "...]")
@click.option("--torque-col", help="Torque column  [default: the first of torque, tau, force, f, u ...]")
@click.option("--velocity-unit", help=f"Velocity unit: {', '.join(VELOCITY_UNITS)}  [default: from the header, else "
              "rad/s]")
@click.option("--torque-unit", help=f"Torque unit: {', '.join(TORQUE_UNITS)}  [default: from the header, else N m]")
@click.option("--nominal-torque", type=float,
              help="Nominal torque [N m] for torque in % (screw-drive data: 9.84e-3)  [default: none]")
@click.option("--delimiter", help="CSV field separator  [default: sniffed]")
@click.option("--negate", is_flag=True, help="Flip the sign of velocity and torque (e.g. recorder sign conventions).")
@click.option("--flip-torque", is_flag=True,
              help="Flip the sign of the torque only (a drive that records it opposite to the velocity).")
@click.option("--points", "samples", type=click.Choice(["mean", "all"]), default="mean", show_default=True,
              help="Recorder runs: one mean point per run, or every steady sample.")
@click.option("--force", is_flag=True, help="Overwrite existing output files.")
@click.option("--quiet", "-q", is_flag=True, help="Do not print the table (only warnings, errors and the files "
              "written).")
def static(data, out, csv_out, plot_out, model, beta_, offset, symmetric, velocity_col, torque_col, velocity_unit,
           torque_unit, nominal_torque, delimiter, negate, flip_torque, samples, force, quiet) -> int:
    """Fit asymmetric Stribeck friction to steady-state (velocity, torque) points.

    DATA is a CSV table (one row per steady speed), or EPOS recorder runs: a folder, a
    glob or several files, one constant speed each. Prints the Table 1 layout (per
    direction and symmetric, +- 95 % intervals) and writes the friction JSON that
    'frictune simulate' and 'tune' read.

    Exit 2 when the data cannot determine the model (constant torque, friction opposing
    the motion, fewer distinct speeds than parameters); exit 3 when the fit exists but is
    implausible (a Stribeck velocity outside the measured speeds, speeds that look like
    rpm under rad/s): the outputs are written and the reason is printed.
    """
    plan = OutputPlan(force, inputs=data)
    plan.add("--out", out, suffixes=(".json",))
    plan.add("--table", csv_out, suffixes=(".csv",))
    plan.add("--plot", plot_out, figure=True)
    option("--nominal-torque", nominal_torque, positive=True, what="N m")
    b = parse_beta(beta_)
    points = read_static(list(data), velocity_col=velocity_col, torque_col=torque_col, velocity_unit=velocity_unit,
                         torque_unit=torque_unit, nominal_torque=nominal_torque, delimiter=delimiter, negate=negate,
                         reduce=samples)
    if flip_torque:
        points.torque = -points.torque
        points.notes.append("torque sign flipped (--flip-torque)")
    fit = fit_static(points, model=model, beta=b, offset=offset, symmetric_only=symmetric)
    units = [] if velocity_unit else suspicious_units(points)
    if units:  # kept with the model, like the fit's own warnings
        fit.friction.meta["warnings"] = list(fit.friction.meta.get("warnings", [])) + units
    implausible = list(fit.implausible) + units
    if not quiet:
        click.echo(str(fit))
        for note in points.notes:
            click.echo(f"note: {note}")
    plan.put_json("--out", fit.to_dict())
    plan.put("--table", lambda tmp: fit.to_pandas().to_csv(tmp, index=False))
    plan.put("--plot", lambda tmp: fit.plot(tmp))
    for p in plan.commit():
        click.echo(f"wrote {p}")
    if implausible:
        raise VerificationError("the fit is implausible: " + "; ".join(implausible))
    return 0


def register(group) -> None:
    """Add ``static`` to the ``identify`` group."""
    group.add_command(static)
