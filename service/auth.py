"""API tokens: random secrets stored as sha256 hashes, one role each, scoped to site names.

Roles and what they may do (docs/service.md):

==========  ===========================================================
admin       everything, create tokens
designer    create sites and designs, archive designs, upload surveys, read
excavator   upload surveys, read (sites, revisions, desired maps)
viewer      read only
==========  ===========================================================
"""

from __future__ import annotations

import hashlib
import re
import secrets
import threading
import time
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select

from embank.schemas.roles import ROLES, Role
from embank.schemas.service import SITE_SCOPE_PATTERN
from embank.service.errors import Forbidden, Unauthorized
from embank.service.storage import models
from embank.service.storage.db import Database

ALL_SITES = "*"
TOKEN_PREFIX = "emb_"

# action -> roles allowed to do it
PERMISSIONS: dict[str, frozenset[Role]] = {
    "read": frozenset(ROLES),
    "upload_survey": frozenset({"admin", "designer", "excavator"}),
    "create_site": frozenset({"admin", "designer"}),
    "write_design": frozenset({"admin", "designer"}),
    "admin": frozenset({"admin"}),
}


@dataclass(frozen=True)
class Principal:
    """Who is calling: the token's id, role and sites (``("*",)`` = all)."""

    token_id: int | None
    role: Role
    sites: tuple[str, ...]

    def may_see(self, site: str) -> bool:
        return ALL_SITES in self.sites or site in self.sites

    def may_manage(self, sites) -> bool:
        """Whether this (admin) principal may create, see or revoke a token scoped to sites:
        a global admin any token, a scoped admin only tokens within its own sites, never '*'."""
        if ALL_SITES in self.sites:
            return True
        return bool(sites) and ALL_SITES not in sites and set(sites) <= set(self.sites)

    def require_manage(self, sites) -> None:
        """Raise Forbidden unless the principal is an admin that may manage a token on sites."""
        self.require("admin")
        if not self.may_manage(sites):
            raise Forbidden(
                f"a token scoped to {list(self.sites)!r} manages only tokens within those sites, "
                f"not one scoped to {list(sites)!r}"
            )

    def require(self, action: str, site: str | None = None) -> None:
        """Raise Forbidden unless the role allows the action on the site."""
        if self.role not in PERMISSIONS[action]:
            raise Forbidden(f"role {self.role!r} may not {action.replace('_', ' ')}")
        if site is not None and not self.may_see(site):
            raise Forbidden(f"the token is not scoped to site {site!r}")


DEV_PRINCIPAL = Principal(token_id=None, role="admin", sites=(ALL_SITES,))


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def new_token_secret() -> str:
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def create_token(db: Database, *, role: Role, sites: list[str], label: str = "") -> tuple[int, str]:
    """Store a new token (its hash) and return (id, secret); the secret is not kept."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}, got {role!r}")
    if not sites or any(not re.fullmatch(SITE_SCOPE_PATTERN, s) for s in sites):
        raise ValueError(f"sites must be site names (letters, digits, _ . -) or '*', got {sites!r}")
    secret = new_token_secret()
    with db.write() as session:
        row = models.Token(
            token_sha256=hash_token(secret), role=role, sites=list(sites), label=label
        )
        session.add(row)
        session.flush()
        return row.id, secret


@dataclass(frozen=True)
class TokenRecord:
    """A stored token without its secret (the secret is never kept)."""

    id: int
    role: Role
    sites: tuple[str, ...]
    label: str
    revoked: bool
    created_at: datetime


def list_tokens(db: Database) -> list[TokenRecord]:
    """Every token, oldest first (revoked ones too)."""
    with db.read() as session:
        rows = session.execute(select(models.Token).order_by(models.Token.id)).scalars()
        return [
            TokenRecord(r.id, r.role, tuple(r.sites), r.label, bool(r.revoked), r.created_at)
            for r in rows
        ]


def revoke_token(db: Database, token_id: int, *, allowed=None) -> TokenRecord | None:
    """Mark token_id revoked; None when it does not exist. ``allowed(sites)`` may refuse it
    (raising) inside the same transaction, so the check and the change see one row."""
    with db.write() as session:
        row = session.get(models.Token, token_id)
        if row is None:
            return None
        if allowed is not None:
            allowed(tuple(row.sites))
        row.revoked = True
        return TokenRecord(row.id, row.role, tuple(row.sites), row.label, True, row.created_at)


def has_admin_token(db: Database) -> bool:
    with db.read() as session:
        stmt = select(models.Token.id).where(
            models.Token.role == "admin", models.Token.revoked.is_(False)
        )
        return session.execute(stmt.limit(1)).first() is not None


class TokenVerifier:
    """Bearer token -> Principal, with a short per-process cache of hash lookups."""

    def __init__(self, db: Database, *, insecure_dev: bool, cache_s: float):
        self._db = db
        self._insecure_dev = insecure_dev
        self._cache_s = cache_s
        self._cache: dict[str, tuple[float, Principal | None]] = {}
        self._lock = threading.Lock()

    def principal(self, authorization: str | None, *, max_age_s: float | None = None) -> Principal:
        """The principal of the header; max_age_s: trust a cached lookup only this young (an
        open stream re-checks its token with it, service.watch.access)."""
        if not authorization:
            if self._insecure_dev:
                return DEV_PRINCIPAL
            raise Unauthorized("no Authorization header; send 'Authorization: Bearer <token>'")
        scheme, _, secret = authorization.partition(" ")
        if scheme.lower() != "bearer" or not secret.strip():
            raise Unauthorized("the Authorization header must be 'Bearer <token>'")
        found = self._lookup(hash_token(secret.strip()), max_age_s)
        if found is None:
            raise Unauthorized("the token is unknown or revoked")
        return found

    def cached(
        self, authorization: str | None, *, max_age_s: float | None = None
    ) -> Principal | None:
        """The principal when it is answered without the database (cache hit or dev mode), else None."""
        if not authorization:
            return DEV_PRINCIPAL if self._insecure_dev else None
        scheme, _, secret = authorization.partition(" ")
        if scheme.lower() != "bearer" or not secret.strip():
            return None
        with self._lock:
            hit = self._cache.get(hash_token(secret.strip()))
        if hit is None or time.monotonic() - hit[0] >= self._age(max_age_s):
            return None
        return hit[1]  # None for a token found unknown or revoked: principal() raises

    def _age(self, max_age_s: float | None) -> float:
        return self._cache_s if max_age_s is None else max_age_s

    def _lookup(self, digest: str, max_age_s: float | None = None) -> Principal | None:
        now = time.monotonic()
        with self._lock:
            hit = self._cache.get(digest)
        if hit is not None and now - hit[0] < self._age(max_age_s):
            return hit[1]
        with self._db.read() as session:
            row = session.execute(
                select(models.Token).where(
                    models.Token.token_sha256 == digest, models.Token.revoked.is_(False)
                )
            ).scalar_one_or_none()
            found = None if row is None else Principal(row.id, row.role, tuple(row.sites))
        with self._lock:
            if len(self._cache) > 10_000:
                self._cache.clear()
            self._cache[digest] = (now, found)
        return found
