"""``bench token``: the API's tokens (created, listed, revoked)."""

from __future__ import annotations

import typer
from rich.table import Table

from bench.commands.console import console

__all__ = ["token_app"]


token_app = typer.Typer(help="API tokens.", no_args_is_help=True)


_TOKENS = typer.Option("tokens.json", "--tokens", help="tokens file")


@token_app.command("add")
def token_add(role: str = typer.Option(..., "--role", help="display (the pilot's page "
                                       "only), viewer, operator or admin"),
              label: str = typer.Option("", "--label", help="who holds it, e.g. a name"),
              tokens: str = _TOKENS) -> None:
    """Create a token; it is printed once (alone on the last line) and stored hashed."""
    from bench.service.auth import TokenStore

    store = TokenStore(tokens)
    try:
        token = store.add(role, label)  # type: ignore[arg-type]
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--role/--label") from exc
    token_id = store.id_of(token)
    print(f"new {role} token {token_id} (stored hashed in {tokens}; it cannot be shown again):")
    print(token)


@token_app.command("list")
def token_list(tokens: str = _TOKENS) -> None:
    """Every token: public id, role, label, created, last used."""
    import datetime as dt

    from bench.service.auth import TokenStore

    def when(t: float | None) -> str:
        return "-" if t is None else dt.datetime.fromtimestamp(t, dt.timezone.utc).strftime(
            "%Y-%m-%d %H:%M:%S UTC")

    table = Table(title=f"tokens in {tokens}")
    for col in ("id", "role", "label", "created", "last used"):
        table.add_column(col)
    for t in TokenStore(tokens).list():
        table.add_row(t["id"], str(t["role"]), t["label"], when(t["created"]),
                      when(t["last_used"]))
    console.print(table)


@token_app.command("revoke")
def token_revoke(token_id: str = typer.Argument(..., help="public id from `bench token list`"),
                 tokens: str = _TOKENS) -> None:
    """End a token at once: its next request gets 401."""
    from bench.service.auth import TokenStore

    if not TokenStore(tokens).revoke(token_id):
        console.print(f"[red]no token {token_id} in {tokens}[/red]")
        raise typer.Exit(1)
    console.print(f"revoked {token_id}")
