"""Which requests the long-poll short way (service.watch.long_poll_path) answers itself."""

from __future__ import annotations

import pytest

from embank.service.watch.long_poll_path import LongPollQuery, long_poll_query

PATH = "/v1/sites/site-1.a_b/designs/7/revisions"


def test_a_long_poll_within_the_routes_bounds_is_read_with_the_default_limit():
    assert long_poll_query("GET", PATH, b"after=3&timeout=30") == LongPollQuery(
        site="site-1.a_b", design_id=7, after=3, limit=100, timeout_s=30.0
    )


def test_limit_and_a_fractional_timeout_are_read_in_any_order():
    assert long_poll_query("GET", PATH, b"timeout=0.25&limit=1000&after=0") == LongPollQuery(
        site="site-1.a_b", design_id=7, after=0, limit=1000, timeout_s=0.25
    )


def test_the_largest_revision_number_and_long_poll_are_accepted():
    query = long_poll_query("GET", PATH, b"after=2147483647&timeout=60")
    assert query is not None and query.after == 2**31 - 1 and query.timeout_s == 60.0


@pytest.mark.parametrize(
    ("method", "path", "query_string"),
    [
        ("POST", PATH, b"after=3&timeout=30"),
        ("GET", PATH, b"after=3"),  # no timeout: a plain list, through the app
        ("GET", PATH, b"after=3&timeout=0"),
        ("GET", PATH, b"after=3&timeout=60.5"),
        ("GET", PATH, b"after=3&timeout=1e1"),
        ("GET", PATH, b"after=2147483648&timeout=30"),
        ("GET", PATH, b"after=-1&timeout=30"),
        ("GET", PATH, b"after=3&timeout=30&limit=0"),
        ("GET", PATH, b"after=3&timeout=30&limit=1001"),
        ("GET", PATH, b"after=3&after=4&timeout=30"),
        ("GET", PATH, b"after=3&timeout=30&extra=1"),
        ("GET", PATH, b"after=%33&timeout=30"),  # decoded, '3', but kept to the app
        ("GET", PATH, b"after=3&timeout=30&"),
        ("GET", PATH, b"\xff=3&timeout=30"),
        ("GET", PATH + "/", b"after=3&timeout=30"),
        ("GET", "/v1/sites/-bad/designs/7/revisions", b"after=3&timeout=30"),
        ("GET", "/v1/sites/s/designs/0/revisions", b"after=3&timeout=30"),
        ("GET", "/v1/sites/s/designs/4611686018427387905/revisions", b"after=3&timeout=30"),
        ("GET", "/v1/sites/s/designs/7/revisions/latest", b"after=3&timeout=30"),
    ],
)
def test_anything_else_is_left_to_the_app(method, path, query_string):
    assert long_poll_query(method, path, query_string) is None
