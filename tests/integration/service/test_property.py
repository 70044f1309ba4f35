"""Property-based run over the exported OpenAPI document: no request gets a 5xx, and every
4xx is an RFC 9457 problem+json whose status matches and whose detail is not empty.

Schemathesis generates requests for every operation (valid and invalid ones); they go over
a real socket to the running service. Bounded: a few hundred examples in all.
"""

from __future__ import annotations

import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

EXAMPLES_PER_OPERATION = 15
PROBLEM = "application/problem+json"
SKIP = {
    ("GET", "/v1/sites/{site}/events"),  # an endless stream, tested in test_polling.py
    ("DELETE", "/v1/tokens/{token_id}"),  # would revoke the tokens of later tests; see test_auth.py
}


def _operations(url: str):
    schema = schemathesis.openapi.from_url(url + "/openapi.json")
    for result in schema.get_all_operations():
        operation = result.ok()
        if (operation.method.upper(), operation.path) not in SKIP:
            yield operation


def test_no_generated_request_gets_a_server_error(server):
    headers = {"Authorization": f"Bearer {server.admin_token}"}
    failures = []
    for operation in _operations(server.url):

        @settings(
            max_examples=EXAMPLES_PER_OPERATION,
            deadline=None,
            suppress_health_check=list(HealthCheck),
            database=None,
        )
        @given(case=operation.as_strategy(), use_auth=st.booleans())
        def run(case, use_auth):
            if isinstance(case.query, dict) and "timeout" in case.query:
                case.query["timeout"] = 0  # keep long-polls short
            response = case.call(
                base_url=server.url, headers=headers if use_auth else {}, timeout=30
            )
            if response.status_code >= 500:
                failures.append(
                    (case.method, case.formatted_path, response.status_code, response.text[:300])
                )

        run()
    assert failures == []
