"""Where the compiled simulator's machine code is kept: a per-user cache folder, never the
installed package.

numba caches a ``cache=True`` function beside its module (``__pycache__`` of the installed
package) whenever it can write there. For an installed frictune that put files in
site-packages that pip does not know about: they stayed after ``pip uninstall`` and made
``site-packages/frictune`` a namespace package that shadowed a later editable install.
:func:`configure`, called by :mod:`frictune.simulation.engine` before its kernels are
defined, points numba's cache folder (``numba.config.CACHE_DIR``, which numba reads when a
cached function is defined) at, in this order:

1. ``FRICTUNE_CACHE_DIR``, when set;
2. ``NUMBA_CACHE_DIR``, numba's own setting, when set;
3. the user's cache folder (platformdirs: ``$XDG_CACHE_HOME/frictune`` or
   ``~/.cache/frictune`` on Linux, ``~/Library/Caches/frictune`` on macOS,
   ``%LOCALAPPDATA%\\frictune\\Cache`` on Windows), sub-folder ``numba``.

numba keeps a sub-folder per source folder in it, so installs of different versions do
not mix. The chosen folder is also set as ``NUMBA_CACHE_DIR`` in this process's
environment (numba re-reads its settings from the environment at every compilation, and
worker processes inherit it), so other numba code in the same process caches there too.

Where the folder cannot be created or written (a service account without a home, a
read-only container), caching is switched off for the simulator, so that numba does not
fall back to the package folder, and one line on stderr says so and names
``FRICTUNE_CACHE_DIR``: every process then compiles the simulator again (10-30 s).
"""

from __future__ import annotations

import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

__all__ = ["ENV", "CacheLocation", "locate", "configure"]

#: The environment variable that chooses the cache folder.
ENV = "FRICTUNE_CACHE_DIR"


@dataclass(frozen=True)
class CacheLocation:
    """The cache folder of the compiled simulator and whether it is used.

    Attributes
    ----------
    path : Path
        The folder numba caches into.
    source : str
        What chose it (``"FRICTUNE_CACHE_DIR"``, ``"NUMBA_CACHE_DIR"`` or ``"user cache folder"``).
    enabled : bool
        The folder could be created and written: the compiled code is cached on disk.
    problem : str or None
        Why it cannot be used (the operating system's words), when not ``enabled``.
    """

    path: Path
    source: str
    enabled: bool = True
    problem: str | None = None

    def message(self) -> str:
        """The one line said when the cache cannot be used."""
        where = "the user's cache folder" if self.source == "user cache folder" else f"set by {self.source}"
        return (f"warning: the compiled simulator cannot be cached in {self.path} ({self.problem}; {where}): every "
                f"process compiles it again (10-30 s); set {ENV} to a writable folder")


def locate(environ: Mapping[str, str] | None = None) -> tuple[Path, str]:
    """The cache folder the settings in ``environ`` (default ``os.environ``) choose, and which
    setting chose it (nothing is created)."""
    env = os.environ if environ is None else environ
    for name in (ENV, "NUMBA_CACHE_DIR"):
        value = env.get(name, "").strip()
        if value:
            return Path(os.path.abspath(os.path.expanduser(value))), name
    from platformdirs import user_cache_dir

    return Path(user_cache_dir("frictune", appauthor=False)) / "numba", "user cache folder"


def _usable(path: Path) -> str | None:
    """Create ``path`` and a file in it; None when that works, else why not."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    return None


_CONFIGURED: CacheLocation | None = None


def configure(environ: Mapping[str, str] | None = None, stream=None) -> CacheLocation:
    """Point numba's cache at :func:`locate`'s folder, or report that none can be written.

    Called once per process, before the simulator's kernels are defined (later calls
    return the first answer). When the folder is not usable, one line goes to ``stream``
    (default stderr) and the returned location is not ``enabled``: the kernels are then
    compiled without ``cache=True``.
    """
    global _CONFIGURED
    if _CONFIGURED is not None:
        return _CONFIGURED
    path, source = locate(environ)
    problem = _usable(path)
    if problem is None:
        import numba

        numba.config.CACHE_DIR = str(path)
        os.environ["NUMBA_CACHE_DIR"] = str(path)
        loc = CacheLocation(path, source)
    else:
        loc = CacheLocation(path, source, enabled=False, problem=problem)
        print(loc.message(), file=stream or sys.stderr, flush=True)
    _CONFIGURED = loc
    return loc
