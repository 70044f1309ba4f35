"""Shared test configuration; each area keeps its fixtures in its own conftest.py."""
