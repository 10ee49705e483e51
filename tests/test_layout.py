"""The package layout of the design card: one `howwhy` namespace, no import cycles anywhere."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("models", "inference", "sims", "studies")
# Allowed directions between layers (studies -> inference -> models; studies -> sims).
ALLOWED = {
    "models": {"models"},
    "inference": {"inference", "models"},
    "sims": {"sims"},
    "studies": {"studies", "inference", "models", "sims"},
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return "howwhy." + ".".join(parts)


def project_modules() -> dict[str, Path]:
    return {module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}


def imported_modules(path: Path, modules: dict[str, Path]) -> set[str]:
    """Every project module ``path`` imports, at any depth (functions and TYPE_CHECKING too)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        for name in names:
            if name in modules:
                found.add(name)
    return found


def import_graph() -> nx.DiGraph:
    modules = project_modules()
    graph = nx.DiGraph()
    graph.add_nodes_from(modules)
    for name, path in modules.items():
        for target in imported_modules(path, modules):
            # a package's own __init__ is imported by every submodule: not an edge of ours
            if not name.startswith(target + ".") and target != name:
                graph.add_edge(name, target)
    return graph


def test_no_import_cycles_anywhere():
    cycles = list(nx.simple_cycles(import_graph()))
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c + c[:1]) for c in cycles[:5])


def test_layers_import_only_downwards_and_chapters_keep_to_themselves():
    bad = []
    for source, target in import_graph().edges:
        layer, to_layer = source.split(".")[1], target.split(".")[1]
        if to_layer not in ALLOWED[layer]:
            bad.append(f"{source} -> {target}")
        if layer == to_layer == "studies":
            chapter, to_chapter = source.split(".")[2:3], target.split(".")[2:3]
            systems = {"bottle", "openlock", "scout"}
            if set(chapter) <= systems and set(to_chapter) <= systems and chapter != to_chapter:
                bad.append(f"{source} -> {target} (one chapter's study imports another's)")
    assert not bad, bad


def test_every_package_folder_is_installed():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(config["tool"]["setuptools"]["packages"])
    on_disk = {
        module_name(init) for package in PACKAGES for init in (ROOT / package).rglob("__init__.py")
    }
    assert listed == on_disk


def test_studies_top_level_holds_only_folders():
    loose = [p.name for p in (ROOT / "studies").glob("*.py") if p.name != "__init__.py"]
    assert not loose, loose
