"""Strict JSON (RFC 8259) for every document the bench writes: files, responses, live events.

Python's :mod:`json` writes ``NaN`` and ``Infinity`` by default, which no browser's
``JSON.parse`` and no strict parser accepts. Here a value that is not finite becomes ``null``;
each schema says which of its fields may be null (an unbounded confidence bound, say), and
readers turn ``null`` in a numeric array back into ``nan`` (``np.asarray(..., dtype=float)``
does). Numpy scalars and arrays are written as numbers and lists.
"""

from __future__ import annotations

import json
import math
from typing import Any, Callable

import numpy as np

__all__ = ["dumps", "finite_or_none", "loads", "strict"]


def finite_or_none(x: float) -> float | None:
    """``x`` when finite, else ``None``."""
    return x if math.isfinite(x) else None


def strict(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by ``None`` and numpy values made plain."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    if isinstance(obj, (np.ndarray, np.generic)):
        return strict(obj.tolist())
    return obj


def dumps(obj: Any, *, default: Callable[[Any], Any] | None = None, **kwargs: Any) -> str:
    """``obj`` as strict JSON text (non-finite numbers as ``null``); ``default`` as in
    :func:`json.dumps`, for what is neither a JSON type nor numpy (it must not return a
    non-finite number: that is refused)."""
    return json.dumps(strict(obj), default=default, allow_nan=False, **kwargs)


def _refuse_constant(name: str) -> float:
    raise ValueError(f"not strict JSON: {name} is not a JSON value")


def loads(text: str | bytes) -> Any:
    """Parse strict JSON: ``NaN``, ``Infinity`` and ``-Infinity`` raise ``ValueError``."""
    return json.loads(text, parse_constant=_refuse_constant)
