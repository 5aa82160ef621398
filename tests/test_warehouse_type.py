"""One warehouse type on the way in: a root becomes a ``Warehouse`` at the edge (the CLI, the
flows, the benchmarks, the tests' helpers: ``Warehouse.at``), and the library (``pipeline/``,
``training/``) takes that ``Warehouse`` as ``wh`` - no library function takes a root, and none
converts one again."""

from __future__ import annotations

import ast

import pytest

from pipeline.paths import REPO_ROOT

LIBRARY = ("pipeline", "training")
#: a root's names: a library function that takes one of these takes a root, not a Warehouse
ROOT_NAMES = {"warehouse", "warehouse_root", "wh_root", "root_path"}
#: the functions of the library that convert a root, each an edge of its own: the runner's
#: ``python -m pipeline.warehouse ... [ROOT]``, ``train`` (its config names a root:
#: ``TrainConfig.warehouse``, as the CLI and the retrain flow give it) and the ingest's parameter
#: check (the flow's ``warehouse_root`` parameter, checked before Prefect starts by the CLI too)
CONVERTERS = {("pipeline/warehouse/__init__.py", "main"), ("training/train.py", "train"),
              ("pipeline/ingest/parameters.py", "check_parameters")}
#: the converters that are gone (a root, a Warehouse or a database file, all taken)
GONE = {"as_warehouse", "database_of"}


def _modules():
    for top in LIBRARY:
        for path in sorted((REPO_ROOT / top).rglob("*.py")):
            yield path.relative_to(REPO_ROOT).as_posix(), ast.parse(path.read_text())


def _functions(tree):
    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def test_the_scan_sees_the_library():
    names = {f.name for _, tree in _modules() for f in _functions(tree)}
    assert {"connect", "build_snapshot", "ingest_file", "game_files", "refresh"} <= names


@pytest.mark.parametrize("rel,tree", list(_modules()), ids=lambda v: v if isinstance(v, str) else "")
def test_library_functions_take_a_warehouse_as_wh(rel, tree):
    bad = []
    for f in _functions(tree):
        for a in f.args.posonlyargs + f.args.args + f.args.kwonlyargs:
            ann = ast.unparse(a.annotation) if a.annotation is not None else ""
            if (a.arg in ROOT_NAMES and (rel, f.name) not in CONVERTERS) or ("Warehouse" in ann and (a.arg != "wh" or "str" in ann or "Path" in ann)):
                bad.append(f"{f.name}({a.arg}: {ann or '?'}) line {f.lineno}")
        if f.name in GONE:
            bad.append(f"def {f.name} line {f.lineno}")
    assert not bad, f"{rel}: " + "; ".join(bad)


@pytest.mark.parametrize("rel,tree", list(_modules()), ids=lambda v: v if isinstance(v, str) else "")
def test_no_library_function_converts_a_root_again(rel, tree):
    bad = []
    for f in _functions(tree):
        for n in ast.walk(f):
            if not isinstance(n, ast.Call):
                continue
            fn = n.func
            name = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", None)
            at = name == "at" and isinstance(fn, ast.Attribute) and getattr(fn.value, "id", None) == "Warehouse"
            if name in GONE or (at and (rel, f.name) not in CONVERTERS):
                bad.append(f"{f.name} line {n.lineno}: {ast.unparse(n)}")
    assert not bad, f"{rel}: " + "; ".join(bad)
