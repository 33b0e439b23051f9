"""The documentation travels with the code: no reference outside the repository, links and
named tests that exist, data files that match their documented provenance."""

from __future__ import annotations

import ast
import functools
import hashlib
import os
import re
import shlex
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: not the repository's own files: environments, caches, build output (hidden folders other
#: than these are caches of tools, e.g. .pytest_cache, .hypothesis)
SKIP_DIRS = {"venv", "build", "dist", "__pycache__", "mutants"}  # mutants/: mutmut's working copy (git-ignored)
KEPT_HIDDEN = {".ci", ".github"}
#: markdown pages whose links are checked
PAGES = [ROOT / "README.md", ROOT / "notebooks" / "README.md", ROOT / "data" / "README.md",
         *sorted((ROOT / "docs").glob("*.md"))]

# patterns built from pieces, so that this file does not contain what it looks for
OUTSIDE = re.compile("|".join([
    re.escape("../" + "shared"), re.escape("shared" + "/DESIGN"), re.escape("shared" + "/seeds"),
    *(re.escape(f"/{d}/") for d in ("work", "tmp", "home", "root", "Users", "mnt")),
    r"\b[A-Z]:\\\\",
]))


def _skipped(d: str) -> bool:
    return d in SKIP_DIRS or d.endswith(".egg-info") or (d.startswith(".") and d not in KEPT_HIDDEN)


@functools.lru_cache(maxsize=1)
def _repo_text_files() -> tuple:
    out = []
    for top, dirs, files in os.walk(ROOT):
        dirs[:] = sorted(d for d in dirs if not _skipped(d))
        for name in sorted(files):
            if name == ".git":  # a worktree's pointer to its repository, not a file of the repository
                continue
            p = Path(top) / name
            if p.stat().st_size > 2_000_000:
                continue
            try:
                out.append((p.relative_to(ROOT), p.read_text(encoding="utf-8")))
            except UnicodeDecodeError:
                continue  # binary (the .mat records)
    return tuple(out)


def test_nothing_refers_outside_the_repository():
    """Code, tests, README, docs, notebooks, benchmarks, data: no path of a machine or of the
    project's private working folders."""
    hits = [f"{rel}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)}"
            for rel, text in _repo_text_files() for m in OUTSIDE.finditer(text)]
    assert not hits, "references outside the repository:\n" + "\n".join(hits)


def test_no_citation_of_the_brief_outside_the_repository():
    """The technical brief the project started from is not in the repository; its content
    is docs/design.md, which is what code and tests cite."""
    brief = "DESIGN" + ".md"
    cited = sorted(rel.as_posix() for rel, text in _repo_text_files() if brief in text)
    assert not cited, f"cite docs/design.md instead of {brief}: {cited}"


