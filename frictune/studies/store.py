"""The resumable results file of a study.

With ``out=`` the results are appended to a CSV file chunk by chunk (with a
``<out>.study.json`` beside it describing the study). Running the same study again on the
same file resumes: complete chunks are kept, a chunk cut by an interruption is dropped and
run again, and the finished file is sorted by case, so it is identical to an
uninterrupted run. The store knows a study by what it needs of it (its description, the
columns of its cases and the cases of each chunk), not by its class, so it sits below
:mod:`.study`.

The store changes only a file it recognises as its own, and checks that before it
changes anything: the description beside it is the JSON of this very study, and the CSV
is what its appends and rewrites leave, even when killed at any moment (UTF-8 text, the
header of this study's table, then rows with one field per column whose case belongs to
the chunk they name, each case once; only the last line may be cut short). Anything else
(a foreign or edited CSV, a compressed file, a damaged description) is refused with a
one-line :class:`~frictune.errors.InputError` and left byte for byte as it was.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Callable

import pandas as pd

from ..errors import InputError
from ..outputs import atomic_write, temp_prefix, write_json
from ..simulation.metrics import METRIC_NAMES

#: The columns of every results table after the cases' own (``Study.cases``): the
#: metrics of :meth:`BatchResult.metrics <frictune.simulation.results.BatchResult.metrics>`,
#: then ``growing`` and ``failed`` (``Study.run_chunk``).
LAST_COLUMNS = (*METRIC_NAMES, "band", "growing", "failed")
#: One field as pandas writes a results table: a number (NaN: empty), or a boolean.
_FIELD = r"(?:-?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?|-?inf|nan|True|False|)"
#: Keys every study description has (a description of another study, whose CSV is gone,
#: may be replaced; a JSON file without them is not the store's).
DESCRIPTION_KEYS = ("scheme", "samples", "chunk_size", "seed", "simulator")


#: How compressed files begin: gzip, zip, bzip2, xz, zstd.
_COMPRESSED = (b"\x1f\x8b", b"PK\x03\x04", b"BZh", b"\xfd7zXZ\x00", b"\x28\xb5\x2f\xfd")


def description_path(path: str | Path) -> Path:
    """The study description a results file keeps beside it: ``<out>.study.json``."""
    p = Path(path)
    return p.with_name(p.name + ".study.json")


def _cut_row(tail: str, n: int) -> bool:
    """Whether ``tail`` (what follows the last newline) is the start of a row of ``n``
    fields cut by a kill: complete fields, then the start of one."""
    if not tail:
        return True
    fields = tail.removesuffix("\r").split(",")
    return (len(fields) <= n and all(re.fullmatch(_FIELD, f) for f in fields[:-1])
            and re.fullmatch(r"[-+0-9.eEinfaTrueFls]*", fields[-1]) is not None)


def _read_csv(path: Path) -> pd.DataFrame:
    """Read a results CSV with floats exactly as written (pandas >= 3 does by default)."""
    if int(pd.__version__.split(".")[0]) < 3:
        return pd.read_csv(path, float_precision="round_trip")
    return pd.read_csv(path)


def _not_ours(path: Path, why: str) -> InputError:
    return InputError(f"--out {path}: {why}, so it is not the results file of a study frictune wrote; it was left "
                      "as it is: choose another --out (or --force to replace it)")


class _Store:
    """Chunks appended to a CSV file; a sidecar JSON holds the study they belong to.

    Parameters
    ----------
    path : str or Path
        The results CSV.
    description : dict
        The study's JSON description (``Study.to_dict()``, with its ``samples`` and
        ``chunk_size``): a file of another study is refused.
    chunk_cases : callable
        Chunk index -> the case indices it holds (``Study.chunk_cases``): a chunk is kept
        when all its cases are in the file.
    case_columns : sequence of str
        The columns of the study's cases (``Study.cases(0).columns``), which begin every row.
    """

    def __init__(self, path: "str | Path", description: dict, chunk_cases: Callable[[int], range],
                 case_columns) -> None:
        self.path = Path(path)
        self.meta = description_path(self.path)
        self.description = description
        self.chunk_cases = chunk_cases
        self.case_columns = list(case_columns)
        self.columns: list[str] | None = None

    def check(self, force: bool) -> int | None:
        """Recognise the existing files as this study's, changing nothing: the byte length of
        the results' complete lines to resume from, or None (a fresh start: no results, or
        ``force``). Refuses files this store did not write (see the module's docstring)."""
        if self.path.suffix.lower() != ".csv":
            raise InputError(f"--out {self.path}: use a .csv file name")
        if self.path.parent and not self.path.parent.exists():
            raise InputError(f"{self.path}: folder {self.path.parent} does not exist")
        if force:
            return None
        if self.path.exists():
            if not self.meta.exists():
                raise InputError(f"{self.path}: file exists and is not a study's results; pass --force to overwrite it")
            if self._description() != self.description:
                raise InputError(f"{self.path}: holds results of a different study; pass --force to start over "
                                 "or choose another --out")
            return self._recognise()
        if self.meta.exists():
            self._description()  # a study's description (of another study: replaced), or refused
        return None

    def prepare(self, force: bool, keep: int | None) -> set[int]:
        """Make the files ready for the run once every check has passed (:meth:`check`'s
        ``keep``): remove them (``force``) or a rewrite's leftovers, cut a resumed file to its
        complete chunks, write the description. Returns the chunks already complete."""
        if force:
            for p in (self.path, self.meta):
                p.unlink(missing_ok=True)
        self._remove_temporaries()
        if keep is not None:
            return self._repair(keep)
        write_json(self.meta, self.description, force=True)
        return set()

    def _description(self) -> dict:
        """The study description beside the CSV, or a refusal if it is not one."""
        try:
            raw = self.meta.read_bytes()
            doc = json.loads(raw.decode("utf-8"))
        except OSError as exc:
            raise InputError(f"{self.meta}: cannot read the study's description ({exc.strerror}); nothing was "
                             "changed") from None
        except (UnicodeDecodeError, ValueError, RecursionError):
            raise InputError(f"{self.meta}: damaged or not JSON, so it is not the description of a study frictune "
                             f"wrote; {self.path.name} and it were left as they are: choose another --out (or "
                             "--force to start over)") from None
        if not isinstance(doc, dict) or any(k not in doc for k in DESCRIPTION_KEYS):
            raise InputError(f"{self.meta}: not the description of a study frictune wrote (no "
                             f"{', '.join(DESCRIPTION_KEYS)}); it was left as it is: choose another --out (or --force "
                             "to start over)")
        return doc

    def _recognise(self) -> int:
        """Check that the CSV is what this store writes; return the byte length of its
        complete lines (what a resume keeps before dropping incomplete chunks)."""
        p = self.path
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise InputError(f"--out {p}: cannot read the results file ({exc.strerror}); nothing was changed") from None
        if data.startswith(_COMPRESSED):
            raise _not_ours(p, "is a compressed file")
        try:
            text = data.decode("ascii")
        except UnicodeDecodeError:
            raise _not_ours(p, "is not plain text") from None
        end = text.rfind("\n") + 1  # the complete lines; the rest is a line cut short
        lines = [ln.removesuffix("\r") for ln in text[:end].split("\n")[:-1]]  # \r\n: pandas on Windows
        cols = [*self.case_columns, *LAST_COLUMNS]
        header = ",".join(cols)
        if not lines:  # killed during the first append: at most a partial header
            if not header.startswith(text):
                raise _not_ours(p, "does not start with the header of this study's table")
            return 0
        if lines[0] != header:
            raise _not_ours(p, f"its header is not that of this study's table ({', '.join(cols[:3])}, ..., "
                               f"{', '.join(cols[-2:])})")
        if not _cut_row(text[end:], len(cols)):
            raise _not_ours(p, f"its last line is neither a row of {len(cols)} numbers nor one cut short")
        row = re.compile(_FIELD + ("," + _FIELD) * (len(cols) - 1))
        seen: set[int] = set()
        size, chunk_size = int(self.description["samples"]), int(self.description["chunk_size"])
        for n, line in enumerate(lines[1:], start=2):
            if not row.fullmatch(line):
                raise _not_ours(p, f"line {n} is not a row of {len(cols)} numbers")
            fields = line.split(",", 2)
            try:
                case, chunk = int(fields[0]), int(fields[1])
            except ValueError:
                raise _not_ours(p, f"line {n} has no case and chunk number") from None
            if not (0 <= case < size and case // chunk_size == chunk) or case in seen:
                raise _not_ours(p, f"line {n} holds case {case} of chunk {chunk}, which this study's store never "
                                   "writes" + (" twice" if case in seen else ""))
            seen.add(case)
        return len(data[:end])

    def _remove_temporaries(self) -> None:
        """Remove what a rewrite killed halfway leaves: ``.<name>.XXXXXXXX.csv`` beside the file
        (:func:`~frictune.outputs.atomic_write`'s temporary files, of the CSV and of the
        description)."""
        patterns = [re.compile(re.escape(temp_prefix(p)) + r"[a-z0-9_]{8}" + re.escape(p.suffix))
                    for p in (self.path, self.meta)]
        for q in self.path.parent.iterdir():
            if any(pt.fullmatch(q.name) for pt in patterns) and q.is_file():
                q.unlink(missing_ok=True)

    def _repair(self, keep: int) -> set[int]:
        """Cut a half-written last line (``keep``: the length of the complete lines), drop
        incomplete chunks, return the complete ones."""
        if self.path.stat().st_size > keep:
            with open(self.path, "rb+") as fh:
                fh.truncate(keep)
        if self.path.stat().st_size == 0:
            self.path.unlink()
            return set()
        df = self._read()
        self.columns = list(df.columns)
        done = set()
        for chunk, rows in df.groupby("chunk"):
            expect = self.chunk_cases(int(chunk))
            if len(rows) == len(expect) and set(rows["case"]) == set(expect):
                done.add(int(chunk))
        keep_rows = df["chunk"].isin(done)
        if not keep_rows.all():
            atomic_write(self.path, lambda p: df[keep_rows].to_csv(p, index=False), force=True)
        return done

    def _read(self) -> pd.DataFrame:
        return _read_csv(self.path)

    def append(self, df: pd.DataFrame) -> None:
        """Append one chunk in a single write, flushed to disk."""
        header = not self.path.exists()
        if self.columns is None:
            self.columns = list(df.columns)
        text = df[self.columns].to_csv(index=False, header=header)
        with open(self.path, "a") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())

    def finish(self) -> pd.DataFrame:
        """The whole table sorted by case (the file is rewritten in that order)."""
        df = self._read().sort_values("case", kind="stable").reset_index(drop=True)
        atomic_write(self.path, lambda p: df.to_csv(p, index=False), force=True)
        return df
