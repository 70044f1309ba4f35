"""The check report is stored with its revision (migration 0006) and served from the store,
on SQLite and on PostgreSQL: a revision stored without one (as before 0006) gets the report
made from its row once, bit for bit the stored one, and keeps it; the revision summary
carries the headline, stops_draining included. With 2 workers the stored reports come from
the compute processes, and the fallback's report from the service process equals them."""

from __future__ import annotations

import copy
import json

import httpx
import pytest
import sqlalchemy as sa
from svc_helpers import start_server
from test_checks_route import SPEC, _npy, checked_summary, plane_design, plane_m


@pytest.fixture(params=["sqlite", "postgres", "sqlite-2-workers"])
def server(request, tmp_path):
    if request.param == "postgres":
        url = request.getfixturevalue("own_pg_url")
    else:
        url = f"sqlite:///{tmp_path / 'stored.db'}"
    # with 2 workers the computes and the check reports run in child processes
    # (service.compute.processes); the route's fallback makes the report in this process
    workers = 2 if request.param == "sqlite-2-workers" else 1
    running = start_server(
        url, design_engine="embank.service.pipeline.engine:DesignPackageEngine", workers=workers
    )
    running.db_url = url
    yield running
    running.stop()


def _stored_reports(url: str, design_id: int) -> dict[int, dict | None]:
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            rows = conn.execute(
                sa.text("SELECT number, checks FROM revisions WHERE design_id = :d"),
                {"d": design_id},
            ).all()
    finally:
        engine.dispose()
    return {n: (json.loads(c) if isinstance(c, str) else c) for n, c in rows}


def _forget_reports(url: str) -> None:
    """Make every revision look as it did before migration 0006: no stored report."""
    engine = sa.create_engine(url)
    try:
        with engine.begin() as conn:
            conn.execute(sa.text("UPDATE revisions SET checks = NULL"))
    finally:
        engine.dispose()


def _wait(c: httpx.Client, base: str, number: int) -> dict:
    """Revision `number` once its checks (which follow it) are made."""
    revs = c.get(base, params={"after": number - 1, "timeout": 60}).json()
    assert [v["number"] for v in revs] == [number], revs
    return checked_summary(c, base, number)


def test_stored_report_is_the_report_made_from_the_row_bit_for_bit(server):
    with server.client(server.admin_token) as c:
        design_id = plane_design(c)
        design = f"/v1/sites/plane/designs/{design_id}"
        base = f"{design}/revisions"
        checked_summary(c, base, 1)
        # revision 2 from a later survey (a built surface), revision 3 from a spec whose
        # line stops 5 m short of the map edge: its closed swale no longer drains
        r = c.post(
            "/v1/sites/plane/surveys", content=_npy(plane_m(-0.01)), params={"format": "npy"}
        )
        assert r.status_code == 201
        _wait(c, base, 2)
        short = copy.deepcopy(SPEC)
        short["design_line"] = {"points": [[3.0, 4.0], [15.0, 4.0]]}
        r = c.patch(design, json={"spec": short, "confirm_locked_change": True})
        assert r.status_code == 200, r.text
        _wait(c, base, 3)

        stored = _stored_reports(server.db_url, design_id)
        assert sorted(stored) == [1, 2, 3] and all(stored[n] is not None for n in stored)
        served = {n: c.get(f"{base}/{n}/checks").content for n in (1, 2, 3)}
        for n in (1, 2, 3):
            body = json.loads(served[n])
            assert {k: body[k] for k in stored[n]} == stored[n]  # the stored report, as it is
        _forget_reports(server.db_url)
        assert set(_stored_reports(server.db_url, design_id).values()) == {None}
        remade = {n: c.get(f"{base}/{n}/checks").content for n in (1, 2, 3)}
        assert remade == served  # bytes
        assert _stored_reports(server.db_url, design_id) == stored  # made once, kept
        assert {n: c.get(f"{base}/{n}/checks").content for n in (1, 2, 3)} == served

        # the summary carries the headline; revision 3 stopped draining
        summaries = {v["number"]: v for v in c.get(base).json()}
        for n in (1, 2, 3):
            counts = json.loads(served[n])["counts"]
            headline = summaries[n]["checks"]
            assert {k: headline[k] for k in counts} == counts
            assert headline == c.get(f"{base}/{n}").json()["checks"]
        assert [summaries[n]["checks"]["drains"] for n in (1, 2, 3)] == [True, True, False]
        assert [summaries[n]["checks"]["previous_drains"] for n in (1, 2, 3)] == [None, True, True]
        assert [summaries[n]["checks"]["stops_draining"] for n in (1, 2, 3)] == [
            False,
            False,
            True,
        ]
        assert summaries[1]["checks"]["carries_design_storm"] is True
        assert json.loads(served[3])["stops_draining"] is True
