"""First install (issue 22): the compiled simulator's cache lives in the user's cache folder,
never in the installed package; where none can be written, one line says so; CI runs the
README's quick start as written.

The package-folder checks look at ``frictune/simulation`` of this checkout: an editable
install is where numba used to put its ``__pycache__`` (site-packages for ``pip install .``,
which left the files that later shadowed the editable install).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import frictune.simulation
from frictune.simulation.cache import ENV, locate

REPO = Path(__file__).resolve().parent.parent
PACKAGE = Path(frictune.simulation.__file__).resolve().parent


def numba_files(folder: Path, since: float) -> list[Path]:
    """Cache files numba wrote under ``folder`` after ``since``."""
    return [p for p in folder.rglob("*") if p.suffix in (".nbi", ".nbc") and p.stat().st_mtime >= since]


def python(code: str, env_changes: dict[str, str | None], timeout: float = 300) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    for k, v in env_changes.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


PROBE = """
    import numba
    from frictune.simulation import engine
    print(engine._CACHE.enabled)
    print(getattr(engine._run_continuous._cache, "cache_path", "-"))
    print(type(engine._run_sampled._cache).__name__)
"""


# --------------------------------------------------------------------------- where
def test_the_cache_folder_is_chosen_by_frictune_then_numba_then_the_platform(tmp_path):
    mine, numbas, xdg = tmp_path / "mine", tmp_path / "numba", tmp_path / "xdg"
    assert locate({ENV: str(mine), "NUMBA_CACHE_DIR": str(numbas)}) == (mine, ENV)
    assert locate({ENV: "  ", "NUMBA_CACHE_DIR": str(numbas)}) == (numbas, "NUMBA_CACHE_DIR")
    if sys.platform.startswith("linux"):  # platformdirs follows the XDG convention there
        old = os.environ.get("XDG_CACHE_HOME")
        os.environ["XDG_CACHE_HOME"] = str(xdg)
        try:
            path, source = locate({})
        finally:
            if old is None:
                os.environ.pop("XDG_CACHE_HOME")
            else:
                os.environ["XDG_CACHE_HOME"] = old
        assert (path, source) == (xdg / "frictune" / "numba", "user cache folder")
    # relative and ~ are made absolute (a process that changes folder keeps its cache)
    assert locate({ENV: "rel/dir"})[0] == Path.cwd() / "rel" / "dir"
    assert locate({ENV: "~/c"})[0] == Path.home() / "c"


def test_the_simulator_caches_in_the_chosen_folder_not_beside_its_module(tmp_path):
    """Fails without the fix: numba's cache path was frictune/simulation/__pycache__."""
    start = time.time() - 1
    for env in ({ENV: str(tmp_path / "c1")}, {ENV: None, "NUMBA_CACHE_DIR": str(tmp_path / "c2")},
                {ENV: None, "NUMBA_CACHE_DIR": None, "XDG_CACHE_HOME": str(tmp_path / "c3")}):
        r = python(PROBE, env)
        assert r.returncode == 0, r.stderr
        enabled, path, kind = r.stdout.split()
        folder = next(iter(v for v in env.values() if v))
        assert enabled == "True" and path.startswith(folder) and kind == "FunctionCache", (env, r.stdout)
        assert r.stderr == ""
    assert not numba_files(PACKAGE, start)


@pytest.mark.parametrize("where", ["file", "proc", "devnull"])
def test_no_writable_cache_folder_is_said_in_one_line_naming_the_variable(tmp_path, where):
    start = time.time() - 1
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    folder = {"file": str(blocker / "cache"), "proc": "/proc/frictune-cache", "devnull": "/dev/null/cache"}[where]
    r = python(PROBE, {ENV: folder})
    assert r.returncode == 0, r.stderr
    enabled, path, kind = r.stdout.split()
    assert enabled == "False" and path in ("-", "None") and kind == "NullCache"  # compiled in memory only
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert ENV in lines[0] and folder in lines[0] and "compiles it again" in lines[0]
    assert not numba_files(PACKAGE, start)


@pytest.mark.slow
def test_without_a_cache_the_simulator_still_runs_and_writes_nothing_beside_itself(tmp_path):
    """The compile in memory works (25 s) and numba does not fall back to the package folder."""
    start = time.time() - 1
    (tmp_path / "f").write_text("")
    r = python("""
        from frictune.simulation.simulate import simulate
        from frictune.model.schemes import Indri, table1_plant
        from frictune.model.sampling import Sampling
        simulate(Indri(900.0, 60.0, 50.0), table1_plant(), horizon=0.3)
        simulate(Indri(900.0, 60.0, 50.0), table1_plant(), horizon=0.3, sampling=Sampling(1e-3))
        print("ran")
    """, {ENV: str(tmp_path / "f" / "x")})
    assert r.returncode == 0 and r.stdout.strip() == "ran", r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and ENV in r.stderr
    assert not numba_files(PACKAGE, start)


@pytest.mark.slow
def test_a_second_process_loads_the_compiled_simulator_from_the_cache_in_under_2_s(tmp_path):
    """The first process compiles into a fresh cache folder; the second one, from its start
    to its first simulated step response, takes under 2 s (import included)."""
    code = """
        import time
        t0 = time.perf_counter()
        from frictune.simulation.simulate import simulate
        from frictune.model.schemes import Mallon, table1_plant
        from frictune.model.sampling import Sampling
        r = simulate(Mallon(0.4, 0.02, 80.0), table1_plant(), horizon=0.5)
        simulate(Mallon(0.4, 0.02, 80.0), table1_plant(), horizon=0.5, sampling=Sampling(1e-3))
        print(r.info["engine"], time.perf_counter() - t0)
    """
    env = {ENV: str(tmp_path / "cache")}
    first = python(code, env)
    assert first.returncode == 0, first.stderr
    second = python(code, env)
    assert second.returncode == 0, second.stderr
    engine, seconds = second.stdout.split()
    assert engine == "compiled" and float(seconds) < 2.0, (first.stdout, second.stdout)
    assert any((tmp_path / "cache").rglob("*.nbc"))


# --------------------------------------------------------------------------- CI
def test_ci_runs_the_readme_quick_start_as_written():
    out = subprocess.run([sys.executable, str(REPO / ".ci" / "quickstart.py")], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    assert out == ['pip install . && frictune demo', 'pip install -e ".[test]" && pytest']
    run = (REPO / ".ci" / "run").read_text()
    assert "quickstart.py" in run and 'eval "${QUICKSTART[0]}"' in run and 'eval "${QUICKSTART[1]}"' in run
    assert run.index("QUICKSTART[0]}\"") < run.index("QUICKSTART[1]}\"")
