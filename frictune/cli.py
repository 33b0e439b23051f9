"""Command line: a thin click layer over the library.

Exit codes (contract): 0 success, 2 bad input or usage, 3 a result that fails its
verification or spec, 1 anything unexpected. Errors are one line, never a traceback
(set ``FRICTUNE_DEBUG=1`` to see one for an unexpected error).
"""

from __future__ import annotations

import os
import sys

import click

from . import __version__
from .errors import FrictuneError


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="frictune")
def app() -> None:
    """Identify friction, tune friction-compensating servo controllers, re-verify by exact simulation."""


def _register() -> None:
    # Each command lives beside the code it drives; this only collects them.
    from . import cli_demo, cli_simulate, cli_verify
    from .identify import cli as identify_cli
    from .tune import cli as tune_cli

    cli_simulate.register(app)
    app.add_command(identify_cli.identify)
    tune_cli.register(app)
    cli_verify.register(app)
    cli_demo.register(app)


_register()


def main(argv: list[str] | None = None) -> int:
    """Run the CLI with ``argv`` and return the exit code (never raises)."""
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
        click.echo(f"error: {exc}", err=True)
        return exc.exit_code
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        return 130
    except Exception as exc:  # noqa: BLE001 - the contract is: no traceback
        if os.environ.get("FRICTUNE_DEBUG"):
            raise
        click.echo(f"unexpected error: {type(exc).__name__}: {exc} (set FRICTUNE_DEBUG=1 for a traceback)", err=True)
        return 1


def run() -> None:  # console-script entry point
    sys.exit(main())
