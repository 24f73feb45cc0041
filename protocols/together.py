"""Which runs may be combined (a decomposition, a prediction, a campaign's FRFs paired):
those of one subject, one task, one lever (name and parameters) and one study session."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from analysis.lever import LeverParams

__all__ = ["TOGETHER_FIELDS", "Apart", "first_apart"]

#: What every run combined with others must share. A hands-off test has no task (None):
#: it is not compared on it.
TOGETHER_FIELDS = ("subject", "task", "lever", "study", "session")


class Apart(NamedTuple):
    """Two runs that do not belong together: their labels, the field, both values."""

    first: str
    other: str
    field: str
    first_value: Any
    other_value: Any

    def why(self) -> str:
        return f"{self.field} {self.first_value!r} against {self.other_value!r}"


def _value(field: str, value: Any) -> Any:
    # a lever filed before one of its fields existed has that field's default
    return LeverParams.model_validate(value) if field == "lever" and isinstance(value, dict) \
        else value


def first_apart(runs: Sequence[tuple[str, Mapping[str, Any]]]) -> Apart | None:
    """The first pair of ``runs`` — (label, facts with the keys of :data:`TOGETHER_FIELDS`)
    — that differs in a field, or None when they all belong together."""
    for field in TOGETHER_FIELDS:
        have = [(label, _value(field, facts.get(field))) for label, facts in runs
                if field != "task" or facts.get("task") is not None]
        for label, value in have[1:]:
            if value != have[0][1]:
                return Apart(have[0][0], label, field, have[0][1], value)
    return None
