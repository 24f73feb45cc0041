"""The one console every ``bench`` command prints on."""

from __future__ import annotations

from rich.console import Console

__all__ = ["console"]

#: wide enough for the catalog's tables; narrower terminals wrap
console = Console(width=160)
