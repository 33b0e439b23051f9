"""Data shipped with frictune (provenance and citations: docs/data.md)."""

from importlib.resources import files
from pathlib import Path


def path(name: str) -> Path:
    """Filesystem path of a shipped data file or folder, e.g. ``path("emps/DATA_EMPS.mat")``."""
    return Path(str(files(__name__).joinpath(name)))
