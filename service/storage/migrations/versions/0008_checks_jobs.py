"""A revision's design checks follow it as a job of their own (cause "checks"), which names
the revision it checks by its number; revision jobs leave it NULL.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-25
"""

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("jobs", sa.Column("number", sa.Integer(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("number")
