"""Revisions store the spec they were computed with (jobs say why they run since 0003).

A PATCH of a design's spec queues a job with cause "spec"; the revision it makes has cause
"spec". Rows written before keep a NULL spec (GET .../revisions/{n}/spec answers 404 for
them) and their jobs the cause "survey".

Revision ID: 0005
Revises: 0003
Create Date: 2026-12-16
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("revisions", sa.Column("spec", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("revisions") as batch:
        batch.drop_column("spec")
