"""Every auth rule: 401 without a valid token, 403 outside the role or the site, stored hashed."""

from __future__ import annotations

import hashlib

import httpx
import pytest
from svc_helpers import PAD, make_site, ramp_map, upload

from embank.service.auth import create_token
from embank.service.errors import StartupError
from embank.service.settings import Settings
from embank.service.storage.db import Database


def _client(server, token: str | None) -> httpx.Client:
    return server.client(token)


def _token(admin, role: str, sites: list[str]) -> str:
    r = admin.post("/v1/tokens", json={"role": role, "sites": sites})
    assert r.status_code == 201, r.text
    return r.json()["token"]


@pytest.fixture()
def built_site(admin, site_name):
    make_site(admin, site_name)
    assert upload(admin, site_name, ramp_map()).status_code == 201
    design = admin.post(
        f"/v1/sites/{site_name}/designs", json={"name": "d", "spec": {"pad": PAD}}
    ).json()
    return site_name, design["id"]


def test_missing_and_unknown_tokens_get_401_problem(server, site_name):
    for token in (None, "emb_not-a-token"):
        with _client(server, token) as c:
            r = c.get("/v1/sites")
        assert r.status_code == 401
        assert r.headers["content-type"] == "application/problem+json"
        assert r.headers["www-authenticate"].startswith("Bearer")
        assert r.json()["status"] == 401
    with server.client() as c:
        assert c.get("/v1/sites", headers={"Authorization": "Basic abc"}).status_code == 401


def test_viewer_reads_but_cannot_write(server, admin, built_site):
    site, design_id = built_site
    with _client(server, _token(admin, "viewer", [site])) as c:
        assert c.get(f"/v1/sites/{site}").status_code == 200
        assert c.get(f"/v1/sites/{site}/designs/{design_id}/revisions/latest").status_code == 200
        assert upload(c, site, ramp_map()).status_code == 403
        r = c.post(f"/v1/sites/{site}/designs", json={"name": "x", "spec": {"pad": PAD}})
        assert r.status_code == 403 and "viewer" in r.json()["detail"]
        assert (
            c.post("/v1/sites", json={"name": site + "-b", "frame": ramp_frame()}).status_code
            == 403
        )
        assert c.post("/v1/tokens", json={"role": "admin", "sites": ["*"]}).status_code == 403


def test_excavator_uploads_surveys_and_reads_desired_but_cannot_design(server, admin, built_site):
    site, design_id = built_site
    with _client(server, _token(admin, "excavator", [site])) as c:
        assert upload(c, site, ramp_map()).status_code == 201
        r = c.get(
            f"/v1/sites/{site}/designs/{design_id}/revisions/1/desired", params={"format": "npy"}
        )
        assert r.status_code == 200
        assert (
            c.post(
                f"/v1/sites/{site}/designs", json={"name": "x", "spec": {"pad": PAD}}
            ).status_code
            == 403
        )
        assert (
            c.patch(f"/v1/sites/{site}/designs/{design_id}", json={"state": "archived"}).status_code
            == 403
        )
        assert (
            c.post("/v1/sites", json={"name": site + "-c", "frame": ramp_frame()}).status_code
            == 403
        )


def test_designer_creates_sites_and_designs_only_within_its_sites(server, admin, site_name):
    token = _token(admin, "designer", [site_name])
    with _client(server, token) as c:
        assert (
            c.post("/v1/sites", json={"name": site_name, "frame": ramp_frame()}).status_code == 201
        )
        r = c.post("/v1/sites", json={"name": site_name + "-other", "frame": ramp_frame()})
        assert r.status_code == 403 and "not scoped" in r.json()["detail"]
        assert upload(c, site_name, ramp_map()).status_code == 201
        assert (
            c.post(
                f"/v1/sites/{site_name}/designs", json={"name": "x", "spec": {"pad": PAD}}
            ).status_code
            == 201
        )
        assert c.post("/v1/tokens", json={"role": "viewer", "sites": ["*"]}).status_code == 403


def test_tokens_are_scoped_to_sites(server, admin, built_site):
    site, design_id = built_site
    other = site + "-elsewhere"
    make_site(admin, other)
    with _client(server, _token(admin, "viewer", [other])) as c:
        r = c.get(f"/v1/sites/{site}/designs/{design_id}")
        assert r.status_code == 403
        names = [s["name"] for s in c.get("/v1/sites").json()]
        assert names == [other]


def test_tokens_are_stored_as_sha256_hashes(server, admin):
    r = admin.post("/v1/tokens", json={"role": "viewer", "sites": ["*"], "label": "hash-check"})
    secret = r.json()["token"]
    db = Database(server.app.state.ctx.settings.database_url)
    from sqlalchemy import select

    from embank.service.storage import models

    with db.read() as session:
        stored = session.execute(
            select(models.Token.token_sha256).where(models.Token.id == r.json()["id"])
        ).scalar_one()
    db.dispose()
    assert stored == hashlib.sha256(secret.encode()).hexdigest()
    assert secret not in stored


