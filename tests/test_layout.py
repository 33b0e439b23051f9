"""The package layout (docs/README.md, "Where a change goes"): every module of every folder
of the product (frictune/, identify/, tune/, data/) sits in a layer and imports only from
its own layer or the ones below; the imports have no circle; nothing imports a module that
does not exist, the removed alias paths of the early drafts included."""

import ast
import importlib
import json
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
#: repository folder -> import name, as pyproject's package-dir maps them
TOPS = {folder: name for name, folder in PYPROJECT["package-dir"].items()}

#: layers from the bottom up: a module may import from its own layer and lower ones
LAYERS = [
    ("shared", ["frictune", "frictune.errors", "frictune.validate", "frictune.outputs", "frictune.plotting",
                "frictune.backends", "frictune.stats", "frictune.data"]),
    ("model", ["frictune.model"]),
    ("simulation", ["frictune.simulation"]),
    ("certificate", ["frictune.verification"]),
    ("drive code", ["frictune.codegen"]),
    ("problems", ["frictune.tune.problem", "frictune.identify"]),
    ("transcriptions", ["frictune.tune.transcription"]),
    ("verification", ["frictune.tune.verify"]),
    ("strategies", ["frictune.tune.strategies"]),
    ("tuning", ["frictune.tune.api", "frictune.tune"]),
    ("studies", ["frictune.studies"]),
    ("interfaces", ["frictune.__main__", "frictune.cli", "frictune.tune.cli", "frictune.identify.cli",
                    "frictune.identify.static.cli", "frictune.identify.dynamic.cli",
                    "frictune.data.make_table1_data"]),  # the script that wrote data/table1_steady_state.csv
]

#: the paths of the early drafts' alias modules, removed (0.1.0 was never released under them)
REMOVED = {
    "frictune.friction", "frictune.schemes", "frictune.simulate", "frictune.batch", "frictune.sampling",
    "frictune.study", "frictune.metrics", "frictune.results", "frictune.certificate", "frictune.export",
    "frictune.engine", "frictune.demo", "frictune.cli_options", "frictune.cli_verify", "frictune.tune.nlp",
    "frictune.tune.layout", "frictune.tune.blocks", "frictune.tune.refine", "frictune.tune.search",
    "frictune.tune.frontier",
}

#: import circles waiting for their fix (none: the engine and the reference now share
#: frictune/simulation/held.py instead of the engine reading the reference's helpers)
KNOWN_CIRCLES: list = []


def _module_name(path: Path, folder: str) -> tuple[str, bool]:
    parts = path.relative_to(ROOT / folder).with_suffix("").parts
    is_pkg = parts[-1] == "__init__"
    return ".".join([TOPS[folder], *(parts[:-1] if is_pkg else parts)]), is_pkg


#: import name -> (is a package, path) of every module of the product
MODULES = {name: (is_pkg, path) for folder in TOPS for path in sorted((ROOT / folder).rglob("*.py"))
           for name, is_pkg in [_module_name(path, folder)]}


def _targets(tree: ast.AST, package: list[str]):
    """(line, module) of every frictune import in ``tree`` (at module level, inside
    functions and under ``if TYPE_CHECKING``), absolute; ``from a import b`` gives ``a.b``
    when that is a module of the product, else ``a``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([base] if base else []))
            if base.split(".")[0] == "frictune":
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    yield node.lineno, sub if sub in MODULES or sub in REMOVED else base
        elif isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "frictune")


def _imports(name: str) -> set[str]:
    is_pkg, path = MODULES[name]
    package = name.split(".") if is_pkg else name.split(".")[:-1]
    return {dep for _, dep in _targets(ast.parse(path.read_text()), package) if dep != name}


GRAPH = {name: _imports(name) for name in MODULES}


def _layer(module: str) -> int:
    """Index of the layer of ``module`` (the longest matching prefix)."""
    best, rank = "", None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > len(best):
                best, rank = p, i
    assert rank is not None, f"{module} is in no layer of tests/test_layout.py"
    return rank


def test_every_folder_of_the_product_is_covered():
    """Each top folder pyproject ships is walked, and each of its modules is in a layer."""
    assert set(TOPS) == {"frictune", "identify", "tune", "data"}
    for folder in TOPS:
        assert any(p.parent == ROOT / folder for _, p in MODULES.values()), folder
    for sub in ("identify/readers", "identify/static", "identify/dynamic", "tune/transcription", "frictune/model"):
        assert any(p.parent == ROOT / sub for _, p in MODULES.values()), sub
    unplaced = []
    for name in MODULES:
        try:
            _layer(name)
        except AssertionError as exc:
            unplaced.append(str(exc))
    assert not unplaced, unplaced


def test_every_module_imports_only_from_its_layer_or_below():
    wrong = [f"{name} ({LAYERS[_layer(name)][0]}) imports {dep} ({LAYERS[_layer(dep)][0]})"
             for name, deps in GRAPH.items() for dep in sorted(deps) if dep in MODULES and _layer(dep) > _layer(name)]
    assert not wrong, wrong


def _circles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan), i.e. the import
    circles, each as the set of its modules."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_circle_finder_finds_a_circle():
    """The finder itself: a -> b -> c -> a is one circle, d -> a is none."""
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]
    assert _circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle():
    """No two modules of the product import each other, directly or around a loop, counting
    every import statement (inside functions and ``if TYPE_CHECKING`` too)."""
    circles = [c for c in _circles(GRAPH) if c not in KNOWN_CIRCLES]
    assert not circles, [sorted(c) for c in circles]


def _sources():
    """(where, parsed code, package) of every Python file of the repository and every code
    cell of the notebooks."""
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        if rel.parts[0].startswith(".") or any(p in ("venv", "build", "mutants") or p.endswith(".egg-info")
                                               for p in rel.parts):  # mutants/: mutmut's copy (git-ignored)
            continue
        name = next((n for n, (_, p) in MODULES.items() if p == path), None)
        package = [] if name is None else (name.split(".") if MODULES[name][0] else name.split(".")[:-1])
        yield str(rel), ast.parse(path.read_text()), package
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        for i, cell in enumerate(json.loads(nb.read_text())["cells"]):
            if cell["cell_type"] == "code":
                code = "".join(cell["source"])
                lines = [ln for ln in code.splitlines() if not ln.lstrip().startswith(("%", "!"))]
                yield f"{nb.relative_to(ROOT)} cell {i}", ast.parse("\n".join(lines)), []


def test_nothing_imports_a_removed_alias_or_a_missing_module():
    """Product, tests, benchmarks and notebooks import only modules that exist: none of the
    removed alias paths, no module left behind by a move."""
    bad = [f"{where}:{line}: {dep}" for where, tree, package in _sources() for line, dep in _targets(tree, package)
           if dep in REMOVED or dep not in MODULES]
    assert not bad, bad


@pytest.mark.parametrize("old", sorted(REMOVED))
def test_a_removed_alias_does_not_import(old):
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(old)


def test_tune_verify_is_the_function():
    """``frictune.tune.verify`` is the function, whichever of the package's modules were imported."""
    import frictune.tune
    import frictune.tune.strategies.refine  # noqa: F401 - a submodule imported after the package

    assert callable(frictune.tune.verify)


def test_pyproject_lists_every_package():
    """A non-editable install ships only the listed packages."""
    found = {name for name, (is_pkg, _) in MODULES.items() if is_pkg}
    assert found <= set(PYPROJECT["packages"]), sorted(found - set(PYPROJECT["packages"]))
