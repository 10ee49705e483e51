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
    """Every code package is listed; the other listed names are data folders (listed so that
    setuptools installs them without a warning), each existing with package data declared."""
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(setuptools["packages"])
    code = {
        module_name(init) for package in PACKAGES for init in (ROOT / package).rglob("__init__.py")
    }
    assert code <= listed, f"not installed: {sorted(code - listed)}"
    for name in listed - code:
        top, *rest = name.split(".")[1:]
        folder = ROOT / setuptools["package-dir"][f"howwhy.{top}"] / Path(*rest)
        assert folder.is_dir() and not (folder / "__init__.py").exists(), name
        assert name in setuptools["package-data"], f"data folder {name} declares no files"


def test_studies_top_level_holds_only_folders():
    loose = [p.name for p in (ROOT / "studies").glob("*.py") if p.name != "__init__.py"]
    assert not loose, loose


def _private_uses(path: Path, modules: dict[str, Path]) -> list[str]:
    """Names starting with one underscore that ``path`` takes from another project module."""
    tree = ast.parse(path.read_text(), filename=str(path))
    aliases, found = {}, []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module in modules and node.level == 0:
            for alias in node.names:
                if f"{node.module}.{alias.name}" in modules:  # a submodule, bound to a name
                    aliases[alias.asname or alias.name] = f"{node.module}.{alias.name}"
                elif alias.name.startswith("_") and not alias.name.startswith("__"):
                    found.append(f"{node.module}.{alias.name}")
        elif isinstance(node, ast.Import):
            aliases.update({a.asname: a.name for a in node.names if a.name in modules and a.asname})
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in aliases
            and node.attr.startswith("_")
            and not node.attr.startswith("__")
        ):
            found.append(f"{aliases[node.value.id]}.{node.attr}")
    return found


def test_no_module_reaches_into_another_modules_private_helpers():
    modules = project_modules()
    bad = [
        f"{name} uses {used}"
        for name, path in modules.items()
        for used in _private_uses(path, modules)
        if not used.startswith(name + ".")
    ]
    assert not bad, bad


def test_the_causal_learners_have_one_home():
    """Chapter 3's learners, their spaces, the graph edit distance and the atomic schemas live
    in inference/causal/, once; the learners share one contract and one registry."""
    from howwhy.inference.causal.learners import LEARNERS, Learner, make_learner

    modules = project_modules()
    causal = {n.rsplit(".", 1)[1] for n in modules if n.startswith("howwhy.inference.causal.")}
    assert causal == {
        "bottom_up", "compact", "faithful", "graphs", "hypothesis_space", "learners", "names",
        "sampled",
    }  # fmt: skip
    old = {"causal_agent", "faithful_agent", "sampled_agent", "hypothesis_space"}
    assert not {f"howwhy.inference.{n}" for n in old} & set(modules)
    # one graph edit distance and one atomic-schema builder in the whole project
    defining = {
        function: sorted(
            name
            for name, path in modules.items()
            if any(
                isinstance(node, ast.FunctionDef) and node.name == function
                for node in ast.walk(ast.parse(path.read_text()))
            )
        )
        for function in ("graph_edit_distance", "atomic_pairs")
    }
    assert defining == {
        "graph_edit_distance": ["howwhy.inference.causal.graphs"],
        "atomic_pairs": ["howwhy.inference.causal.graphs"],
    }
    assert set(LEARNERS) == {"faithful", "sampled", "compact"}
    for name in LEARNERS:
        assert isinstance(make_learner(name, seed=0), Learner), name
