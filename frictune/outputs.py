"""Writing results safely: never half a file, never over the user's file unless asked.

:class:`OutputPlan` is what the commands use: every output path is checked when the
command starts (folder exists and is writable, not a folder itself, no clash with another
output or an input, an existing file only with ``--force``, a figure format matplotlib can
write), and at the end all outputs are written to temporary files beside their targets and
then moved into place together, so a failure in any of them leaves none.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from .errors import InputError

__all__ = ["OutputPlan", "figure_formats", "check_writable", "check_name", "check_folder", "temp_prefix",
           "atomic_write", "write_text", "write_json", "to_jsonable", "read_json"]

#: Largest JSON input read: friction and gains files are a few KiB; anything this big is
#: the wrong file, and reading it would only fill the memory.
MAX_JSON_BYTES = 64 * 2**20


#: Characters a temporary file adds to an output's name (``.NAME.XXXXXXXX`` + suffix).
_TEMP_EXTRA = 10


def _limits(folder: Path) -> tuple[int, int]:
    """The longest file name and path (bytes) the file system of ``folder`` allows."""
    p = Path(folder).absolute()
    while p != p.parent:
        try:
            if p.exists():
                break
        except OSError:  # a part too long for the file system: its parent answers
            pass
        p = p.parent
    out = []
    for key, default in (("PC_NAME_MAX", 255), ("PC_PATH_MAX", 4096)):
        try:
            out.append(int(os.pathconf(p, key)))
        except (OSError, ValueError, AttributeError):  # not on this platform
            out.append(default)
    return out[0], out[1]


def check_name(path: str | Path, option: str, extra: int = 0) -> None:
    """Refuse a path with a name (or a folder in it) longer than its file system allows,
    before any work: the write at the end would fail with "File name too long".

    ``extra`` is what the command adds to the name (``".h"`` of an export's files).
    """
    p = Path(path)
    name_max, path_max = _limits(p.parent if str(p.parent) else Path("."))
    for part in p.parts:
        n = len(os.fsencode(part)) + (extra if part == p.name else 0)
        if n > name_max:
            shown = part if len(part) <= 40 else part[:37] + "..."
            raise InputError(f"{option} {shown}: the name is {n} bytes long"
                             + (" with what is added to it" if extra and part == p.name else "")
                             + f", more than the {name_max} this file system allows; choose a shorter name")
    n = len(os.fsencode(str(p.absolute()))) + extra
    if n >= path_max:
        raise InputError(f"{option}: the path is {n} bytes long, more than the {path_max} this file system allows; "
                         "choose a shorter path")


def temp_prefix(path: str | Path) -> str:
    """The prefix of the temporary files written beside ``path`` (``.NAME.``, the name cut
    so that the temporary name fits the file system whatever the name's length)."""
    p = Path(path)
    name = p.name
    keep = _limits(p.parent if str(p.parent) else Path("."))[0] - _TEMP_EXTRA - len(os.fsencode(p.suffix))
    while len(os.fsencode(name)) > keep:
        name = name[:-1]
    return f".{name}."


def _why_not_writable(folder: Path, exc: OSError) -> str:
    """The reason a folder that exists refuses a new file, in words that fit it (a file
    system such as /proc answers "No such file or directory" for a folder it has)."""
    if exc.errno in (errno.ENOENT, errno.ENOTDIR) and folder.is_dir():
        return "it accepts no new files: a virtual or special file system"
    if exc.errno == errno.EROFS:
        return "read-only file system"
    return exc.strerror or type(exc).__name__


def check_folder(folder: str | Path, option: str, path: str | Path | None = None) -> None:
    """Refuse (before any work) a folder that is not one or cannot take a new file:
    create and remove a file in it, the one test that also covers ACLs, read-only and
    virtual file systems and full disks."""
    folder = Path(folder)
    shown = folder if path is None else path
    if not folder.is_dir():
        raise InputError(f"{option} {shown}: {folder} is a file, not a folder; choose another path")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".frictune-probe.", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise InputError(f"{option} {shown}: cannot write in the folder {folder} ({_why_not_writable(folder, exc)}); "
                         "choose a writable folder") from None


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
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(p), suffix=p.suffix, dir=p.parent or ".")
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
    if p.is_dir():
        raise InputError(f"{p}: is a folder, not a {what} ({hint})")
    if not p.is_file():
        raise InputError(f"{p}: {what} not found ({hint})")
    try:
        size = p.stat().st_size
        if size > MAX_JSON_BYTES:
            raise InputError(f"{p}: {size / 2**20:.0f} MiB is far too large for a {what} (a few KiB); is it the right file?")
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text (JSON) file") from None
    except OSError as exc:
        raise InputError(f"{p}: cannot read the {what} ({exc.strerror})") from None
    if not text.strip():
        raise InputError(f"{p}: the {what} is empty ({hint})")
    def unique(pairs):  # a key given twice: the first value would be dropped without a word
        seen = set()
        for k, _ in pairs:
            if k in seen:
                raise InputError(f"{p}: the key '{k}' is given twice in one object; keep one (JSON keeps the last "
                                 "without a word)")
            seen.add(k)
        return dict(pairs)

    try:
        return json.loads(text, object_pairs_hook=unique)
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise InputError(f"{p}: not a {what}: its JSON is nested thousands of levels deep") from None


# --------------------------------------------------------------------------- output plan
def figure_formats() -> dict[str, str]:
    """File suffixes matplotlib can write here (``{"png": "Portable Network Graphics", ...}``).

    PGF is left out when its TeX engine is not installed (matplotlib would fail only at
    the end, after the work).
    """
    from matplotlib import rcParams
    from matplotlib.backend_bases import FigureCanvasBase

    fmts = dict(FigureCanvasBase.get_supported_filetypes())
    if "pgf" in fmts and shutil.which(str(rcParams.get("pgf.texsystem", "xelatex"))) is None:
        fmts.pop("pgf")
    return fmts


def _key(p: Path) -> str:
    """One spelling per file (symlinks, '..' and case on case-insensitive systems resolved)."""
    return os.path.normcase(os.path.realpath(p))


@dataclass
class _Output:
    option: str
    path: Path
    existed: bool
    store: bool
    writer: Callable[[Path], None] | None = None


class OutputPlan:
    """Every output file of one command: checked before any work, written together at the end.

    Parameters
    ----------
    force : bool
        Existing files may be replaced (``--force``); without it they are refused up front.
    inputs : iterable of path, optional
        The command's input files: an output on one of them is refused even with ``force``.
    folder : path, optional
        All outputs go into this folder (``frictune demo --out DIR``); it is created at the
        end, with the outputs in it, when it does not exist.
    folder_option : str
        The option that named ``folder`` (for messages).

    Examples
    --------
    >>> plan = OutputPlan(force=False)                                  # doctest: +SKIP
    >>> plan.add("--out", "fit.json", suffixes=(".json",))              # doctest: +SKIP
    >>> plan.add("--plot", "fit.png", figure=True)                      # doctest: +SKIP
    >>> ...  # the work                                                 # doctest: +SKIP
    >>> plan.put_json("--out", fit.to_dict())                           # doctest: +SKIP
    >>> plan.put("--plot", fit.plot)                                    # doctest: +SKIP
    >>> plan.commit()                                                   # doctest: +SKIP
    [PosixPath('fit.json'), PosixPath('fit.png')]
    """

    def __init__(self, force: bool = False, inputs: Iterable[str | Path | None] = (),
                 folder: str | Path | None = None, folder_option: str = "--out") -> None:
        self.force = bool(force)
        self._outputs: dict[str, _Output] = {}
        self._inputs: dict[str, str] = {}
        for item in inputs:
            if item is not None and str(item) and Path(str(item)).is_file():
                self._inputs[_key(Path(str(item)))] = str(item)
        self.folder = None if folder is None else Path(folder)
        self.folder_option = folder_option
        if self.folder is not None:
            f = self.folder
            check_name(f, folder_option)
            if f.exists() and not f.is_dir():
                raise InputError(f"{folder_option} {f}: exists and is not a folder; choose another {folder_option}")
            self._probe(self._existing_ancestor(f), folder_option, f)

    # ------------------------------------------------------------------ checks
    @staticmethod
    def _existing_ancestor(p: Path) -> Path:
        p = p.absolute()
        while not p.exists() and p != p.parent:
            p = p.parent
        return p

    @staticmethod
    def _probe(folder: Path, option: str, path: Path) -> None:
        check_folder(folder, option, path)

    def add(self, option: str, path: str | Path | None, *, suffixes: tuple[str, ...] | None = None,
            figure: bool = False, store: bool = False, label: str | None = None,
            beside: Callable[[Path], Path] | None = None) -> Path | None:
        """Check one output path now (``None``: the option was not given).

        Parameters
        ----------
        option : str
            The option naming it (``"--out"``), for messages and :meth:`put`.
        path : path or None
            The file (relative to ``folder`` in folder mode).
        suffixes : tuple of str, optional
            Accepted suffixes (``(".json", ".csv")``).
        figure : bool
            A figure: the suffix must be a format matplotlib can write.
        store : bool
            Written by its owner as the work goes (the resumable results table of
            ``verify``): checked like the others, but an existing file is the owner's to
            judge (resume or refuse) and it is not written by :meth:`commit`.
        label : str, optional
            How messages name the output (default ``option``; the demo's files are keyed
            by name and labelled ``--out``).
        beside : callable, optional
            The file the owner of a ``store`` writes next to it, from the checked path (a
            study's description): checked against the inputs and the other outputs too.

        Returns
        -------
        Path or None
        """
        if path is None:
            return None
        key_option, option = option, label or option
        if not str(path).strip():
            raise InputError(f"{option}: the file name is empty")
        p = Path(path) if self.folder is None else self.folder / path
        check_name(p, option)
        if p.is_dir():
            raise InputError(f"{option} {p}: is a folder; give a file name inside it (e.g. {p / ('result' + (suffixes[0] if suffixes else '.png' if figure else '.json'))})")
        suffix = p.suffix.lower()
        if suffixes is not None and suffix not in suffixes:
            raise InputError(f"{option} {p}: use a {' or '.join(suffixes)} file name")
        if figure:
            fmts = figure_formats()
            if not suffix:
                raise InputError(f"{option} {p}: give the figure's format as the file suffix (.png, .pdf, .svg, ...)")
            if suffix[1:] not in fmts:
                tex = " (PGF needs a TeX installation)" if suffix == ".pgf" else ""
                raise InputError(f"{option} {p}: '{suffix[1:]}' is not a figure format matplotlib can write here{tex}; "
                                 f"use one of {', '.join(sorted(fmts))}")
        parent = p.parent if str(p.parent) else Path(".")
        if self.folder is None or self.folder.exists():
            if not parent.exists():
                raise InputError(f"{option} {p}: the folder {parent} does not exist; create it or choose another path")
            self._probe(parent, option, p)
        key = _key(p)
        for other in self._outputs.values():
            if _key(other.path) == key:
                raise InputError(f"{option} {p} is also the {other.option} file; give each output its own file name")
        if key in self._inputs:
            raise InputError(f"{option} {p} is the input file {self._inputs[key]}; an input is never overwritten, "
                             "choose another name")
        if p.is_symlink() and not p.exists():
            raise InputError(f"{option} {p}: is a link to {os.readlink(p)}, which does not exist; choose another path")
        existed = p.exists()
        if existed and not store and not self.force:
            raise InputError(f"{option} {p}: file exists; pass --force to overwrite it or choose another name")
        if beside is not None:  # a file its owner writes beside it: checked like an output of its own
            side = Path(beside(p))
            for other in self._outputs.values():
                if _key(other.path) == _key(side):
                    raise InputError(f"{other.option} {other.path} is the description {option} {p} keeps beside it; "
                                     "give each output its own file name")
            if _key(side) in self._inputs:
                raise InputError(f"{option} {p}: its description {side} would replace the input file "
                                 f"{self._inputs[_key(side)]}; an input is never overwritten, choose another name")
            self._outputs[key_option + " description"] = _Output(f"{option} description", side, side.exists(), True)
        self._outputs[key_option] = _Output(option, p, existed, store)
        return p

    def path(self, option: str) -> Path | None:
        """The checked path of ``option`` (None when not given)."""
        o = self._outputs.get(option)
        return None if o is None else o.path

    def __contains__(self, option: str) -> bool:
        return option in self._outputs

    # ------------------------------------------------------------------ writing
    def put(self, option: str, writer: Callable[[Path], Any]) -> None:
        """Register ``writer(tmp_path)`` that writes the output of ``option`` (run by :meth:`commit`;
        nothing happens when the option was not given)."""
        o = self._outputs.get(option)
        if o is None:
            return
        if o.store:
            raise ValueError(f"{option} is a store written by its owner, not by the plan")
        o.writer = writer

    def put_text(self, option: str, text: str) -> None:
        self.put(option, lambda t: t.write_text(text))

    def put_json(self, option: str, data: Any) -> None:
        text = json.dumps(to_jsonable(data), indent=2) + "\n"
        self.put_text(option, text)

    def commit(self) -> list[Path]:
        """Write every registered output to a temporary file, then move them all into place.

        Returns
        -------
        list of Path
            The files written, in the order they were added.

        Raises
        ------
        InputError
            A file appeared meanwhile (without ``--force``) or one could not be written; no
            output is left then (files that existed before stay as they were unless the
            move of all outputs had already begun).
        """
        todo = [o for o in self._outputs.values() if o.writer is not None]
        if not todo:
            return []
        staging = None
        new_folder = self.folder is not None and not self.folder.exists()
        if new_folder:
            staging = Path(tempfile.mkdtemp(prefix=temp_prefix(self.folder), dir=self._existing_ancestor(self.folder)))
        temps: list[tuple[_Output, Path]] = []
        try:
            for o in todo:
                if staging is not None:
                    tmp = staging / o.path.name
                else:
                    fd, name = tempfile.mkstemp(prefix=temp_prefix(o.path), suffix=o.path.suffix, dir=o.path.parent)
                    os.close(fd)
                    tmp = Path(name)
                temps.append((o, tmp))
                o.writer(tmp)
                if not tmp.exists():
                    raise RuntimeError(f"the writer of {o.option} {o.path} produced no file")
                _normal_mode(tmp)
            for o in todo:
                if o.path.exists() and not o.existed and not self.force:
                    raise InputError(f"{o.option} {o.path}: the file appeared while this command ran; nothing was "
                                     "written (pass --force to overwrite it)")
            moved: list[_Output] = []
            try:
                if staging is not None:
                    _normal_mode(staging, folder=True)
                    self.folder.parent.mkdir(parents=True, exist_ok=True)
                    os.rename(staging, self.folder)
                    staging = None
                    moved = list(todo)
                else:
                    for o, tmp in temps:
                        os.replace(tmp, o.path)
                        moved.append(o)
            except OSError as exc:
                for o in moved:
                    if not o.existed:
                        o.path.unlink(missing_ok=True)
                raise InputError(f"could not move the outputs into place ({exc.strerror}: {exc.filename}); "
                                 "no new output was left") from None
        finally:
            for _, tmp in temps:
                if staging is None and tmp.exists() and tmp.name.startswith("."):
                    tmp.unlink()
            if staging is not None:
                shutil.rmtree(staging, ignore_errors=True)
        return [o.path for o in todo]


def _normal_mode(p: Path, folder: bool = False) -> None:
    """mkstemp makes 0600 (mkdtemp 0700); a result is an ordinary file (folder)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(p, (0o777 if folder else 0o666) & ~umask)
