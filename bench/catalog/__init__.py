"""The catalog: subjects, their consents, runs with their context, validity and revisions,
vibration exposures, the audit trail — in SQLAlchemy, on SQLite or PostgreSQL, its schema
versioned by Alembic (:mod:`bench.catalog.migrations`)."""

from bench.catalog.schema import (RUN_ROW_TRANSITIONS, AuditRow, ConsentRow, ExposureRow,
                                  PredictionRow, RunRevisionRow, RunRow, RunRowState,
                                  SubjectRow)
from bench.catalog.store import Catalog, CatalogError

__all__ = ["RUN_ROW_TRANSITIONS", "AuditRow", "Catalog", "CatalogError", "ConsentRow",
           "ExposureRow", "PredictionRow", "RunRevisionRow", "RunRow", "RunRowState", "SubjectRow"]
