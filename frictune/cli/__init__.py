"""Command line: a thin click layer over the library.

Exit codes (contract): 0 success, 2 bad input or usage, 3 a result that fails its
verification or spec, 1 anything unexpected. Errors are one line, never a traceback
(set ``FRICTUNE_DEBUG=1`` to see one for an unexpected error).
"""

from __future__ import annotations

import importlib
import os
import sys

import click

from .. import __version__
from ..errors import FrictuneError


#: Each command lives in its own module (the core's here in frictune/cli/, identify's and
#: tune's beside their code), imported only when the command runs or its own help is asked
#: for: name -> (module, its ``register(group)`` function or
#: the command object's name, the one-line summary ``frictune --help`` lists; a test holds it
#: to the first line of the command's own help)
COMMANDS = {
    "simulate": ("frictune.cli.simulate", "register",
                 "Simulate a step response with the true, set-valued friction and print its metrics."),
    "identify": ("frictune.identify.cli", "identify", "Identify friction (and inertia) from measurements."),
    "tune": ("frictune.tune.cli", "register",
             "Tune SCHEME's gains over an inertia set; re-verify them by exact stick-slip simulation."),
    "study": ("frictune.cli.study", "register",
              "Robustness study of the gains in GAINS.json: Monte Carlo or grid over inertias, friction and steps."),
    "demo": ("frictune.cli.demo", "register",
             "Fit shipped measurements, tune both schemes over an inertia set, verify, write tables and plots."),
    "export": ("frictune.cli.export", "register",
               "Write the sampled controller that verification ran as self-contained C99 code."),
}


class LazyGroup(click.Group):
    """click's lazy-loading group (click docs, "Lazily Loading Subcommands"): a command's
    module is imported when the command is looked up, and the command list shows the
    summaries of :data:`COMMANDS`, so ``frictune --help`` imports none of them."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*super().list_commands(ctx), *COMMANDS})

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name in COMMANDS and name not in self.commands:
            module, attr, _ = COMMANDS[name]
            mod = importlib.import_module(module)
            if attr == "register":
                mod.register(self)
            else:
                self.add_command(getattr(mod, attr), name)
        return super().get_command(ctx, name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        names = self.list_commands(ctx)
        limit = formatter.width - 6 - max(len(n) for n in names)  # one line each, as click's own list
        rows = [(n, (click.Command(n, help=COMMANDS[n][2]) if n in COMMANDS else self.commands[n])
                 .get_short_help_str(limit)) for n in names]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="frictune")
def app() -> None:
    """Identify friction, tune friction-compensating servo controllers, re-verify by exact simulation."""


#: Notes collected while :func:`main` runs a command (None: say them at once).
_NOTES: list[str] | None = None


def note(text: str) -> None:
    """A one-line note about the command line itself (a default worth knowing). Under
    :func:`main` it is said once after the command, with the warnings, so that a bad-input
    error stays the only line."""
    line = f"note: {text}"
    if _NOTES is None:
        click.echo(line, err=True)
    elif line not in _NOTES:
        _NOTES.append(line)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI with ``argv`` and return the exit code (never raises).

    Library warnings (numpy, scipy, ...) are not printed raw: each kind is said once, in
    the tool's words, after the command, and so are the notes of :func:`note` (neither
    after a bad-input error: its one line is the answer).
    """
    from .notices import translated_warnings

    global _NOTES
    _NOTES = []
    try:
        with translated_warnings() as warned:
            code = _run(argv)
    finally:
        said, _NOTES = _NOTES, None
    if code != 2:
        for line in said + warned:
            click.echo(line, err=True)
    return code


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _run(argv: list[str] | None) -> int:
    try:
        rv = app.main(args=argv, prog_name="frictune", standalone_mode=False)
        return int(rv) if isinstance(rv, int) else 0
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.UsageError as exc:
        hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
        click.echo(f"error: {exc.format_message()}{hint}", err=True)
        return 2
    except click.ClickException as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        return exc.exit_code or 2
    except click.Abort:
        click.echo("aborted", err=True)
        return 1
    except FrictuneError as exc:
        click.echo(f"error: {_one_line(exc)}", err=True)
        return exc.exit_code
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        return 130
    except Exception as exc:  # noqa: BLE001 - the contract is: no traceback
        if os.environ.get("FRICTUNE_DEBUG"):
            raise
        click.echo(f"unexpected error: {type(exc).__name__}: {_one_line(exc)[:300]} (set FRICTUNE_DEBUG=1 for a "
                   "traceback)", err=True)
        return 1


def run() -> None:  # console-script entry point
    sys.exit(main())
