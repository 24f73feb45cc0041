"""Predictions filed in the catalog: each one a row whose id the database gives, with the runs
it started from, who asked, and the path of its document.

Documents written before (``<data>/predictions/<id>.prediction.json``) are not moved here: the
service files them as rows when it starts (``PredictionStore``), with the ids they had.

Revision ID: 0003
Revises: 0002
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "predictions",
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("created", sa.DateTime(timezone=True), nullable=False),
        sa.Column("subject_id", sa.Integer, sa.ForeignKey("subjects.id"), nullable=False),
        sa.Column("bdft_run", sa.Integer, sa.ForeignKey("runs.id"), nullable=False),
        sa.Column("fdft_run", sa.Integer, sa.ForeignKey("runs.id"), nullable=False),
        sa.Column("compare_run", sa.Integer, sa.ForeignKey("runs.id"), nullable=True),
        sa.Column("token_id", sa.String(16), nullable=False),
        sa.Column("path", sa.Text, nullable=False))
    op.create_index("ix_predictions_subject_id", "predictions", ["subject_id"])


def downgrade() -> None:
    op.drop_index("ix_predictions_subject_id", "predictions")
    op.drop_table("predictions")
