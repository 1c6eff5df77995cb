"""The manual and the README: the site builds, every link resolves, every marked example runs as shown.

The examples convention (docs/development.md): a fenced ``console`` block right after
``<!-- example -->`` (or ``<!-- example: slow -->``) is run in a temporary copy of ``data/`` and
``pipeline.toml``; its ``$ `` lines run one after the other through the shell, each must exit 0, and
what each prints (stdout and stderr together, blank lines aside) must match the lines shown after it,
where a line ``...`` stands for any number of lines and ``...`` inside a line for any text.
Every ``python`` block runs too (a ``>>>`` block as a doctest); one right after ``<!-- example: slow -->``
(a whole campaign, a fit with its hold check) only with ``--slow``, as CI and the README's test command run.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
PAGES = [README, *sorted(DOCS.glob("*.md"))]

FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.S | re.M)
CODE_SPAN = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*#*\s*$", re.M)
MARKED = re.compile(r"<!--\s*(example(?::\s*slow)?|no-example:[^>]*?)\s*-->[ \t]*\n```console[ \t]*\n(.*?)^```",
                    re.S | re.M)
ANY_CONSOLE = re.compile(r"^```console[ \t]*$", re.M)
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _prose(text: str) -> str:
    """The text without fenced blocks and code spans (links inside code are not links)."""
    return CODE_SPAN.sub("", FENCE.sub("", text))


def _slug(heading: str) -> str:
    """Python-Markdown's toc slug (what mkdocs uses; GitHub agrees for plain-word headings)."""
    from markdown.extensions.toc import slugify

    text = re.sub(r"[`*_]{1,2}([^`*]+?)[`*_]{1,2}", r"\1", heading)
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    return slugify(text, "-")


def _anchors(path: Path) -> set[str]:
    return {_slug(h) for h in HEADING.findall(FENCE.sub("", path.read_text(encoding="utf-8")))}


def _links(path: Path):
    for target in LINK.findall(_prose(path.read_text(encoding="utf-8"))):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        yield target


# --- the site and the links -----------------------------------------------------------------------

def test_mkdocs_strict_build(tmp_path):
    # strict: a broken link, a missing anchor or a page missing from nav fails the build
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q",
                          "-f", str(ROOT / "mkdocs.yml"), "-d", str(tmp_path / "site")],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert (tmp_path / "site" / "index.html").is_file()
    assert (tmp_path / "site" / "fit" / "index.html").is_file()


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_relative_links_resolve(page):
    broken = []
    for target in _links(page):
        file, _, anchor = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(f"{target}: no heading with anchor #{anchor}")
    assert not broken, f"{_rel(page)}: " + "; ".join(broken)


def test_readme_links_every_docs_page():
    linked = {(README.parent / t.partition("#")[0]).resolve() for t in _links(README)}
    missing = [_rel(p) for p in sorted(DOCS.glob("*.md")) if p.resolve() not in linked]
    assert not missing, f"README.md links no docs page {missing}"


def test_readme_is_the_front_door():
    text = README.read_text(encoding="utf-8")
    assert len(text.encode()) < 8 * 1024
    # it opens with the two set-up commands, and the second is exactly what CI runs
    body = text.split("\n", 1)[1].lstrip()
    blocks = re.findall(r"```bash\n(.*?)\n```", body, re.S)
    assert body.startswith("```bash\n") and len(blocks) >= 2
    install_run, install_test = blocks[0].strip(), blocks[1].strip()
    assert install_run.endswith("pip install -e . && beadflow run")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").strip().splitlines()[-1].strip()
    assert ci == install_test, (ci, install_test)   # CI runs the README's test command verbatim


def test_no_page_restates_another():
    # one copy of every fact: no sentence of the prose (code blocks aside) appears on two pages
    where: dict[str, set[str]] = {}
    for page in [*PAGES, DOCS / "figures" / "README.md"]:
        prose = re.sub(r"\s+", " ", FENCE.sub("", page.read_text(encoding="utf-8")))
        for sentence in re.split(r"(?<=[.;:])\s+", prose):
            if len(sentence.strip()) >= 60:
                where.setdefault(sentence.strip(), set()).add(_rel(page))
    twice = {s[:80]: sorted(p) for s, p in where.items() if len(p) > 1}
    assert not twice, f"sentences on two pages (keep one, link from the other): {twice}"


