"""Docs and comments that cannot drift from the code.

- docs/architecture.md's module table ("## Modules") names every module of ``pipeline/``,
  ``training/``, ``flows/`` and ``cli/`` (a folder entry, ``pipeline/formats/``, covers the modules
  inside it) and names only paths that exist;
- the deployments that page lists are the deployments ``flows/serving.py`` serves;
- no issue number sits in the code's comments or docstrings (an issue tracker's numbers mean
  nothing to a reader of the code: say what the line means instead);
- every dotted name of the project's packages in backticks in docs/*.md and README.md resolves
  (an importable module, or an attribute of one).
"""

from __future__ import annotations

import re
from pathlib import Path

from tests.test_architecture import resolve

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "architecture.md"
#: the packages whose modules the table lists
PACKAGES = ("pipeline", "training", "flows", "cli")
#: the folders whose Python files may not name an issue
CODE_DIRS = ("pipeline", "training", "flows", "cli", "bench", "scripts")
ISSUE = re.compile(r"[Ii]ssue[ -]?#?[0-9]+")
#: a dotted name of the project's packages, in backticks (a call's parentheses and arguments dropped)
DOTTED = re.compile(r"`((?:pipeline|training|flows|cli)(?:\.[A-Za-z_]\w*)+)(?:\([^`]*\))?`")


def deployment_names(text: str) -> list[str]:
    """In the row of flows/deployments.py: every name in backticks that is not a file or a folder."""
    return [n for n in re.findall(r"`([^`]+)`", text) if "." not in n and not n.endswith("/")]


def section(text: str, title: str) -> str:
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert m, f"docs/architecture.md has no '## {title}' section"
    return m.group(1)


def table_rows() -> list[tuple[list[str], str]]:
    """(the paths in backticks of the first column, the rest of the row) of the module table."""
    rows = []
    for line in section(DOC.read_text(), "Modules").splitlines():
        cells = line.split("|")
        if len(cells) < 3 or set(cells[1].strip()) <= {"-", ":"} or cells[1].strip() == "module":
            continue
        rows.append((re.findall(r"`([^`]+)`", cells[1]), "|".join(cells[2:])))
    return rows


def modules() -> list[str]:
    """Every Python file of the packages, as a path under the repository (an ``__init__.py`` with
    no more than a docstring is the folder itself, named by its modules)."""
    out = []
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            rel = p.relative_to(ROOT).as_posix()
            if p.name == "__init__.py" and not _has_code(p):
                continue
            out.append(rel)
    return out


def _has_code(path: Path) -> bool:
    import ast

    body = ast.parse(path.read_text()).body
    return any(not (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)) for n in body)


def test_the_module_table_names_every_module_and_only_existing_ones():
    listed = [p for paths, _ in table_rows() for p in paths]
    missing = [p for p in listed if not (ROOT / p).exists()]
    assert not missing, f"docs/architecture.md lists paths that do not exist: {missing}"
    folders = [p for p in listed if p.endswith("/")]
    unlisted = [m for m in modules() if m not in listed and not any(m.startswith(f) for f in folders)]
    assert not unlisted, f"modules docs/architecture.md's table does not name: {unlisted}"


def test_the_documented_deployments_are_the_served_ones():
    from flows.deployments import all_deployments

    served = {f"{d.flow_name}/{d.name}" for d in all_deployments("/nonexistent-warehouse")}
    rows = [rest for paths, rest in table_rows() if "flows/deployments.py" in paths]
    assert len(rows) == 1, "docs/architecture.md's table has no row for flows/deployments.py"
    assert set(deployment_names(rows[0])) == served


def test_no_issue_numbers_in_code():
    hits = []
    for d in CODE_DIRS:
        for p in sorted((ROOT / d).rglob("*.py")):
            for i, line in enumerate(p.read_text().splitlines(), 1):
                if ISSUE.search(line):
                    hits.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not hits, "issue numbers in code (say what they mean instead):\n" + "\n".join(hits)


def documented_names() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for doc in sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]:
        for name in DOTTED.findall(doc.read_text()):
            out.setdefault(name, []).append(doc.relative_to(ROOT).as_posix())
    return out


def test_every_dotted_name_in_the_docs_resolves():
    names = documented_names()
    assert any(n.startswith("pipeline.") for n in names)  # the pattern finds the docs' names
    bad = []
    for name, where in sorted(names.items()):
        try:
            resolve(name)
        except (ImportError, AttributeError) as exc:
            bad.append(f"{name} ({', '.join(sorted(set(where)))}): {type(exc).__name__}: {exc}")
    assert not bad, "dotted names in the docs that name nothing:\n" + "\n".join(bad)


def test_the_checks_find_what_they_look_for():
    assert ISSUE.search("# fixed in issue 17") and ISSUE.search("Issue #3") and not ISSUE.search("the issues")
    assert DOTTED.findall("`pipeline.ingest.worker.ingest_file(path)` and `pipeline` and `training.x`") == [
        "pipeline.ingest.worker.ingest_file", "training.x"]
    assert deployment_names("(`ingest/batch`, `flows/serving.py`, `build-training`, `cli/`, `retrain/nightly`)") == [
        "ingest/batch", "build-training", "retrain/nightly"]
