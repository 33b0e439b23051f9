"""Old name of :mod:`frictune.cli_study` (the ``frictune study`` command was ``frictune
verify`` before 0.2): kept so that old imports work until 0.3."""

from .cli_study import ROW_BYTES, parse_gain_grid, register  # noqa: F401
