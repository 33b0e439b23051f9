"""``frictune export``: the verified sampled controller of a GAINS.json as C99 code."""

from __future__ import annotations

from pathlib import Path

import click

from .options import force_option, out_option, parse_standstill, standstill_option

__all__ = ["register", "parse_standstill", "standstill_option"]


def register(app: click.Group) -> None:
    @app.command("export")
    @click.argument("gains_path", metavar="GAINS.json", type=click.Path(dir_okay=False))
    @out_option("out_dir", "Output folder (created; an existing one is refused unless --force).", required=True,
                type=click.Path(file_okay=False))
    @click.option("--sample-time", "sample_time", type=float,
                  help="Controller sample time [s] built into the code  [default: the one GAINS.json was tuned for]")
    @click.option("--name", default="frictune_ctrl", show_default=True,
                  help="Prefix of the C file and function names (a C identifier).")
    @standstill_option
    @click.option("--friction", "friction_spec",
                  help="Model friction of the compensation and the test runs: a friction JSON or a preset  "
                       "[default: the one stored in GAINS.json; required when it has none]")
    @click.option("--delay", type=int, help="Computation delay [samples], 0 to 3  [default: the verified one]")
    @click.option("--observer", type=click.Choice(["exact", "euler"]),
                  help="Discretisation of the observer state  [default: the verified one]")
    @click.option("--velocity-filter", type=float,
                  help="Indri: velocity filter cut-off [Hz]  [default: the verified one]")
    @force_option("Replace an earlier export in --out.")
    def export_cmd(gains_path, out_dir, sample_time, name, standstill, friction_spec, delay, observer,
                   velocity_filter, force):
        """Write the sampled controller that verification ran as self-contained C99 code.

        DIR gets NAME.h and NAME.c (init and step functions, sample time built in, only
        <math.h>, no globals, no allocation), test_vectors.csv (the Python controller's
        readings and torques along sampled closed-loop runs) and README.md. Exit 2 for a
        gains file without a sample time, gains that are not realisable at it, or an
        existing DIR without --force.
        """
        from ..codegen.export import check_out_dir, export_gains

        out = Path(out_dir)
        inputs = (gains_path, friction_spec)
        check_out_dir(out, force, inputs)
        res = export_gains(gains_path, sample_time, name, standstill=standstill, friction=friction_spec,
                           delay=delay, observer=observer, velocity_filter=velocity_filter)
        res.write(out, force, inputs)
        click.echo(str(res))
        click.echo(f"wrote {len(res.files)} files to {out}/")
