"""The roles of an API token, defined once: the wire models, the service's permissions
(service/auth.py) and the command line's choices read them from here.

Plain Python (no pydantic), so the command line names the roles without loading the wire.
"""

from __future__ import annotations

from typing import Literal, get_args

Role = Literal["admin", "designer", "excavator", "viewer"]
ROLES: tuple[Role, ...] = get_args(Role)  # most to least privileged
