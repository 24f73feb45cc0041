"""The protocol-layer commands: checklists, a short run, recovery."""

from __future__ import annotations

import json
import re

import typer
from mcap.reader import make_reader
from typer.testing import CliRunner

from bench.cli import app
from protocols.campaign import campaign_excitation
from protocols.definition import load_definition


def test_help_texts_say_percent_once():
    commands = typer.main.get_command(app).commands
    for command in ("run", "campaign"):
        r = CliRunner().invoke(app, [command, "--help"])
        assert r.exit_code == 0 and "%%" not in r.output and "95 %" in r.output
        helps = {p.name: p.help for p in commands[command].params}
        assert "95 % gain bound" in helps["precision_db"]
        assert "95 % phase bound" in helps["precision_deg"]


def test_a_test_that_cannot_run_at_equal_peak_is_refused_and_a_campaign_runs_it_at_rms():
    r = CliRunner().invoke(app, ["run", "cd", "--signal", "multisine", "--match", "peak"])
    assert r.exit_code == 2 and "leaves its ±8° envelope" in " ".join(r.output.split())
    cd, fdft = load_definition("cd"), load_definition("fdft")
    d, note = campaign_excitation(cd, signal="multisine", match="peak")
    assert d.excitation.match == "rms" and d.excitation.signal == "multisine"
    assert note.startswith("cd: multisine at the random test's rms, not its peak")
    d, note = campaign_excitation(fdft, signal="multisine", match="peak")
    assert d.excitation.match == "peak" and note == ""


def test_protocol_show_and_render(tmp_path):
    r = CliRunner().invoke(app, ["protocol", "show", "b2fol"])
    assert r.exit_code == 0
    assert "Lock pin engaged" in r.output and "Lever lock pin engaged: yes" in r.output
    assert CliRunner().invoke(app, ["protocol", "show", "nope"]).exit_code != 0
    r = CliRunner().invoke(app, ["protocol", "render", "--out", str(tmp_path)])
    assert r.exit_code == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"{t}.{ext}" for t in ("cd", "fdft", "b2fol", "bdft", "fdbt") for ext in ("md", "html"))
    assert "&#9744;" in (tmp_path / "cd.html").read_text()
    combined = (tmp_path / "fdbt.md").read_text()
    assert "Excitation (shaker): periodic multisine" in combined
    assert "Excitation (platform): periodic multisine" in combined
    # a checklist printed before the task is chosen lists every task's instruction, and never
    # shows the definition's placeholder
    for test in ("cd", "fdft", "b2fol", "bdft", "fdbt"):
        text = (tmp_path / f"{test}.md").read_text() + (tmp_path / f"{test}.html").read_text()
        assert "{instruction}" not in text, test
        assert ("resist its motion" in text) == (test != "cd"), test
    assert "alternate lines of the set" in combined
    assert "FRF h_bdft: seat_accel → theta_cd" in combined


def test_run_then_recover_a_truncated_copy(tmp_path):
    r = CliRunner().invoke(app, ["run", "b2fol", "--averages", "3", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    frf_file = next(tmp_path.glob("*-b2fol.frf.json"))
    doc = json.loads(frf_file.read_text())
    assert doc["run"]["outcome"] == "done" and doc["output"]["name"] == "grip_torque"
    mcap = next(tmp_path.glob("*-b2fol.mcap"))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    r = CliRunner().invoke(app, ["recover", str(cut)])
    assert r.exit_code == 0, r.output
    saved = int(re.search(r"recovered (\d+) messages", r.output).group(1))
    recovered = _messages(tmp_path / "cut.recovered.mcap")
    original = _messages(mcap)
    # what the standard reader finds is what was said, a good share of the original, and
    # exactly its first messages: samples kept, none invented
    assert saved == len(recovered) and len(original) // 4 < saved < len(original)
    assert recovered == original[:saved]
    assert {"/raw/block", "/state"} <= {topic for topic, _ in recovered}
    assert CliRunner().invoke(app, ["run", "xyz"]).exit_code != 0


def _messages(path):
    with open(path, "rb") as f:
        return [(channel.topic, message.data)
                for _, channel, message in make_reader(f).iter_messages(log_time_order=False)]


def test_demo_gives_the_campaign_a_value_for_every_option(monkeypatch, tmp_path):
    """`bench demo` calls the campaign command as a function: an option it leaves out would
    arrive as typer's OptionInfo, not its default (it did, once: --sim-lever)."""
    import inspect

    import bench.commands.runs as cli

    seen = {}

    def stop(*args):
        seen["args"] = args
        raise typer.Exit(0)

    monkeypatch.setattr(cli, "_prestart_rig", lambda *a: None)
    monkeypatch.setattr(cli, "_session", stop)
    r = CliRunner().invoke(app, ["demo", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    assert seen["args"] and not any(isinstance(a, typer.models.OptionInfo)
                                    for a in seen["args"])
    campaign_params = set(inspect.signature(cli.campaign).parameters)
    source = inspect.getsource(cli.demo)
    assert all(f"{name}=" in source for name in campaign_params), campaign_params
