"""The resumable results file of a study.

With ``out=`` the results are appended to a CSV file chunk by chunk (with a
``<out>.study.json`` beside it describing the study). Running the same study again on the
same file resumes: complete chunks are kept, a chunk cut by an interruption is dropped and
run again, and the finished file is sorted by case, so it is identical to an
uninterrupted run. The store knows a study by what it needs of it (its description and
the cases of each chunk), not by its class, so it sits below :mod:`.study`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Callable

import pandas as pd

from ..errors import InputError
from ..outputs import atomic_write, write_json


def _read_csv(path: Path) -> pd.DataFrame:
    """Read a results CSV with floats exactly as written (pandas >= 3 does by default)."""
    if int(pd.__version__.split(".")[0]) < 3:
        return pd.read_csv(path, float_precision="round_trip")
    return pd.read_csv(path)


class _Store:
    """Chunks appended to a CSV file; a sidecar JSON holds the study they belong to.

    Parameters
    ----------
    path : str or Path
        The results CSV.
    description : dict
        The study's JSON description (``Study.to_dict()``): a file of another study is refused.
    chunk_cases : callable
        Chunk index -> the case indices it holds (``Study.chunk_cases``): a chunk is kept
        when all its cases are in the file.
    """

    def __init__(self, path: "str | Path", description: dict, chunk_cases: Callable[[int], range]) -> None:
        self.path = Path(path)
        self.meta = self.path.with_name(self.path.name + ".study.json")
        self.description = description
        self.chunk_cases = chunk_cases
        self.columns: list[str] | None = None

    def open(self, force: bool) -> set[int]:
        """Prepare the file; return the chunks already complete in it."""
        if self.path.suffix.lower() != ".csv":
            raise InputError(f"--out {self.path}: use a .csv file name")
        if self.path.parent and not self.path.parent.exists():
            raise InputError(f"{self.path}: folder {self.path.parent} does not exist")
        want = self.description
        if force:
            for p in (self.path, self.meta):
                p.unlink(missing_ok=True)
        if self.path.exists():
            if not self.meta.exists():
                raise InputError(f"{self.path}: file exists and is not a study's results; pass --force to overwrite it")
            if json.loads(self.meta.read_text()) != want:
                raise InputError(f"{self.path}: holds results of a different study; pass --force to start over "
                                 "or choose another --out")
            return self._repair()
        write_json(self.meta, want, force=True)
        return set()

    def _repair(self) -> set[int]:
        """Cut a half-written last line, drop incomplete chunks, return the complete ones."""
        with open(self.path, "rb+") as fh:
            data = fh.read()
            if data and not data.endswith(b"\n"):
                fh.truncate(data.rfind(b"\n") + 1)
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
        keep = df["chunk"].isin(done)
        if not keep.all():
            atomic_write(self.path, lambda p: df[keep].to_csv(p, index=False), force=True)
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
