"""Imports point one way: between the top-level packages, and between the wings of ``pipeline/``.

The layers are declared here once and listed in docs/architecture.md ("Layers"); a test keeps the
page equal to them. A module may import its own wing and any wing of a lower layer, never a wing
of its own layer or above, and never a private name (``_x``) or private module of another wing.
Every module of ``pipeline/`` belongs to a wing, so a new module has to be placed.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "architecture.md"

#: the top-level packages, lowest first
PACKAGES = ("pipeline", "training", "flows", "cli")

#: the wings of pipeline/, lowest layer first; a wing is a sub-package, or for the bottom layer
#: the modules at pipeline/'s top level that every wing uses
WING_LAYERS: tuple[dict[str, tuple[str, ...]], ...] = (
    {"base": ("pipeline.schema", "pipeline.errors", "pipeline.problems", "pipeline.paths", "pipeline.options",
              "pipeline.atomic", "pipeline.lake")},
    {"formats": ("pipeline.formats",), "archive": ("pipeline.archive",)},
    {"warehouse": ("pipeline.warehouse",)},
    {"ingest": ("pipeline.ingest",)},
    {"snapshot": ("pipeline.snapshot",)},
    {"viewing": ("pipeline.viewing",), "simulate": ("pipeline.simulate",)},
)

#: imports that run against the layers, each with the reason it is still there
EXCEPTIONS: dict[tuple[str, str], str] = {}

#: modules that may import Prefect (the flows, and the CLI's server command)
PREFECT_PACKAGES = ("flows", "cli")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules(package: str) -> dict[str, Path]:
    return {module_name(p): p for p in sorted((ROOT / package).rglob("*.py"))}


def imports(path: Path) -> list[tuple[str, list[str], int]]:
    """(module, names imported from it, line) of every absolute import of ``path``, lazy ones included."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.module, [a.name for a in node.names], node.lineno))
        elif isinstance(node, ast.Import):
            out.extend((a.name, [], node.lineno) for a in node.names)
    return out


def wing_of(module: str) -> tuple[int, str] | None:
    for layer, wings in enumerate(WING_LAYERS):
        for wing, prefixes in wings.items():
            if any(module == p or module.startswith(p + ".") for p in prefixes):
                return layer, wing
    return None


def targets(module: str, names: list[str], known: set[str]) -> list[str]:
    """The modules an import reaches: ``from pipeline.warehouse import db`` reaches ``pipeline.warehouse.db``."""
    subs = [f"{module}.{n}" for n in names if f"{module}.{n}" in known]
    return subs or [module]


def test_top_level_packages_import_down_only():
    bad = []
    for i, pkg in enumerate(PACKAGES):
        above = PACKAGES[i + 1:]
        for mod, path in modules(pkg).items():
            for target, _, line in imports(path):
                top = target.split(".")[0]
                if top in above:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {target} ({pkg} is below {top})")
                if top == "prefect" and pkg not in PREFECT_PACKAGES:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports Prefect outside {PREFECT_PACKAGES}")
    assert not bad, "\n".join(bad)


def test_every_pipeline_module_is_in_a_wing():
    assert [m for m in modules("pipeline") if m != "pipeline" and wing_of(m) is None] == []


def violations(mods: dict[str, Path]) -> tuple[list[str], set[tuple[str, str]]]:
    """What breaks the wings' rule among ``mods`` (module name -> file), and the exceptions used."""
    known = set(mods)
    bad, used = [], set()
    for mod, path in mods.items():
        if mod == "pipeline":
            continue
        layer, wing = wing_of(mod)
        for target, names, line in imports(path):
            if not target.startswith("pipeline"):
                continue
            for reached in targets(target, names, known):
                placed = wing_of(reached)
                if placed is None or placed[1] == wing:
                    continue
                t_layer, t_wing = placed
                where = f"{path.name}:{line} ({mod})"
                key = (mod, ".".join(reached.split(".")[:2]))
                if t_layer >= layer:
                    if key in EXCEPTIONS:
                        used.add(key)
                        continue
                    bad.append(f"{where}: {wing} (layer {layer}) imports {reached} ({t_wing}, layer {t_layer})")
                private = [n for n in names if n.startswith("_")] + [
                    p for p in reached.split(".") if p.startswith("_") and not p.startswith("__")]
                if private:
                    bad.append(f"{where}: {wing} imports {private} of the {t_wing} wing: private names stay inside")
    return bad, used


def test_wings_import_inward_or_down():
    bad, used = violations(modules("pipeline"))
    assert not bad, "\n".join(bad)
    assert used == set(EXCEPTIONS), f"exceptions no longer needed: {set(EXCEPTIONS) - used}"


def test_the_rule_finds_an_upward_import_a_sideways_one_and_a_private_name(tmp_path):
    files = {
        "pipeline.ingest.worker": "from pipeline.snapshot.build import build_snapshot\n",
        "pipeline.viewing.replay": "from pipeline.simulate import match\n",
        "pipeline.snapshot.plan": "from pipeline.ingest.manifest import _row, ManifestRow\n",
        "pipeline.snapshot.spec": "from pipeline.warehouse import db\nfrom pipeline.snapshot import splits\n",
    }
    mods = {}
    for name, text in files.items():
        path = tmp_path / (name.replace(".", "_") + ".py")
        path.write_text(text)
        mods[name] = path
    bad, _ = violations(mods)
    assert len(bad) == 3, bad
    assert "ingest (layer 3) imports pipeline.snapshot.build (snapshot, layer 4)" in bad[0]
    assert "viewing (layer 5) imports pipeline.simulate" in bad[1]
    assert "['_row']" in bad[2]


def documented_layers() -> list[list[str]]:
    text = DOC.read_text()
    section = re.search(r"^## Layers\n(.*?)(?=^## )", text, re.S | re.M)
    assert section, "docs/architecture.md has no '## Layers' section"
    rows = re.findall(r"^\| (\d+) \| ([^|]+) \|", section.group(1), re.M)
    return [sorted(re.findall(r"`([\w/]+)`", names)) for _, names in rows]


def test_the_page_lists_the_layers():
    want = [sorted(f"{w}/" if w != "base" else m.split(".")[-1] for w, ms in layer.items() for m in (ms if w == "base" else ms[:1]))
            for layer in WING_LAYERS]
    assert documented_layers() == want
