"""Faults during long work (issue 22): a study on a Dask cluster that loses a worker mid-run,
and a study killed with SIGKILL at random moments and resumed each time, end with the result
of an undisturbed run, and a store that a fresh reader accepts."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from frictune.backends import DaskBackend
from frictune.cli import main
from frictune.model.schemes import Indri
from frictune.studies.store import _Store
from frictune.studies.study import Criteria, Study


def study(**kw) -> Study:
    args = dict(scheme=Indri(900.0, 60.0, 50.0, Jhat=0.026), inertia=[0.013, 0.052], samples=160,
                friction_spread="Fs=0.2,Fc=0.2", step=(0.2, 1.5), horizon=1.0, chunk_size=20, seed=22)
    args.update(kw)
    return Study(**args)


class LosesAWorker(DaskBackend):
    """A local Dask cluster one of whose workers is killed (SIGKILL) while it runs a chunk,
    right after the first chunk has come back."""

    killed: int | None = None

    def imap_unordered(self, fn, items):
        for i, pair in enumerate(super().imap_unordered(fn, items)):
            if i == 0:
                busy = [w for w, tasks in self.client.processing().items() if tasks]
                pids = self.client.run(os.getpid, workers=busy[:1])
                (addr, pid), = pids.items()
                os.kill(pid, signal.SIGKILL)
                self.killed = pid
            yield pair


def test_a_study_on_dask_survives_the_loss_of_a_worker(tmp_path):
    pytest.importorskip("distributed")
    st = study()
    ref_out = tmp_path / "undisturbed.csv"
    ref = st.run(ref_out, backend="inprocess", progress=False)
    be = LosesAWorker("local", workers=2)
    try:
        out = tmp_path / "disturbed.csv"
        res = st.run(out, backend=be, progress=False)
        alive = set(be.client.run(os.getpid).values())
    finally:
        be.close()
    assert be.killed is not None and be.killed not in alive  # a worker did die mid-run (the nanny replaced it)
    assert res.info["chunks_run"] == st.n_chunks
    pd.testing.assert_frame_equal(res.table, ref.table, check_exact=True)
    assert out.read_bytes() == ref_out.read_bytes()


def _store_accepted(out: Path, st: Study) -> bool:
    """A fresh reader: the store recognises the file as this study's, with every chunk complete."""
    store = _Store(out, st.to_dict(), st.chunk_cases, st.cases(0).columns)
    return store.prepare(False, store.check(False)) == set(range(st.n_chunks))


ARGS = ["--inertia", "0.013,0.052", "--friction-spread", "0.2", "--samples", "800", "--chunk-size", "40",
        "--horizon", "1.0", "--seed", "5", "--backend", "inprocess", "-q"]


@pytest.mark.slow
def test_a_study_killed_at_10_random_moments_resumes_to_the_same_result(tmp_path):
    """SIGKILL at 10 moments drawn over a run's length (start-up, a chunk's simulation, an
    append, the final sort and rewrite, the resume of a finished file); after each the same
    command resumes. The final file is byte for byte the undisturbed run's, the store is
    accepted by a fresh reader and nothing else is left in the folder."""
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps(Indri(900.0, 60.0, 50.0, Jhat=0.026).to_dict()))
    ref, cut = tmp_path / "ref" / "r.csv", tmp_path / "cut" / "r.csv"
    ref.parent.mkdir()
    cut.parent.mkdir()
    cmd = [sys.executable, "-m", "frictune", "study", str(gains), *ARGS]
    t0 = time.monotonic()
    subprocess.run([*cmd, "--out", str(ref)], check=True, capture_output=True)
    length = time.monotonic() - t0  # one undisturbed process, start-up included
    rng = np.random.default_rng(2222)
    moments, ended = [], 0
    while len(moments) < 10 and len(moments) + ended < 40:
        proc = subprocess.Popen([*cmd, "--out", str(cut)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        delay = float(rng.uniform(0.05, 1.1 * length))
        try:
            proc.wait(timeout=delay)
            ended += 1  # it finished first: the next one resumes a complete file
            assert proc.returncode == 0, proc.stderr.read().decode()
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
            moments.append(round(delay, 2))
        finally:
            proc.stderr.close()
    assert len(moments) == 10, (moments, ended)
    done = subprocess.run([*cmd, "--out", str(cut)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert cut.read_bytes() == ref.read_bytes(), moments
    pd.testing.assert_frame_equal(pd.read_csv(cut), pd.read_csv(ref), check_exact=True)
    assert sorted(p.name for p in cut.parent.iterdir()) == ["r.csv", "r.csv.study.json"]
    st = Study(Indri(900.0, 60.0, 50.0, Jhat=0.026), [0.013, 0.052], 800, friction_spread=0.2, step=1.0,
               horizon=1.0, chunk_size=40, seed=5, criteria=Criteria(Criteria().symptoms),
               simulator="exact")  # the command's study
    assert st.to_dict() == json.loads(cut.with_name("r.csv.study.json").read_text())
    assert _store_accepted(cut, st)
    assert main(["study", str(gains), *ARGS, "--out", str(cut)]) == 0  # and the tool resumes nothing
    assert cut.read_bytes() == ref.read_bytes()
