"""``frictune demo``: the whole pipeline on shipped data, into an output folder."""

from __future__ import annotations

import click

from .options import force_option, out_option, progress, quiet_option, verbose_option


def register(app: click.Group) -> None:
    @app.command("demo")
    @out_option("out_dir", "Output folder (created; existing files are kept unless --force).",
                default="frictune-demo", show_default=True, type=click.Path(file_okay=False))
    @force_option("Overwrite files of an earlier demo in the folder.")
    @quiet_option("No progress lines (the summary is still printed).")
    @verbose_option("Also print the full reports: the identification table and every verification table.")
    def demo_cmd(out_dir, force, quiet, verbose):
        """Fit shipped measurements, tune both schemes over an inertia set, verify, write tables and plots.

        Prints one progress line per step (a live status on a terminal) and a summary of
        what was found, with where the full reports were written (report-<scheme>.txt).
        Exit 0 when every tuned design passes verification, 3 when one does not.
        """
        from ..studies.demo import run_demo

        lines: list[str] = []
        with progress(quiet, "demo...") as prog:  # the summary after the live status has gone
            code = run_demo(out_dir, force=force, echo=lines.append, progress=prog, verbose=verbose)
        for line in lines:
            click.echo(line)
        return code
