"""Every run's context (study, session, task, lever, calibration, software, excitation), its
validity with revisions, subjects' consents, vibration exposures, and the searches' indexes.

Runs filed before keep every column; their study, session and task come from their
parameters where the run was started with them, their lever and software from their FRF file
where it is still readable.

Revision ID: 0002
Revises: 0001
"""

import json
from pathlib import Path

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

_RUN_COLUMNS = (
    sa.Column("study", sa.String(80), nullable=True),
    sa.Column("session", sa.Integer, nullable=True),
    sa.Column("task", sa.String(16), nullable=True),
    sa.Column("lever_name", sa.String(80), nullable=True),
    sa.Column("lever", sa.JSON, nullable=True),
    sa.Column("calibration", sa.JSON, nullable=True),
    sa.Column("software", sa.String(40), nullable=True),
    sa.Column("excitation", sa.JSON, nullable=True),
    sa.Column("valid", sa.Boolean, nullable=False, server_default=sa.true()),
    sa.Column("valid_reason", sa.Text, nullable=False, server_default=""),
)
_RUN_INDEXES = ("test", "subject_id", "created", "study", "task", "lever_name", "valid")


def _from_file(frf_path: str | None) -> dict:
    """The run document of a run's FRF file, or nothing if it cannot be read."""
    if not frf_path:
        return {}
    try:
        return json.loads(Path(frf_path).read_text()).get("run") or {}
    except (OSError, ValueError, AttributeError):
        return {}


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        for column in _RUN_COLUMNS:
            batch.add_column(column)
        for name in _RUN_INDEXES:
            batch.create_index(f"ix_runs_{name}", [name])
    runs = sa.table("runs", sa.column("id", sa.Integer), sa.column("params", sa.JSON),
                    sa.column("frf_path", sa.Text), sa.column("study", sa.String),
                    sa.column("session", sa.Integer), sa.column("task", sa.String),
                    sa.column("lever", sa.JSON), sa.column("lever_name", sa.String),
                    sa.column("software", sa.String))
    conn = op.get_bind()
    for run_id, params, frf_path in conn.execute(sa.select(runs.c.id, runs.c.params,
                                                           runs.c.frf_path)).all():
        params = params if isinstance(params, dict) else json.loads(params or "{}")
        doc = _from_file(frf_path)
        values = {"study": params.get("study"), "session": params.get("session"),
                  "task": params.get("task") or doc.get("task")}
        if isinstance(doc.get("lever"), dict):
            values |= {"lever": doc["lever"], "lever_name": doc["lever"].get("name")}
        if doc.get("software"):
            values["software"] = str(doc["software"])[:40]
        values = {k: v for k, v in values.items() if v is not None}
        if values:
            conn.execute(runs.update().where(runs.c.id == run_id).values(**values))
    op.create_table(
        "run_revisions",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("run_id", sa.Integer, sa.ForeignKey("runs.id"), nullable=False, index=True),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("token_id", sa.String(64), nullable=False),
        sa.Column("role", sa.String(16), nullable=False),
        sa.Column("valid_before", sa.Boolean, nullable=False),
        sa.Column("reason_before", sa.Text, nullable=False),
        sa.Column("valid_after", sa.Boolean, nullable=False),
        sa.Column("why", sa.Text, nullable=False))
    op.create_table(
        "consents",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("subject_id", sa.Integer, sa.ForeignKey("subjects.id"), nullable=False,
                  index=True),
        sa.Column("date", sa.Date, nullable=False),
        sa.Column("protocol_version", sa.String(80), nullable=False),
        sa.Column("recorded_by", sa.String(64), nullable=False),
        sa.Column("recorded_at", sa.DateTime(timezone=True), nullable=False))
    op.create_table(
        "exposures",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("run_id", sa.Integer, sa.ForeignKey("runs.id"), nullable=False, unique=True),
        sa.Column("subject_id", sa.Integer, sa.ForeignKey("subjects.id"), nullable=False),
        sa.Column("day", sa.Date, nullable=False),
        sa.Column("duration_s", sa.Float, nullable=False),
        sa.Column("wk_rms_m_s2", sa.Float, nullable=False),
        sa.Column("a8_m_s2", sa.Float, nullable=False),
        sa.Column("vdv_m_s175", sa.Float, nullable=False))
    op.create_index("ix_exposures_subject_day", "exposures", ["subject_id", "day"])


def downgrade() -> None:
    op.drop_index("ix_exposures_subject_day", "exposures")
    for table in ("exposures", "consents", "run_revisions"):
        op.drop_table(table)
    with op.batch_alter_table("runs") as batch:
        for name in _RUN_INDEXES:
            batch.drop_index(f"ix_runs_{name}")
        for column in _RUN_COLUMNS:
            batch.drop_column(column.name)
