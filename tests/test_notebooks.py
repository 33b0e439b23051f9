"""The notebooks: stored without outputs, free of machine paths, and run top to bottom."""

import re
import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
#: Per notebook; the whole set must stay well under the 10 minutes CI allows.
TIMEOUT_S = 300


def test_the_five_notebooks_exist():
    names = [p.stem for p in NOTEBOOKS]
    assert len(names) == 5, names


# absolute folders of a machine (built from names so this file does not contain one)
MACHINE_PATH = re.compile("(" + "|".join(f"/{d}/" for d in ("work", "tmp", "root", "home")) + r"|[A-Z]:\\\\)")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stored_clean(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, "strip the outputs before committing"
        assert not MACHINE_PATH.search(cell.source), "no machine paths"


#: Notebooks whose conclusion cells do not assert yet (their owner adds them): strict, so the
#: mark must go when they do.
NOT_YET_ASSERTED: dict[str, str] = {}


def _asserting(path):
    mark = pytest.mark.xfail(strict=True, reason=NOT_YET_ASSERTED[path.stem]) if path.stem in NOT_YET_ASSERTED else ()
    return pytest.param(path, marks=mark, id=path.stem)


@pytest.mark.parametrize("path", [_asserting(p) for p in NOTEBOOKS])
def test_conclusions_are_asserted(path):
    """The cell that prints the conclusions also asserts them (run by the test below), so a
    conclusion that no longer holds fails CI instead of printing a wrong sentence."""
    nb = nbformat.read(path, as_version=4)
    cells = [c.source for c in nb.cells if c.cell_type == "code" and "Conclusions" in c.source]
    assert cells, "no conclusions cell"
    assert all(re.search(r"^\s*assert ", c, re.M) for c in cells), "a conclusions cell that asserts nothing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_top_to_bottom(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=TIMEOUT_S, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    t0 = time.perf_counter()
    client.execute()  # raises CellExecutionError on the first failing cell
    elapsed = time.perf_counter() - t0
    print(f"{path.name}: {elapsed:.1f} s")
    printed = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "Conclusions" in printed  # each notebook prints conclusions drawn from its own numbers
    images = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert images >= 1
