"""deploy/: the example configurations load through the service's own models, and the units
point at real commands."""

from __future__ import annotations

import configparser
import shlex
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from bench.cli import app
from bench.service.config import load_service_config
from drivers.config import load_rig_config

DEPLOY = Path(__file__).parents[2] / "deploy"


def test_example_configurations_load():
    assert load_rig_config(DEPLOY / "rig.example.toml").can == "socketcan://can0"
    svc = load_service_config(DEPLOY / "service.example.toml")
    assert svc.host == "127.0.0.1" and svc.port == 8000


def _exec_start(unit: Path) -> list[str]:
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.read(unit)
    return shlex.split(parser["Service"]["ExecStart"])


def test_units_run_real_bench_commands():
    runner = CliRunner()
    for unit in ("bdft-bench.service", "bdft-sim-rig.service"):
        argv = _exec_start(DEPLOY / unit)
        assert argv[0].endswith("/bench")
        # the sub-command and every option exist: --help with the same options parses
        result = runner.invoke(app, [argv[1], "--help"])
        assert result.exit_code == 0, result.output
        options = [a for a in argv[2:] if a.startswith("--")]
        for opt in options:
            assert opt in result.output, f"{unit}: {opt} is not an option of bench {argv[1]}"
    for unit, command in (("bdft-dask-scheduler.service", "scheduler"),
                          ("bdft-dask-worker.service", "worker")):
        argv = _exec_start(DEPLOY / unit)
        assert argv[0].endswith("/dask") and argv[1] == command
        # every option exists in the installed distributed's own command line
        cli = subprocess.run([sys.executable, "-m", f"distributed.cli.dask_{command}",
                              "--help"], capture_output=True, text=True, timeout=60)
        for opt in (a for a in argv[2:] if a.startswith("--")):
            assert opt in cli.stdout, f"{unit}: {opt} is not an option of dask {command}"
        assert any(a.startswith("tls://") for a in argv) or "tls" in argv  # never plain tcp
    can_unit = _exec_start(DEPLOY / "bdft-can0.service")
    script = DEPLOY / Path(can_unit[0]).name
    assert script.exists() and "bitrate 1000000" in script.read_text()