# --- the examples -----------------------------------------------------------------------------------

def _blocks():
    """(page, line, slow, text) of every marked example."""
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for m in MARKED.finditer(text):
            if m.group(1).startswith("example"):
                yield page, text.count("\n", 0, m.start()) + 1, m.group(1).endswith("slow"), m.group(2)


def _parse(block: str) -> list[tuple[str, list[str]]]:
    steps: list[tuple[str, list[str]]] = []
    for line in block.splitlines():
        if line.startswith("$ "):
            steps.append((line[2:], []))
        elif steps:
            steps[-1][1].append(line)
        elif line.strip():
            raise ValueError(f"output before the first command: {line!r}")
    return steps


def _matches(expected: list[str], printed: str) -> bool:
    parts = []
    for line in (x.rstrip() for x in expected):
        if not line:
            continue
        if line == "...":
            parts.append(r"(?:[^\n]*\n)*?")
        else:
            parts.append(".*".join(re.escape(p) for p in line.split("...")) + r"\n")
    lines = [x.rstrip() for x in ANSI.sub("", printed).splitlines() if x.strip()]
    return re.fullmatch("".join(parts), "".join(x + "\n" for x in lines), re.S) is not None


def _project_copy(dest: Path) -> None:
    # the raw data and the campaign file; no earlier outputs (data/processed) come along
    shutil.copytree(ROOT / "data", dest / "data", ignore=lambda d, names: ["processed"] if Path(d) == ROOT / "data" else [])
    (dest / "data" / "processed").mkdir()
    shutil.copy2(ROOT / "pipeline.toml", dest / "pipeline.toml")


def _files(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}


