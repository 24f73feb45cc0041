"""The layering is an import-linter contract (``[tool.importlinter]`` in ``pyproject.toml``)
that the suite runs: the analysis leaf, ``icd/`` between ``drivers/`` and ``sim_hw/`` (which
never import each other), drivers below the protocol layer, protocols below the service."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(config: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT), "--config", str(config), "--no-cache"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_every_contract_is_kept():
    out = _lint(ROOT / "pyproject.toml")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Contracts: 5 kept, 0 broken." in out.stdout


def test_a_broken_contract_fails(tmp_path):
    """The check can fail: drivers do import icd, so forbidding it must break."""
    cfg = tmp_path / "broken.toml"
    cfg.write_text('[tool.importlinter]\nroot_packages = ["drivers", "icd"]\n'
                   '[[tool.importlinter.contracts]]\nname = "x"\ntype = "forbidden"\n'
                   'source_modules = ["drivers"]\nforbidden_modules = ["icd"]\n')
    out = _lint(cfg)
    assert out.returncode != 0 and "BROKEN" in out.stdout
