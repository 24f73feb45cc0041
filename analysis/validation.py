"""How a value that fails validation is said, once for every file the bench reads (rig and
service configurations, lever, test definitions, studies, sweeps): where, which field, the
value itself and why — ``rig.toml: limits.drive_v: -1 is not allowed: Input should be
greater than 0``."""

from __future__ import annotations

from pydantic import ValidationError

__all__ = ["describe_invalid"]

_VALUE_CHARS = 60  # a longer value is cut, with an ellipsis


def _value(err: dict) -> str | None:
    """The offending value as the file holds it, or None where there is none (a missing
    field: its "input" is the table around it)."""
    if err.get("type") == "missing" or "input" not in err:
        return None
    text = repr(err["input"])
    return text if len(text) <= _VALUE_CHARS else text[:_VALUE_CHARS - 1] + "…"


def describe_invalid(exc: ValidationError, source: str | None = None, *,
                     sep: str = "\n") -> str:
    """Each of ``exc``'s errors on a line (joined by ``sep``): ``<source>: <field>: <value>
    is not allowed: <why>`` (no source part without ``source``, no value part for a field
    that is missing)."""
    lines = []
    for err in exc.errors(include_url=False):
        key = ".".join(map(str, err["loc"])) or "(top level)"
        why = err["msg"].removeprefix("Value error, ")
        value = _value(err)
        said = f"{key}: {value} is not allowed: {why}" if value is not None else f"{key}: {why}"
        lines.append(f"{source}: {said}" if source else said)
    return sep.join(lines)
