"""Every ``bench`` command's help, rendered as a user sees it, keeps the bracketed words its
source holds (a TOML table such as ``[lever]``, a ``[default: …]``): no markup eats them."""

from __future__ import annotations

import re

import typer
from typer.testing import CliRunner

from bench.cli import app

_BRACKETED = re.compile(r"\[[^\[\]]+\]")


def _commands(group, path: tuple[str, ...] = ()):
    yield path, group
    for name, sub in getattr(group, "commands", {}).items():  # a group's commands
        yield from _commands(sub, (*path, name))


def _fold(text: str) -> str:
    return " ".join(text.split())


def test_every_help_text_keeps_its_bracketed_words():
    root = typer.main.get_command(app)
    checked = 0
    for path, command in _commands(root):
        texts = [command.help or ""] + [getattr(p, "help", None) or "" for p in command.params]
        wanted = {_fold(m) for t in texts for m in _BRACKETED.findall(t)}
        if not wanted:
            continue
        shown = _fold(CliRunner().invoke(app, [*path, "--help"]).output)
        for word in wanted:
            assert word in shown, (path, word)
            checked += 1
    assert checked >= 8  # [lever] twice, [rig.lever], the [default: …] of bench serve …
