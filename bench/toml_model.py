"""Read a TOML file into a pydantic model, every error naming the file, the key and the
value."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from analysis.validation import describe_invalid

__all__ = ["load_model"]

M = TypeVar("M", bound=BaseModel)


def load_model(path: str | Path, model: type[M], error: type[Exception]) -> M:
    """``model`` validated from the TOML file at ``path``; ``error`` (one line per problem,
    ``<file>: <key>: <why>``) when the file is missing, not TOML, or not valid."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{p}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{p}: not valid TOML: {exc}") from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise error(describe_invalid(exc, str(p))) from None
