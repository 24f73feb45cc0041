"""The ``bench`` command: the command groups of :mod:`bench.commands`, assembled."""

from __future__ import annotations

import typer

from bench.commands.catalog import catalog_app
from bench.commands.console import console
from bench.commands.files import export, recover_cmd
from bench.commands.predict import predict_cmd
from bench.commands.protocol import protocol_app
from bench.commands.rig import rig_app, sim_rig
from bench.commands.runs import campaign, demo, run_test
from bench.commands.serve import serve
from bench.commands.study import study_app
from bench.commands.sweep import sweep_app
from bench.commands.token import token_app
from protocols.version import SOFTWARE_VERSION

__all__ = ["app"]

app = typer.Typer(
    help="bdft-bench: acquisition service of the collective-lever BDFT test bench.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode=None,  # help texts name TOML tables, [lever]: not rich's markup
)


@app.callback()
def _main() -> None:
    """bdft-bench command line."""


@app.command()
def version() -> None:
    """Print the software version."""
    console.print(SOFTWARE_VERSION)


for name, command in (("sim-rig", sim_rig), ("run", run_test), ("campaign", campaign),
                      ("demo", demo), ("serve", serve), ("predict", predict_cmd),
                      ("recover", recover_cmd), ("export", export)):
    app.command(name)(command)
for name, group in (("rig", rig_app), ("protocol", protocol_app), ("study", study_app),
                    ("catalog", catalog_app), ("sweep", sweep_app), ("token", token_app)):
    app.add_typer(group, name=name)


if __name__ == "__main__":
    app()
