"""Unique names for resources on a service that a whole test session shares."""

import uuid


def unique(prefix: str) -> str:
    """A name no other test uses, e.g. ``s-curve-1a2b3c4d``."""
    return f"{prefix}-{uuid.uuid4().hex[:8]}"
