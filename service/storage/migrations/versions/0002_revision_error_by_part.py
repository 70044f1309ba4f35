"""Revisions: the error's 95th percentile and its mean per part (over the worked parts).

mean_error_m now averages over the design's worked parts (swale and front face) instead of
every known cell of the site (service/pipeline/progress.py); rows written before keep their value.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("revisions", sa.Column("p95_abs_error_m", sa.Float(), nullable=True))
    op.add_column("revisions", sa.Column("mean_error_by_part_m", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("revisions") as batch:
        batch.drop_column("mean_error_by_part_m")
        batch.drop_column("p95_abs_error_m")
