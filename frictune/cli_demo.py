"""``frictune demo``: the whole pipeline on shipped data, into an output folder."""

from __future__ import annotations

import click


def register(app: click.Group) -> None:
    @app.command("demo")
    @click.option("--out", "out_dir", default="frictune-demo", show_default=True, type=click.Path(file_okay=False),
                  help="Output folder (created; existing files are kept unless --force).")
    @click.option("--force", is_flag=True, help="Overwrite files of an earlier demo in the folder.")
    def demo_cmd(out_dir, force):
        """Fit shipped measurements, tune both schemes over an inertia set, verify, write tables and plots."""
        from .demo import run_demo

        return run_demo(out_dir, force=force, echo=click.echo)
