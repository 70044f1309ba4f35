"""Alembic migrations of the design service schema."""
