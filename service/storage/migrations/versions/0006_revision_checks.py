"""Revisions store their design-check report (design/checks.py), made with the revision.

GET .../revisions/{n}/checks serves the stored report; rows written before keep a NULL
report, which the route computes once from the stored revision and keeps.

Revision ID: 0006
Revises: 0004
Create Date: 2026-12-16
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("revisions", sa.Column("checks", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("revisions") as batch:
        batch.drop_column("checks")
