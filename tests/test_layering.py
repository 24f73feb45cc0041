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
    cfg = tmp_path / "strict.toml"
    cfg.write_text('[tool.importlinter]\nroot_packages = ["sim_hw", "protocols"]\n'
                   '[[tool.importlinter.contracts]]\nname = "x"\ntype = "forbidden"\n'
                   'source_modules = ["sim_hw"]\nforbidden_modules = ["protocols"]\n')
    out = _lint(cfg)
    assert out.returncode != 0 and "sim_hw.model.linear -> protocols.definition" in out.stdout


def test_a_broken_contract_fails(tmp_path):
    """The check can fail: drivers do import icd, so forbidding it must break."""
    cfg = tmp_path / "broken.toml"
    cfg.write_text('[tool.importlinter]\nroot_packages = ["drivers", "icd"]\n'
                   '[[tool.importlinter.contracts]]\nname = "x"\ntype = "forbidden"\n'
                   'source_modules = ["drivers"]\nforbidden_modules = ["icd"]\n')
    out = _lint(cfg)
    assert out.returncode != 0 and "BROKEN" in out.stdout
