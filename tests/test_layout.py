"""The package layout (docs/README.md, "Where a change goes"): each folder is a layer, a
module imports only from its own layer or the ones below; the old flat paths are aliases
of the moved modules for one release, and the product's own code never uses them."""

import ast
import importlib
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: repository folder -> import name (pyproject's package-dir; identify/ has its own owner)
TOPS = {"frictune": "frictune", "tune": "frictune.tune"}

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
    ("interfaces", ["frictune.__main__", "frictune.cli", "frictune.tune.cli", "frictune.identify.cli", "frictune.identify.static.cli",
                    "frictune.identify.dynamic.cli"]),
]


def _layer(module: str) -> int:
    """Index of the layer of ``module`` (the longest matching prefix)."""
    best, rank = "", None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > len(best):
                best, rank = p, i
    assert rank is not None, f"{module} is in no layer of tests/test_layout.py"
    return rank


def _is_alias(path: Path) -> bool:
    return "sys.modules[__name__] =" in path.read_text()


def _modules():
    """(import name, is package, path) of every module of frictune/ and tune/ but the aliases."""
    for folder, top in TOPS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            is_pkg = parts[-1] == "__init__"
            name = ".".join([top, *parts[:-1]] if is_pkg else [top, *parts])
            if not _is_alias(path):
                yield name, is_pkg, path


def _imports(name: str, is_pkg: bool, path: Path):
    """Every frictune module ``path`` imports (also inside functions), absolute."""
    package = name.split(".") if is_pkg else name.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([base] if base else []))
            if base.split(".")[0] == "frictune":  # ``from . import friction`` imports a module
                yield from (f"{base}.{a.name}" if f"{base}.{a.name}" in KNOWN else base for a in node.names)
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names if a.name.split(".")[0] == "frictune")


def _names(folder: str, top: str):
    for path in (ROOT / folder).rglob("*.py"):
        parts = path.relative_to(ROOT / folder).with_suffix("").parts
        yield ".".join([top, *parts[:-1]] if parts[-1] == "__init__" else [top, *parts])


#: every module and package name (aliases and identify/ included)
KNOWN = {n for folder, top in [*TOPS.items(), ("identify", "frictune.identify")] for n in _names(folder, top)}
ALIASES = sorted(f"{TOPS[p.parent.name]}.{p.stem}" for folder in TOPS for p in (ROOT / folder).glob("*.py")
                 if _is_alias(p))


def test_every_module_imports_only_from_its_layer_or_below():
    wrong = [f"{name} ({LAYERS[_layer(name)][0]}) imports {dep} ({LAYERS[_layer(dep)][0]})"
             for name, is_pkg, path in _modules() for dep in _imports(name, is_pkg, path)
             if _layer(dep) > _layer(name)]
    assert not wrong, wrong


def test_the_product_imports_the_new_paths_never_an_alias():
    used = [f"{name} imports {dep}" for name, is_pkg, path in _modules() for dep in _imports(name, is_pkg, path)
            if dep in ALIASES]
    assert not used, used


def test_pyproject_lists_every_package():
    """A non-editable install ships only the listed packages."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {name for name, is_pkg, _ in _modules() if is_pkg}
    assert found <= listed, sorted(found - listed)