def _not_ignored(paths: set[str]) -> list[str]:
    """Those of ``paths`` (relative to the project) that git would not ignore."""
    if not paths:
        return []
    out = subprocess.run(["git", "check-ignore", "--no-index", "--stdin"], input="\n".join(sorted(paths)),
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode in (0, 1), out.stderr
    return sorted(paths - set(out.stdout.split("\n")))


EXAMPLES = [pytest.param(text, id=f"{_rel(page)}:{line}", marks=[pytest.mark.slow] if slow else [])
            for page, line, slow, text in _blocks()]


def test_there_are_examples():
    assert any("README.md" in p.id for p in EXAMPLES)
    assert len(EXAMPLES) >= 8


@pytest.mark.parametrize("page", PAGES, ids=_rel)
def test_every_console_block_is_marked(page):
    # a console block is either a checked example or says why it is not one
    text = page.read_text(encoding="utf-8")
    assert len(ANY_CONSOLE.findall(text)) == len(MARKED.findall(text)), (
        f"{_rel(page)}: a ```console block without <!-- example --> or <!-- no-example: why -->")


def test_the_matcher_can_fail():
    printed = "a: 20 steps\nb: 3 ms\n\nwrote x\n"
    assert _matches(["a: 20 steps", "b: ... ms", "wrote x"], printed)
    assert _matches(["...", "wrote x"], printed)
    assert _matches(["a: ...", "..."], printed)
    assert not _matches(["a: 21 steps", "..."], printed)
    assert not _matches(["a: 20 steps"], printed)            # unshown lines need a `...`
    assert not _matches(["...", "wrote y"], printed)


@pytest.mark.parametrize("block", EXAMPLES)
def test_example_runs_as_shown(block, tmp_path):
    project = tmp_path / "project"
    _project_copy(project)
    before = _files(project)
    env = dict(os.environ, PYTHONUNBUFFERED="1", NO_COLOR="1", TERM="dumb", COLUMNS="200",
               PATH=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
    for command, expected in _parse(block):
        out = subprocess.run(["bash", "-c", command], cwd=project, env=env, stdin=subprocess.DEVNULL,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=1800)
        shown = "\n".join(expected)
        assert out.returncode == 0, f"$ {command}\nexit code {out.returncode}; printed:\n{out.stdout}"
        assert _matches(expected, out.stdout), f"$ {command}\nthe docs show:\n{shown}\nit printed:\n{out.stdout}"
    # whatever an example writes must be a place git ignores (pasted into a checkout, it leaves no litter)
    litter = _not_ignored(_files(project) - before)
    assert not litter, f"the example writes files git does not ignore: {litter[:5]}"


# --- the Python snippets ----------------------------------------------------------------------------

PY_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```", re.S | re.M)
SLOW_BEFORE = re.compile(r"<!--\s*example:\s*slow\s*-->[ \t]*\n\Z")
IMPORT = re.compile(r"^\s*from\s+(beadflow[\w.]*)\s+import\s+([\w, ]+)$|^\s*import\s+([\w., ]+)$", re.M)


def _imports():
    for page in PAGES:
        for block in PY_BLOCK.findall(page.read_text(encoding="utf-8")):
            for m in IMPORT.finditer(block):
                if m.group(1):
                    yield page, m.group(1), [n.strip() for n in m.group(2).split(",") if n.strip()]
                else:
                    for mod in (n.strip() for n in m.group(3).split(",")):
                        if mod.startswith("beadflow"):
                            yield page, mod, []


def _python_blocks():
    """(page, line, slow, text) of every ```python block of the docs."""
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for m in PY_BLOCK.finditer(text):
            slow = SLOW_BEFORE.search(text, 0, m.start()) is not None
            yield page, text.count("\n", 0, m.start()) + 1, slow, m.group(1)


PYTHON_BLOCKS = [pytest.param(text, id=f"{_rel(page)}:{line}", marks=[pytest.mark.slow] if slow else [])
                 for page, line, slow, text in _python_blocks()]


def test_there_are_python_blocks():
    assert len(PYTHON_BLOCKS) >= 8 and any("python.md" in p.id for p in PYTHON_BLOCKS)


@pytest.mark.parametrize("block", PYTHON_BLOCKS)
def test_python_block_runs(block, tmp_path):
    """Every Python block runs as shown, in a fresh copy of the project (``data/``, ``pipeline.toml``): a
    script block must run without error; a ``>>>`` block is a doctest whose outputs must match."""
    project = tmp_path / "project"
    _project_copy(project)
    before = _files(project)
    env = dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))
    if block.lstrip().startswith(">>>"):
        (project / "block.txt").write_text(block, encoding="utf-8")
        code = ("import doctest, sys; r = doctest.testfile('block.txt', module_relative=False, "
                "optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE); sys.exit(1 if r.failed else 0)")
        cmd = [sys.executable, "-c", code]
    else:
        (project / "block.py").write_text(block, encoding="utf-8")
        cmd = [sys.executable, "block.py"]
    out = subprocess.run(cmd, cwd=project, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, f"the block failed:\n{block}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    litter = _not_ignored(_files(project) - before - {"block.py", "block.txt"})
    assert not litter, f"the block writes files git does not ignore: {litter[:5]}"


@pytest.mark.parametrize("page, module, names", [pytest.param(*x, id=f"{_rel(x[0])}:{x[1]}") for x in _imports()])
def test_python_snippets_import_what_exists(page, module, names):
    # every name a snippet imports exists (a quick check; test_python_block_runs runs them)
    import importlib

    mod = importlib.import_module(module)
    missing = [n for n in names if not hasattr(mod, n)]
    assert not missing, f"{_rel(page)}: {module} has no {missing}"


# --- the example data's regenerate recipe -------------------------------------------------------------

@pytest.mark.slow
def test_the_example_data_regenerate_recipe_runs_and_matches(tmp_path):
    """data/raw/example/README.md's "Regenerate" lines run as shown (into a new folder: raw data is never
    written) and their comparison with the bundled logs passes."""
    text = (ROOT / "data" / "raw" / "example" / "README.md").read_text(encoding="utf-8")
    section = text.split("## Regenerate", 1)[1].split("\n## ", 1)[0]
    commands = [line[4:] for line in section.splitlines() if line.startswith("    ") and line.strip()]
    assert len(commands) == 3 and all("data/raw/example/" in c for c in commands) and "cmp " in commands[-1]
    project = tmp_path / "project"
    _project_copy(project)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]),
               PATH=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
    for command in commands:
        out = subprocess.run(["bash", "-c", command], cwd=project, env=env, capture_output=True, text=True, timeout=900)
        assert out.returncode == 0, f"$ {command}\n{out.stdout}{out.stderr}"
    for run in ("rigid-syringe", "silicone-sleeve"):
        assert (project / "out" / "regenerated" / run / "balance.txt").stat().st_size > 10_000
