"""The distribution installs one top-level package, `howwhy`, with the same import names as the
editable install, and `howwhy --version` prints the distribution's version."""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
IMPORTS = "import howwhy.models.grammar, howwhy.inference.gep, howwhy.sims.openlock, howwhy.studies"


def build_wheel(folder: Path) -> Path:
    """Build from a copy of the sources, so that the build leaves nothing in the checkout."""
    source = folder.parent / "source"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for package in ("models", "inference", "sims", "studies"):
        shutil.copytree(ROOT / package, source / package, ignore=ignore)
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, source / name)
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            str(source),
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(folder),
        ],
        check=True,
        capture_output=True,
    )
    (wheel,) = folder.glob("howwhy-*.whl")
    return wheel


def test_wheel_has_one_top_level_package_and_imports_from_an_empty_directory(tmp_path):
    wheel = build_wheel(tmp_path / "wheel")
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
    top = {name.split("/")[0] for name in names}
    assert top == {"howwhy", f"howwhy-{metadata.version('howwhy')}.dist-info"}
    assert "howwhy/models/data/openbottle.pcfg" in names
    assert "howwhy/sims/bottle/data/openbottle/LICENSE" in names
    assert any(name.endswith(".dist-info/licenses/LICENSE") for name in names)
    # PEP 561: every code package of the wheel (a folder with an __init__.py) is marked typed
    packages = {name.rpartition("/")[0] for name in names if name.endswith("/__init__.py")}
    assert len(packages) >= 15
    assert sorted(p for p in packages if f"{p}/py.typed" not in names) == []

    target = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "-q",
            "--target",
            str(target),
            str(wheel),
        ],
        check=True,
        capture_output=True,
    )
    empty = tmp_path / "empty"
    empty.mkdir()
    # -S: no site-packages and no .pth files, so the editable install's finder is not in play;
    # the dependencies come from this environment's site-packages, after the wheel.
    path = f"{target}:{sysconfig.get_paths()['purelib']}:{sysconfig.get_paths()['platlib']}"
    code = IMPORTS + "; print(howwhy.models.grammar.__file__)"
    result = subprocess.run(
        [sys.executable, "-S", "-c", code],
        cwd=empty,
        env={"PYTHONPATH": path, "JAX_PLATFORMS": "cpu"},
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()).is_relative_to(target)


def editable() -> bool:
    import howwhy.models

    return Path(howwhy.models.__file__).parent == ROOT / "models"


@pytest.mark.skipif(not editable(), reason="howwhy is not installed editable here")
def test_editable_install_gives_the_same_import_names(tmp_path):
    result = subprocess.run(
        [sys.executable, "-c", IMPORTS + "; print(howwhy.models.grammar.__file__)"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()) == ROOT / "models" / "grammar.py"


def test_version_option_prints_the_distribution_version():
    result = subprocess.run(
        [sys.executable, "-m", "howwhy.studies.cli.main", "--version"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0
    assert result.stdout.strip() == f"howwhy {metadata.version('howwhy')}"


def test_the_project_has_a_licence_and_a_citation_of_the_dissertation():
    # issue 15 item 7: the project's own code is MIT; the OpenBottle data keeps its MIT licence
    import yaml  # a test dependency (pyproject's `test` extra)

    root = ROOT
    licence = (root / "LICENSE").read_text()
    assert licence.startswith("MIT License") and "Copyright (c) 2026 the howwhy authors" in licence
    assert "Yixin Zhu" in (root / "sims/bottle/data/openbottle/LICENSE").read_text()
    citation = yaml.safe_load((root / "CITATION.cff").read_text())
    assert citation["cff-version"] == "1.2.0"
    assert {"message", "title", "authors", "version"} <= set(citation)
    assert citation["version"] == "0.1.0" and citation["license"] == "MIT"
    thesis = citation["preferred-citation"]
    assert thesis["type"] == "thesis" and thesis["year"] == 2021
    assert thesis["title"].startswith("Learning How and Why: Causal Learning and Explanation")
    assert thesis["authors"] == [{"family-names": "Edmonds", "given-names": "Mark"}]
    assert thesis["institution"]["name"] == "University of California, Los Angeles"


def test_every_module_declaring_a_protocol_is_type_checked():
    import ast
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]["modules"])
    declaring = set()
    for package in ("models", "inference", "sims", "studies"):
        for path in (ROOT / package).rglob("*.py"):
            tree = ast.parse(path.read_text())
            bases = [
                base
                for node in ast.walk(tree)
                if isinstance(node, ast.ClassDef)
                for base in node.bases
            ]
            if any(
                getattr(base, "id", getattr(base, "attr", None)) == "Protocol" for base in bases
            ):
                parts = path.relative_to(ROOT).with_suffix("").parts
                declaring.add(".".join(("howwhy", *parts)))
    assert {"howwhy.inference.planners", "howwhy.studies.run.executor"} <= declaring
    assert sorted(declaring - listed) == []
    # the checker finds the namespace through these links (the editable install's hook it cannot)
    for package in ("models", "inference", "sims", "studies"):
        assert (ROOT / ".ci/typecheck/howwhy" / package).resolve() == ROOT / package
