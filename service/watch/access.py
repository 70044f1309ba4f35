"""An open stream's token, checked again while the stream stays open: a revoked token ends it.

A REST request meets a revoked token within token_cache_s (service.auth.TokenVerifier), but an
SSE stream or a long-poll was authorised once, at its start, and would outlive the revocation.
``StreamAccess`` checks the token again every ``interval_s`` (half the token cache time, at
least MIN_RECHECK_S) and trusts a cached lookup only as old as that interval, so a stream ends
at most two intervals after the revocation: within token_cache_s, or within 2 * MIN_RECHECK_S
when the cache time is shorter. The checks of the streams of one token share their database
reads (service.http.context.principal_of). While the database is out of reach the check
is put off to the next interval: the stream goes on from memory, as it would without the
check, rather than being cut, and the token is checked once the database answers.
"""

from __future__ import annotations

import time

from embank.service.http.context import Context, principal_of
from embank.service.storage.outage import database_unavailable

MIN_RECHECK_S = 0.5


class StreamAccess:
    """The read access of one open stream to one site, by the request's Authorization header."""

    def __init__(self, ctx: Context, authorization: str | None, site: str):
        self._ctx = ctx
        self._authorization = authorization
        self._site = site
        self.interval_s = max(ctx.settings.token_cache_s / 2, MIN_RECHECK_S)
        self._next_check = time.monotonic() + self.interval_s

    def due_in_s(self) -> float:
        """Seconds until the next check (0: due now): a stream's waits end then."""
        return max(0.0, self._next_check - time.monotonic())

    async def check(self) -> None:
        """Raise Unauthorized (revoked, unknown) or Forbidden once the token may no longer
        read the site; returns at once while no check is due."""
        now = time.monotonic()
        if now < self._next_check:
            return
        self._next_check = now + self.interval_s
        try:
            who = await principal_of(self._ctx, self._authorization, max_age_s=self.interval_s)
        except Exception as exc:
            if database_unavailable(exc):
                return  # checked again at the next interval (module docstring)
            raise
        who.require("read", self._site)
