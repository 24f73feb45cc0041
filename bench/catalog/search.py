"""Which runs a search selects: one filter for the command line (``bench catalog search``)
and the API (``GET /runs``), and the tables it exports (CSV, Parquet)."""

from __future__ import annotations

import csv
import datetime as dt
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field
from sqlalchemy import Select

from analysis.pilot_model import PilotTask
from bench.catalog.schema import STORABLE_TEXT, RunRow, SubjectRow
from protocols.definition import ALL_TESTS

__all__ = ["EXPORT_COLUMNS", "IsoDate", "RunFilter", "export_csv", "export_parquet", "table_rows"]

TestName = Literal[ALL_TESTS]  # type: ignore[valid-type]


def _iso_day(value: object) -> object:
    if isinstance(value, dt.date):
        return value
    if not isinstance(value, str) or len(value) != 10:
        raise ValueError("a day as YYYY-MM-DD")
    return value


#: A day written ``YYYY-MM-DD`` (no timestamps, no other spellings).
IsoDate = Annotated[dt.date, BeforeValidator(_iso_day)]


class RunFilter(BaseModel):
    """Every field given narrows the search; none given selects every run."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    study: str | None = Field(None, max_length=80, pattern=STORABLE_TEXT,
                              description="filed under this study")
    subject: str | None = Field(None, max_length=32, pattern=STORABLE_TEXT,
                                description="the subject's code")
    task: PilotTask | None = Field(None, description="position, relax or force")
    test: TestName | None = None  # type: ignore[valid-type]
    lever: str | None = Field(None, max_length=80, pattern=STORABLE_TEXT,
                              description="the lever's name")
    since: IsoDate | None = Field(None, description="created on or after this day (UTC)")
    valid: bool | None = Field(None, description="true: valid runs only; false: invalid only")

    def apply(self, q: Select) -> Select:
        """``q`` (a select of runs) narrowed by the filter."""
        if self.subject is not None:
            q = q.join(SubjectRow, SubjectRow.id == RunRow.subject_id).where(
                SubjectRow.code == self.subject)
        for column, value in ((RunRow.study, self.study), (RunRow.task, self.task),
                              (RunRow.test, self.test), (RunRow.lever_name, self.lever),
                              (RunRow.valid, self.valid)):
            if value is not None:
                q = q.where(column == (str(value) if isinstance(value, PilotTask) else value))
        if self.since is not None:
            q = q.where(RunRow.created >= dt.datetime.combine(self.since, dt.time(),
                                                              tzinfo=dt.timezone.utc))
        return q


#: The columns of a search's table and export, in order.
EXPORT_COLUMNS = ("id", "test", "subject", "study", "session", "task", "lever_name", "state",
                  "valid", "valid_reason", "software", "created", "finished", "recording",
                  "frf_path")


def table_rows(runs: list[RunRow], codes: dict[int, str]) -> list[dict[str, Any]]:
    """One flat record per run (:data:`EXPORT_COLUMNS`); ``codes`` maps subject ids to codes."""
    out = []
    for r in runs:
        d = r.to_dict()
        out.append({"id": r.id, "test": r.test, "subject": codes.get(r.subject_id, ""),
                    "study": r.study, "session": r.session, "task": r.task,
                    "lever_name": r.lever_name, "state": r.state, "valid": r.valid,
                    "valid_reason": r.valid_reason, "software": r.software,
                    "created": d["created"], "finished": d["finished"],
                    "recording": r.recording, "frf_path": r.frf_path})
    return out


def export_csv(rows: list[dict[str, Any]], path: Path) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=EXPORT_COLUMNS)
        w.writeheader()
        w.writerows(rows)


def export_parquet(rows: list[dict[str, Any]], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = {"id": pa.int64(), "session": pa.int64(), "valid": pa.bool_()}
    schema = pa.schema([(c, types.get(c, pa.string())) for c in EXPORT_COLUMNS])
    pq.write_table(pa.Table.from_pylist(rows, schema=schema), path)
