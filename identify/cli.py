"""``frictune identify static|dynamic``: each sub-command registers itself from its module."""

import click


@click.group(no_args_is_help=True)
def identify() -> None:
    """Identify friction (and inertia) from measurements."""


from .dynamic import cli as dynamic_cli  # noqa: E402
from .static import cli as static_cli  # noqa: E402

static_cli.register(identify)
dynamic_cli.register(identify)