def _slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading."""
    s = heading.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def _headings(page: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return [m.group(1).strip() for m in re.finditer(r"^#{1,6}\s+(.+)$", text, re.M)]


LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    """Every relative link of a page points to an existing file (and heading, for #anchors)."""
    bad = []
    for target in LINK.findall(re.sub(r"```.*?```", "", page.read_text(), flags=re.S)):
        if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in {_slug(h) for h in _headings(dest)}:
            bad.append(f"{target}: no heading with that anchor")
    assert not bad, f"{page.relative_to(ROOT)}: " + "; ".join(bad)


DOC_REF = re.compile(r"docs/(\w+\.md)")
SECTION_REF = re.compile(r"docs/(\w+\.md)[,:]?[ \t]*\(?[ \t]*\"([^\"\n]+)\"")


def test_references_to_docs_name_existing_pages_and_sections():
    """``docs/<page>.md`` in code, tests and notebooks names a page that exists, and a quoted
    section name after it (as in ``docs/design.md, "Plant and friction"``) is part of one of
    its headings."""
    bad = []
    for rel, text in _repo_text_files():
        text = text.replace('\\"', '"')  # notebooks store their sources JSON-escaped
        for name in set(DOC_REF.findall(text)):
            if not (ROOT / "docs" / name).exists():
                bad.append(f"{rel}: docs/{name}")
        for name, section in SECTION_REF.findall(text):
            page = ROOT / "docs" / name
            if page.exists() and not any(section.lower() in h.lower() for h in _headings(page)):
                bad.append(f'{rel}: docs/{name}, "{section}"')
    assert not bad, "\n".join(bad)


def _test_functions(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}


def test_named_tests_and_files_in_the_docs_exist():
    """The design page says which test confirms each derived result: those tests (and every
    repository file the docs name in backticks) must exist."""
    bad = []
    for page in PAGES:
        text = page.read_text()
        for path, name in re.findall(r"`(tests/[\w/]+\.py)::(\w+)`", text):
            if not (ROOT / path).exists() or name not in _test_functions(ROOT / path):
                bad.append(f"{page.name}: {path}::{name}")
        for path in re.findall(r"`((?:frictune|identify|tune|tests|benchmarks|data|notebooks)/[\w/.\-]+)`", text):
            if "*" not in path and "{" not in path and not (ROOT / path).exists() and not (ROOT / "data" / path).exists():
                bad.append(f"{page.name}: {path}")
    assert not bad, "\n".join(bad)


TEST_REF = re.compile(r"tests/(test_\w+\.py)(?:::(\w+))?")


def test_tests_named_anywhere_exist():
    """A test file (and test function) that code, tests, benchmarks, notebooks or docs cite
    as the confirmation of something exists."""
    bad = sorted({f"{rel}: tests/{file}{'::' + name if name else ''}" for rel, text in _repo_text_files()
                  for file, name in TEST_REF.findall(text)
                  if not (ROOT / "tests" / file).exists() or (name and name not in _test_functions(ROOT / "tests" / file))})
    assert not bad, "\n".join(bad)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _folder_digest(folder: Path) -> str:
    lines = "".join(f"{_sha256(f)}  {f.name}\n" for f in sorted(folder.glob("*.csv")))
    return hashlib.sha256(lines.encode()).hexdigest()


def _documented_checksums() -> dict[str, str]:
    text = (ROOT / "docs" / "data.md").read_text().split("## Checksums", 1)[1]
    return dict(re.findall(r"^\| `([^`]+)` \| `([0-9a-f]{64})` \|", text, re.M))


def test_shipped_data_match_their_documented_checksums():
    """docs/data.md records the SHA-256 of every shipped file as taken from its source
    (unchanged originals); a drive folder by the digest of its files' digests."""
    sums = _documented_checksums()
    assert sums, "no checksum table in docs/data.md"
    data = ROOT / "data"
    got = {name: (_folder_digest(data / name) if name.endswith("/") else _sha256(data / name)) for name in sums}
    assert got == sums


def test_every_shipped_data_file_has_its_provenance():
    """Every data file of the package is covered by a row of the checksum table (itself or
    its folder), so none ships without its provenance in docs/data.md."""
    sums = _documented_checksums()
    code = {"__init__.py", "README.md", "make_table1_data.py"}
    data = ROOT / "data"
    missing = []
    for p in sorted(data.rglob("*")):
        rel = p.relative_to(data).as_posix()
        if p.is_dir() or p.name in code or "__pycache__" in rel:
            continue
        if rel not in sums and f"{p.parent.relative_to(data).as_posix()}/" not in sums:
            missing.append(rel)
    assert not missing, f"shipped without provenance in docs/data.md: {missing}"


def _readme_commands() -> list[str]:
    """The ``frictune ...`` lines of the README's bash blocks (continuations joined; the demo
    has its own test)."""
    text = (ROOT / "README.md").read_text()
    cmds = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words[:1] == ["frictune"] and words[1:2] != ["demo"]:
                cmds.append(line)
    return cmds


#: options whose value is a file the command writes
OUTPUTS = {"--out", "-o", "--plot", "--table", "--summary", "--map-plot"}


def test_readme_commands_parse(monkeypatch):
    """Every README command names existing commands and options with valid values (click
    parses it, from the repository root so the data paths resolve), and every file it
    reads (its arguments, and option values that are .json, .csv or .mat files) is shipped
    in the repository, a shipped record's name, or written by an earlier README command: a
    renamed data file, a typo, or a flag given a value (the value becomes an argument)
    fails here. Running them all is the slow test below."""
    import click

    from frictune.cli import app
    from frictune.identify.dynamic.cli import SHIPPED

    cmds = _readme_commands()
    assert len(cmds) >= 8
    monkeypatch.chdir(ROOT)
    written: set[str] = set()
    for line in cmds:
        args = shlex.split(line, comments=True)[1:]
        cmd, ctx = app, app.make_context("frictune", list(args))
        while isinstance(cmd, click.Group):
            name, cmd, args = cmd.resolve_command(ctx, args)
            ctx = cmd.make_context(name, list(args), parent=ctx)
        opts = {o: p for p in cmd.params if p.param_type_name == "option" for o in [*p.opts, *p.secondary_opts]}
        reads = [str(v) for p in cmd.params if p.param_type_name == "argument"
                 for v in (ctx.params[p.name] if p.nargs != 1 else [ctx.params[p.name]])]
        for word, value in zip(args, args[1:]):
            p = opts.get(word)
            if p is not None and not p.is_flag and word not in OUTPUTS and value.endswith((".json", ".csv", ".mat")):
                reads.append(value)
        missing = [r for r in reads if r not in written and r not in SHIPPED and not (ROOT / r).exists()]
        assert not missing, f"{line}: reads {missing}, which nothing ships or writes before it"
        written |= {value for word, value in zip(args, args[1:]) if word in OUTPUTS}


@pytest.mark.slow
def test_readme_commands_run_as_written(tmp_path, monkeypatch):
    """Every command of the README, in order, on the shipped data (a copy of data/ in an
    empty folder): exit 0 (or the exit code a trailing ``# exit N`` comment names), and every
    file it names with --out/--plot/--table written
    (about 1.5 minutes)."""
    from frictune.cli import main

    shutil.copytree(ROOT / "data", tmp_path / "data", ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.chdir(tmp_path)
    for line in _readme_commands():
        words = shlex.split(line, comments=True)
        expected = re.search(r"#\s*exit (\d)\s*$", line)  # a request the README shows failing
        assert main(words[1:]) == (int(expected.group(1)) if expected else 0), line
        outs = [words[i + 1] for i, w in enumerate(words[:-1]) if w in ("--out", "--plot", "--table")]
        assert all(Path(o).exists() for o in outs), line


@pytest.mark.slow
def test_readme_python_example_runs(tmp_path, monkeypatch):
    """The README's Python API example runs as written (figures to a file, no display)."""
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert blocks
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {})
