"""The layering, walked through every import statement: ``drivers/`` and ``sim_hw/`` meet only
in ``icd/``, and ``icd/`` depends on neither."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FORBIDDEN = {"sim_hw": {"drivers", "protocols", "bench.service", "bench.cli"},
             "drivers": {"sim_hw", "protocols", "bench"},
             "icd": {"drivers", "sim_hw", "protocols", "bench"}}


def imported_modules(package: str) -> list[tuple[str, int, str]]:
    """(file, line, module) of every import in a package, relative imports resolved."""
    found = []
    for path in sorted((ROOT / package).rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(parts[: len(parts) - node.level] + ([base] if base else []))
                names = [base]
            else:
                continue
            found += [(str(path.relative_to(ROOT)), node.lineno, n) for n in names]
    return found


def _hits(module: str, banned: set[str]) -> bool:
    return any(module == b or module.startswith(b + ".") for b in banned)


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_respect_the_layering(package):
    bad = [f"{f}:{line} imports {m}" for f, line, m in imported_modules(package)
           if _hits(m, FORBIDDEN[package])]
    assert not bad, "\n".join(bad)


def test_the_walker_sees_imports():
    """The check above can fail: the walker finds ``icd`` imported from both sides."""
    assert any(m == "icd" or m.startswith("icd.") for _, _, m in imported_modules("drivers"))
    assert any(m == "icd" or m.startswith("icd.") for _, _, m in imported_modules("sim_hw"))
