"""``frictune identify static``: a thin click layer over :func:`read_static` and :func:`fit_static`."""

from __future__ import annotations

import click

from frictune.errors import InputError
from frictune.outputs import atomic_write, check_writable, write_json

from .models import MODELS
from .readers import TORQUE_UNITS, VELOCITY_UNITS, read_static
from .static import fit_static


def _beta(value: str) -> float | None:
    if value.strip().lower() == "free":
        return None
    try:
        b = float(value)
    except ValueError:
        raise InputError(f"--beta must be 'free' or a positive number, got '{value}'") from None
    if not (b > 0 and b < float("inf")):
        raise InputError(f"--beta must be 'free' or a positive number, got '{value}'")
    return b


@click.command("static")
@click.argument("data", nargs=-1, required=True, metavar="DATA...")
@click.option("--out", "-o", type=click.Path(dir_okay=False), help="Write the friction JSON here.")
@click.option("--csv", "csv_out", type=click.Path(dir_okay=False), help="Write the parameter table as CSV here.")
@click.option("--plot", "plot_out", type=click.Path(dir_okay=False), help="Draw data, fits and residuals (PNG, PDF, SVG).")
@click.option("--model", type=click.Choice(MODELS), default="stribeck", show_default=True,
              help="Stribeck + Coulomb + viscous, or Coulomb + viscous.")
@click.option("--beta", "beta_", default="1", show_default=True, help="Stribeck exponent: a number (fixed) or 'free'.")
@click.option("--offset/--no-offset", default=False, show_default=True, help="Fit a constant offset torque.")
@click.option("--symmetric", is_flag=True, help="One curve for both directions (also for one-direction data).")
@click.option("--velocity-col", help="Velocity column (default: velocity, vel, v, qd, dq, omega, speed ...).")
@click.option("--torque-col", help="Torque column (default: torque, tau, force, f, u ...).")
@click.option("--velocity-unit", help=f"Velocity unit: {', '.join(VELOCITY_UNITS)} (default: from the header, else rad/s).")
@click.option("--torque-unit", help=f"Torque unit: {', '.join(TORQUE_UNITS)} (default: from the header, else N m).")
@click.option("--nominal-torque", type=float, help="Nominal torque [N m] for torque in % (screw-drive data: 9.84e-3).")
@click.option("--delimiter", help="CSV field separator (default: sniffed).")
@click.option("--negate", is_flag=True, help="Flip the sign of velocity and torque (e.g. recorder sign conventions).")
@click.option("--samples", type=click.Choice(["mean", "all"]), default="mean", show_default=True,
              help="Recorder runs: one mean point per run, or every steady sample.")
@click.option("--force", is_flag=True, help="Overwrite existing output files.")
@click.option("--quiet", "-q", is_flag=True, help="Do not print the table.")
def static(data, out, csv_out, plot_out, model, beta_, offset, symmetric, velocity_col, torque_col, velocity_unit,
           torque_unit, nominal_torque, delimiter, negate, samples, force, quiet) -> int:
    """Fit asymmetric Stribeck friction to steady-state (velocity, torque) points.

    DATA is a CSV table (one row per steady speed), or EPOS recorder runs: a folder, a
    glob or several files, one constant speed each. Prints the Table 1 layout (per
    direction and symmetric, +- 95 % intervals) and writes the friction JSON that
    'frictune simulate' and 'tune' read.
    """
    outs = [p for p in (out, csv_out, plot_out) if p]
    if len(set(outs)) < len(outs):
        raise InputError("--out, --csv and --plot must be different files")
    for p in outs:
        check_writable(p, force)
    b = _beta(beta_)
    points = read_static(list(data), velocity_col=velocity_col, torque_col=torque_col, velocity_unit=velocity_unit,
                         torque_unit=torque_unit, nominal_torque=nominal_torque, delimiter=delimiter, negate=negate,
                         reduce=samples)
    fit = fit_static(points, model=model, beta=b, offset=offset, symmetric_only=symmetric)
    if not quiet:
        click.echo(str(fit))
        for note in points.notes:
            click.echo(f"note: {note}")
    if out:
        write_json(out, fit.to_dict(), force)
    if csv_out:
        atomic_write(csv_out, lambda tmp: fit.to_frame().to_csv(tmp, index=False), force)
    if plot_out:
        atomic_write(plot_out, lambda tmp: fit.plot(tmp), force)
    if not quiet:
        for p in outs:
            click.echo(f"wrote {p}")
    return 0


def register(group) -> None:
    """Add ``static`` to the ``identify`` group."""
    group.add_command(static)
