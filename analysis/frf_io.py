"""One reader for every kind of FRF file the bench writes."""

from __future__ import annotations

from pathlib import Path

from analysis.frf import FRF
from analysis.frf_base import frf_document
from analysis.interleaved import InterleavedFRF
from analysis.mimo import MimoFRF
from analysis.miso import MisoFRF
from analysis.periodic import PeriodicFRF
from analysis.prediction import PredictedFRF

__all__ = ["AnyFRF", "ESTIMATORS", "load_frf"]

AnyFRF = FRF | PeriodicFRF | MimoFRF | InterleavedFRF | MisoFRF | PredictedFRF

#: the ``"estimator"`` of a file, and the class that reads it
ESTIMATORS: dict[str, type[FRF] | type[PeriodicFRF] | type[MimoFRF] | type[MisoFRF]
                 | type[PredictedFRF]] = {
    "welch": FRF, "periodic": PeriodicFRF, "mimo-periodic": MimoFRF,
    "mimo-interleaved": InterleavedFRF, "mimo-welch": MisoFRF, "prediction": PredictedFRF}


def load_frf(source: str | bytes | Path) -> AnyFRF:
    """The estimate in an FRF JSON document (text) or file (a :class:`~pathlib.Path`), of
    whichever kind wrote it; ``ValueError`` names the file and the key that is wrong."""
    where = f"{source}: " if isinstance(source, Path) else ""
    try:
        doc = frf_document(source.read_bytes() if isinstance(source, Path) else source)
        estimator = doc.get("estimator", "welch")
        if estimator not in ESTIMATORS:
            raise ValueError(f"FRF JSON: unknown estimator {estimator!r} "
                             f"({', '.join(map(repr, ESTIMATORS))})")
        return ESTIMATORS[estimator].from_dict(doc)
    except ValueError as exc:
        raise ValueError(f"{where}{exc}") from exc
