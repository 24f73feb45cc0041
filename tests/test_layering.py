"""The layering is an import-linter contract (``[tool.importlinter]`` in ``pyproject.toml``)
that the suite runs: the analysis leaf, ``icd/`` between ``drivers/`` and ``sim_hw/`` (which
never import each other), drivers below the protocol layer, protocols below the service."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(config: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT), str(config), "--no-cache"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def _lint_forbidding(tmp_path: Path, source: str, forbidden: str) -> subprocess.CompletedProcess:
    """lint-imports with one contract only: ``source`` must not import ``forbidden``."""
    cfg = tmp_path / "one-contract.toml"
    cfg.write_text(f'[tool.importlinter]\nroot_packages = ["{source}", "{forbidden}"]\n'
                   '[[tool.importlinter.contracts]]\nname = "x"\ntype = "forbidden"\n'
                   f'source_modules = ["{source}"]\nforbidden_modules = ["{forbidden}"]\n')
    return _lint(cfg)


def test_every_contract_is_kept():
    out = _lint(ROOT / "pyproject.toml")
    assert out.returncode == 0, out.stdout + out.stderr
    n = len(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
            ["contracts"])
    assert n >= 6 and f"Contracts: {n} kept, 0 broken." in out.stdout


def test_the_simulated_rig_reads_only_the_registry_of_the_protocol_layer(tmp_path):
    """Without its one allowed import, the simulated rig's contract breaks: it is checked."""
    doc = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    contract = next(c for c in doc["contracts"] if c.get("source_modules") == ["sim_hw"])
    assert contract["ignore_imports"] == ["sim_hw.model.linear -> protocols.definition"]
    out = _lint_forbidding(tmp_path, "sim_hw", "protocols")
    assert out.returncode != 0 and "sim_hw.model.linear -> protocols.definition" in out.stdout


def test_a_broken_contract_fails(tmp_path):
    """The check can fail: drivers do import icd, so forbidding it must break."""
    out = _lint_forbidding(tmp_path, "drivers", "icd")
    assert out.returncode != 0 and "BROKEN" in out.stdout
