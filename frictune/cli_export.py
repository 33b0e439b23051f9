"""``frictune export``: the verified sampled controller of a GAINS.json as C99 code."""

from __future__ import annotations

from pathlib import Path

import click


def parse_standstill(text):
    """``--standstill``: None, ``"auto"`` or a band width >= 0 [rad/s] (one-line error otherwise)."""
    from .errors import InputError

    if text is None or isinstance(text, float):
        return text
    if str(text).strip().lower() == "auto":
        return "auto"
    try:
        w = float(text)
    except ValueError:
        raise InputError(f"--standstill {text!r}: give a band width in rad/s (0: the exact law) or 'auto'") from None
    if not (w >= 0 and w != float("inf")):
        raise InputError(f"--standstill {text!r}: the band width must be a finite number >= 0 rad/s")
    return w


def standstill_option(fn):
    """``--standstill W|auto``: Mallon's standstill band (shared by simulate, tune, verify, export)."""
    return click.option(
        "--standstill", default=None, metavar="W|auto", callback=lambda ctx, param, value: parse_standstill(value),
        help="Mallon: band [rad/s] around vhat = 0 in which the compensation blends linearly instead of "
             "switching (no torque chatter at standstill); 'auto' sizes it from the gains so that its stuck "
             "band keeps the final-error spec [default: the gains file's, else 0: the exact switching law].")(fn)


def register(app: click.Group) -> None:
    @app.command("export")
    @click.argument("gains_path", metavar="GAINS.json", type=click.Path(dir_okay=False))
    @click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
                  help="Output folder (created; an existing one is refused unless --force).")
    @click.option("--sample-time", "sample_time", type=float,
                  help="Sample time [s] built into the code  [default: the one GAINS.json was tuned for]")
    @click.option("--name", default="frictune_ctrl", show_default=True,
                  help="Prefix of the C file and function names (a C identifier).")
    @standstill_option
    @click.option("--friction", "friction_spec", help="Model friction (JSON or preset) when GAINS.json has none.")
    @click.option("--delay", type=int, help="Override the verified computation delay [samples], 0 or 1.")
    @click.option("--observer", type=click.Choice(["exact", "euler"]), help="Override the verified discretisation.")
    @click.option("--velocity-filter", type=float, help="Override the verified velocity filter cut-off [Hz].")
    @click.option("--force", is_flag=True, help="Replace an earlier export in --out.")
    def export_cmd(gains_path, out_dir, sample_time, name, standstill, friction_spec, delay, observer,
                   velocity_filter, force):
        """Write the sampled controller that verification ran as self-contained C99 code.

        DIR gets NAME.h and NAME.c (init and step functions, sample time built in, only
        <math.h>, no globals, no allocation), test_vectors.csv (the Python controller's
        readings and torques along sampled closed-loop runs) and README.md. Exit 2 for a
        gains file without a sample time, gains that are not realisable at it, or an
        existing DIR without --force.
        """
        from .export import check_out_dir, export_gains

        out = Path(out_dir)
        check_out_dir(out, force)
        res = export_gains(gains_path, sample_time, name, standstill=standstill, friction=friction_spec,
                           delay=delay, observer=observer, velocity_filter=velocity_filter)
        res.write(out, force)
        click.echo(str(res))
        click.echo(f"wrote {len(res.files)} files to {out}/")