def test_service_refuses_to_start_without_an_admin_token(tmp_path):
    from embank.service.http.app import create_app

    url = f"sqlite:///{tmp_path / 'empty.db'}"
    with pytest.raises(StartupError, match="no admin token"):
        create_app(Settings(database_url=url))
    db = Database(url)
    create_token(db, role="viewer", sites=["*"])
    db.dispose()
    with pytest.raises(StartupError):
        create_app(Settings(database_url=url))
    exports = str(tmp_path / "exports")  # its own: a service sweeps partial exports as it starts
    app = create_app(
        Settings(database_url=url, insecure_dev=True, workers=0, export_cache_dir=exports)
    )
    app.state.ctx.db.dispose()


def ramp_frame() -> dict:
    from svc_helpers import FRAME

    return dict(FRAME)


def test_insecure_dev_lets_requests_without_a_token_act_as_admin(tmp_path):
    from svc_helpers import InProcessServer

    url = f"sqlite:///{tmp_path / 'dev.db'}"
    server = InProcessServer(
        Settings(
            database_url=url,
            insecure_dev=True,
            design_engine="svc_standin_engine:StandinEngine",
            export_cache_dir=str(tmp_path / "exports"),
        )
    )
    try:
        with server.client() as c:
            assert (
                c.post("/v1/sites", json={"name": "demo", "frame": ramp_frame()}).status_code == 201
            )
            assert (
                c.post("/v1/tokens", json={"role": "viewer", "sites": ["demo"]}).status_code == 201
            )
            # A token, when given, still counts: a viewer stays a viewer.
            viewer = c.post("/v1/tokens", json={"role": "viewer", "sites": ["demo"]}).json()[
                "token"
            ]
            r = c.post(
                "/v1/sites",
                json={"name": "demo2", "frame": ramp_frame()},
                headers={"Authorization": f"Bearer {viewer}"},
            )
            assert r.status_code == 403
            assert (
                c.get("/v1/sites", headers={"Authorization": "Bearer emb_wrong"}).status_code == 401
            )
    finally:
        server.stop()


def test_a_revoked_token_gets_401(server, admin):
    r = admin.post("/v1/tokens", json={"role": "viewer", "sites": ["*"]}).json()
    with _client(server, r["token"]) as c:
        assert c.get("/v1/sites").status_code == 200
        assert c.delete(f"/v1/tokens/{r['id']}").status_code == 403  # a viewer cannot revoke
        assert admin.delete(f"/v1/tokens/{r['id']}").status_code == 204
        assert c.get("/v1/sites").status_code == 401  # token_cache_s is 0 in these tests
    assert admin.delete("/v1/tokens/999999").status_code == 404


def test_requests_of_one_token_that_miss_the_cache_together_read_its_row_once(tmp_path):
    """A token's cache entry expires while a hundred long-polls ask again at once: they share
    one read of the tokens table (service.http.context.principal_of), known token or not."""
    import asyncio

    from sqlalchemy import event

    from embank.service.errors import Unauthorized
    from embank.service.http.app import create_app
    from embank.service.http.context import principal_of

    url = f"sqlite:///{tmp_path / 'tokens.db'}"
    db = Database(url)
    db.migrate()
    _, secret = create_token(db, role="viewer", sites=["a"])
    create_token(db, role="admin", sites=["*"])
    db.dispose()
    exports = str(tmp_path / "exports")
    app = create_app(
        Settings(database_url=url, token_cache_s=0.0, workers=0, export_cache_dir=exports)
    )
    ctx = app.state.ctx
    reads: list[str] = []

    @event.listens_for(ctx.db.read_engine, "before_cursor_execute")
    def _count(conn, cursor, statement, parameters, context, executemany):
        if "FROM tokens" in statement:
            reads.append(statement)

    async def together(header: str, n: int):
        return await asyncio.gather(
            *(principal_of(ctx, header) for _ in range(n)), return_exceptions=True
        )

    try:
        found = asyncio.run(together(f"Bearer {secret}", 100))
        assert len(reads) == 1
        assert {(p.role, p.sites) for p in found} == {("viewer", ("a",))}
        asyncio.run(together(f"Bearer {secret}", 1))  # no cache (0 s): the next asks again
        assert len(reads) == 2
        unknown = asyncio.run(together("Bearer emb_not-a-token", 50))
        assert len(reads) == 3
        assert all(isinstance(e, Unauthorized) for e in unknown)
        assert str(unknown[0]) == "the token is unknown or revoked"
    finally:
        ctx.db.dispose()
