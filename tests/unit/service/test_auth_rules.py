"""Role and site rules of Principal, and token hashing."""

from __future__ import annotations

import hashlib

import pytest

from embank.service.auth import PERMISSIONS, Principal, hash_token, new_token_secret
from embank.service.errors import Forbidden

EXPECTED = {
    "admin": {"read", "upload_survey", "create_site", "write_design", "admin"},
    "designer": {"read", "upload_survey", "create_site", "write_design"},
    "excavator": {"read", "upload_survey"},
    "viewer": {"read"},
}


@pytest.mark.parametrize("role", sorted(EXPECTED))
def test_each_role_may_do_exactly_its_actions(role):
    who = Principal(1, role, ("*",))
    for action in PERMISSIONS:
        if action in EXPECTED[role]:
            who.require(action, "any-site")
        else:
            with pytest.raises(Forbidden, match=role):
                who.require(action, "any-site")


def test_site_scope_limits_every_role():
    who = Principal(1, "admin", ("north",))
    who.require("read", "north")
    with pytest.raises(Forbidden, match="'south'"):
        who.require("read", "south")
    assert Principal(1, "viewer", ("*",)).may_see("anything")


def test_tokens_are_random_and_hashed_with_sha256():
    a, b = new_token_secret(), new_token_secret()
    assert a != b and a.startswith("emb_") and len(a) > 40
    assert hash_token(a) == hashlib.sha256(a.encode()).hexdigest()


def test_the_roles_are_named_once_for_the_wire_the_permissions_and_the_command_line():
    from embank.cli import build_parser
    from embank.schemas.roles import ROLES
    from embank.schemas.service import TokenCreate

    assert ROLES == ("admin", "designer", "excavator", "viewer")
    assert TokenCreate.model_json_schema()["properties"]["role"]["enum"] == list(ROLES)
    assert PERMISSIONS["read"] == frozenset(ROLES)
    assert all(allowed <= frozenset(ROLES) for allowed in PERMISSIONS.values())
    parser = build_parser()
    args = parser.parse_args(["token", "create", "--role", "excavator", "--site", "*"])
    assert args.role == "excavator"
    with pytest.raises(SystemExit):
        parser.parse_args(["token", "create", "--role", "machine", "--site", "*"])
