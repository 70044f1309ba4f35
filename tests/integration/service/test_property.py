"""Property-based run over the exported OpenAPI document: no request gets a 5xx, and every
4xx is an RFC 9457 problem+json whose status matches and whose detail is not empty.

Schemathesis generates requests for every operation, about half of them ones the schema
allows and half ones it refuses, with and without a token; they go over a real socket to the
running service. Bounded: EXAMPLES_PER_OPERATION for each operation, a few hundred in all.
"""

from __future__ import annotations

import json
from collections import Counter

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemathesis import GenerationMode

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


def _cases(operation):
    """Requests the schema allows and requests it refuses, about half each."""
    return st.one_of(
        operation.as_strategy(GenerationMode.POSITIVE),
        operation.as_strategy(GenerationMode.NEGATIVE),
    )


def problem_faults(status: int, headers: dict[str, list[str]], content: bytes) -> list[str]:
    """What keeps a reply from being RFC 9457 problem+json of its own status (none: []);
    headers as schemathesis gives them, lower-case names to lists of values."""
    media = [value.split(";")[0].strip() for value in headers.get("content-type", [])]
    if media != [PROBLEM]:
        return [f"Content-Type {media}, not {PROBLEM}"]
    try:
        body = json.loads(content)
    except ValueError as exc:
        return [f"not JSON: {exc}"]
    if not isinstance(body, dict):
        return [f"not a JSON object: {type(body).__name__}"]
    faults = [f"no {member!r}" for member in ("type", "title", "status") if member not in body]
    if "status" in body and body["status"] != status:
        faults.append(f"status {body['status']!r} in a {status} reply")
    if not (isinstance(body.get("detail"), str) and body["detail"].strip()):
        faults.append(f"detail {body.get('detail')!r} is not a non-empty string")
    return faults


@pytest.mark.parametrize(
    ("headers", "content", "fault"),
    [
        ({"content-type": ["application/json"]}, b"{}", "Content-Type ['application/json']"),
        ({}, b"", "Content-Type []"),
        ({"content-type": [PROBLEM]}, b"not json", "not JSON"),
        ({"content-type": [PROBLEM]}, b"[]", "not a JSON object"),
        ({"content-type": [PROBLEM]}, b'{"status": 404, "title": "t", "detail": "d"}', "no 'type'"),
        ({"content-type": [PROBLEM]}, b'{"type": "t", "status": 404, "detail": "d"}', "no 'title'"),
        ({"content-type": [PROBLEM]}, b'{"type": "t", "title": "t", "detail": "d"}', "no 'status'"),
        (
            {"content-type": [PROBLEM]},
            b'{"type": "t", "title": "t", "status": 400, "detail": "d"}',
            "status 400 in a 404 reply",
        ),
        (
            {"content-type": [PROBLEM]},
            b'{"type": "t", "title": "t", "status": 404, "detail": " "}',
            "detail ' ' is not a non-empty string",
        ),
        (
            {"content-type": [PROBLEM]},
            b'{"type": "t", "title": "t", "status": 404, "detail": ["d"]}',
            "detail ['d'] is not a non-empty string",
        ),
    ],
)
def test_the_problem_check_names_what_a_404_reply_lacks(headers, content, fault):
    assert fault in " ".join(problem_faults(404, headers, content))


def test_the_problem_check_passes_a_problem_of_its_own_status():
    body = b'{"type": "https://embank.dev/problems/not-found", "title": "Not found", '
    body += b'"status": 404, "detail": "no site \'x\'"}'
    headers = {"content-type": ["application/problem+json; charset=utf-8"]}
    assert problem_faults(404, headers, body) == []


def test_no_generated_request_gets_a_server_error_and_every_4xx_is_a_problem(server):
    headers = {"Authorization": f"Bearer {server.admin_token}"}
    failures = []
    statuses: Counter[int] = Counter()
    for operation in _operations(server.url):

        @settings(
            max_examples=EXAMPLES_PER_OPERATION,
            deadline=None,
            suppress_health_check=list(HealthCheck),
            database=None,
        )
        @given(case=_cases(operation), use_auth=st.booleans())
        def run(case, use_auth):
            if isinstance(case.query, dict) and "timeout" in case.query:
                case.query["timeout"] = 0  # keep long-polls short
            response = case.call(
                base_url=server.url, headers=headers if use_auth else {}, timeout=30
            )
            status = response.status_code
            statuses[status] += 1
            faults = (
                ["server error"]
                if status >= 500
                else problem_faults(status, response.headers, response.content)
                if status >= 400
                else []
            )
            if faults:
                failures.append(
                    (case.method, case.formatted_path, status, faults, response.content[:300])
                )

        run()
    assert failures == []
    # the run reached both refusals it must: no token, and a body the schema does not allow
    assert statuses[401] > 0 and statuses[422] > 0, statuses
