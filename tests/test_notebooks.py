"""The notebooks: stored without outputs, free of machine paths, and run top to bottom with
every assert of their conclusions evaluated."""

import ast
import json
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


def _mark_asserts(source: str, cell: int) -> tuple[str, list[str]]:
    """The cell's code with ``__asserts_ran__.add(id)`` after each of its ``assert``
    statements (in loops and branches too), and the ids: a run then shows which ran."""
    tree = ast.parse(source)
    ids = []
    for node in ast.walk(tree):
        for name, body in ast.iter_fields(node):
            if not (isinstance(body, list) and any(isinstance(s, ast.Assert) for s in body)):
                continue
            new = []
            for stmt in body:
                new.append(stmt)
                if isinstance(stmt, ast.Assert):
                    ids.append(f"cell {cell}, line {stmt.lineno}")
                    new.append(ast.parse(f"__asserts_ran__.add({ids[-1]!r})").body[0])
            setattr(node, name, new)
    return ast.unparse(ast.fix_missing_locations(tree)), ids


#: notebooks that take minutes: they run with the slow tests
SLOW = {"04_tuned_vs_hand",  # a tuning, its verification and two 800-case studies: about 90 s
        "05_emps"}  # three dynamic fits of the EMPS record: about 20 s


def _known(path):
    """A notebook of minutes runs with the slow tests."""
    return pytest.param(path, marks=pytest.mark.slow) if path.stem in SLOW else path


@pytest.mark.parametrize("path", [_known(p) for p in NOTEBOOKS], ids=lambda p: p.stem)
def test_notebook_runs_top_to_bottom(path, tmp_path):
    """Every cell runs, the conclusions are printed, and every ``assert`` of the
    conclusions cells is evaluated (none skipped by a branch or an empty loop)."""
    nb = nbformat.read(path, as_version=4)
    expected = []
    for i, cell in enumerate(nb.cells):
        if cell.cell_type == "code" and "Conclusions" in cell.source:
            cell.source, ids = _mark_asserts(cell.source, i)
            expected += ids
    nb.cells.insert(0, nbformat.v4.new_code_cell("__asserts_ran__ = set()"))
    nb.cells.append(nbformat.v4.new_code_cell("import json\nprint(json.dumps(sorted(__asserts_ran__)))"))
    client = NotebookClient(nb, timeout=TIMEOUT_S, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    t0 = time.perf_counter()
    client.execute()  # raises CellExecutionError on the first failing cell
    elapsed = time.perf_counter() - t0
    print(f"{path.name}: {elapsed:.1f} s")
    printed = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "Conclusions" in printed  # each notebook prints conclusions drawn from its own numbers
    ran = json.loads(nb.cells[-1].outputs[0]["text"])
    assert expected and sorted(expected) == ran, f"asserts that did not run: {sorted(set(expected) - set(ran))}"
    images = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert images >= 1
