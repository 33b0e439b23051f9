"""Writing results safely: never half a file, never over the user's file unless asked."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import InputError

__all__ = ["check_writable", "atomic_write", "write_text", "write_json", "to_jsonable"]


def check_writable(path: str | Path | None, force: bool = False) -> Path | None:
    """Fail early (before any long computation) if ``path`` exists and ``force`` is off."""
    if path is None:
        return None
    p = Path(path)
    if p.exists() and not force:
        raise InputError(f"{p}: file exists; pass --force to overwrite it or choose another --out")
    if p.parent and not p.parent.exists():
        raise InputError(f"{p}: folder {p.parent} does not exist")
    return p


def atomic_write(path: str | Path, writer: Callable[[Path], None], force: bool = False) -> Path:
    """Call ``writer(tmp_path)`` and move the result to ``path`` only when it succeeded."""
    p = check_writable(path, force)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=p.suffix, dir=p.parent or ".")
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        writer(tmp_path)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; a result file is an ordinary file
        os.replace(tmp_path, p)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
    return p


def write_text(path: str | Path, text: str, force: bool = False) -> Path:
    return atomic_write(path, lambda t: t.write_text(text), force)


def to_jsonable(obj: Any) -> Any:
    """numpy scalars/arrays and NaN/inf to plain JSON (NaN/inf become null)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if np.isfinite(x) else None
    return obj


def write_json(path: str | Path, data: Any, force: bool = False) -> Path:
    return write_text(path, json.dumps(to_jsonable(data), indent=2) + "\n", force)


def read_json(path: str | Path, what: str, hint: str) -> Any:
    """Load a JSON input file; one-line errors naming the file (``what``: e.g. "gains file")."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: {what} not found ({hint})")
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text (JSON) file") from None
