"""The house is an import-linter contract (``[tool.importlinter]`` in ``pyproject.toml``) that
the suite runs: one layers contract — bench → protocols → drivers | sim_hw → analysis | icd —
and no import circle in any package. Both are shown to fail on a copy of the tree into which an
offending import is injected."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")
CONFIG = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
PACKAGES = CONFIG["root_packages"]


def _lint(tree: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT), str(tree / "pyproject.toml"), "--no-cache"],
                          cwd=tree, capture_output=True, text=True, timeout=120)


def _copy_of_the_tree(tmp_path: Path) -> Path:
    tree = tmp_path / "tree"
    for name in PACKAGES:
        shutil.copytree(ROOT / name, tree / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tree / "pyproject.toml")
    return tree


def test_the_contracts_are_kept_with_no_import_ignored():
    out = _lint(ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    contracts = CONFIG["contracts"]
    assert not any("ignore_imports" in c for c in contracts)
    assert [c["type"] for c in contracts] == ["layers", "acyclic_siblings"]
    assert contracts[0]["layers"] == ["bench", "protocols", "drivers | sim_hw", "analysis | icd"]
    assert f"Contracts: {len(contracts)} kept, 0 broken." in out.stdout


@pytest.mark.parametrize(("module", "upward"), [
    ("analysis/band.py", "protocols.definition"),   # the leaf reaching up
    ("sim_hw/model/params.py", "protocols.definition"),
    ("protocols/states.py", "bench.report"),
    ("drivers/clock.py", "sim_hw.pacing"),          # siblings on one floor
])
def test_an_upward_import_breaks_the_layers(tmp_path, module, upward):
    tree = _copy_of_the_tree(tmp_path)
    with (tree / module).open("a") as f:
        f.write(f"\nimport {upward}  # injected by the test\n")
    out = _lint(tree)
    importer = module.removesuffix(".py").replace("/", ".")
    assert out.returncode != 0 and "the house" in out.stdout and "BROKEN" in out.stdout
    assert f"{importer} -> {upward}" in out.stdout, out.stdout


def test_an_import_circle_breaks_the_contract(tmp_path):
    tree = _copy_of_the_tree(tmp_path)
    with (tree / "analysis/band.py").open("a") as f:
        f.write("\nfrom typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                "    import analysis.lever  # injected by the test\n")
    with (tree / "analysis/lever.py").open("a") as f:
        f.write("\nimport analysis.band  # injected by the test\n")
    out = _lint(tree)
    assert out.returncode != 0 and "No cycles are allowed in analysis" in out.stdout, out.stdout


def _private_names_imported_across_modules() -> list[str]:
    found = []
    for name in PACKAGES:
        for path in (ROOT / name).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.ImportFrom) and node.module:
                    found += [f"{path.relative_to(ROOT)}: {node.module}.{a.name}"
                              for a in node.names
                              if a.name.startswith("_") and not a.name.startswith("__")]
    return found


def test_no_private_name_is_imported_from_another_module():
    assert _private_names_imported_across_modules() == []
