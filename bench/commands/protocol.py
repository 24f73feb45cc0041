"""``bench protocol``: the operator checklists of the tests."""

from __future__ import annotations

import typer

from bench.commands.console import console

__all__ = ["protocol_app"]


protocol_app = typer.Typer(help="Operator test protocols.", no_args_is_help=True)


@protocol_app.command("show")
def protocol_show(test: str) -> None:
    """Print the operator checklist of a test."""
    from protocols.checklist import checklist_markdown

    try:
        console.print(checklist_markdown(test), markup=False, highlight=False)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="TEST") from exc


@protocol_app.command("render")
def protocol_render(out: str = typer.Option("checklists", "--out")) -> None:
    """Write printable checklists (Markdown and HTML) of the four tests."""
    from protocols.checklist import render_all

    for path in render_all(out):
        console.print(str(path))
