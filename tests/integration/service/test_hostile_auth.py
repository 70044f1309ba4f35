"""Token routes x every role and scope: a scoped admin manages only tokens within its sites.

The review's escalation (issue 16): an admin scoped to siteA minted a '*' admin and revoked
the global admin. Every token route is tried with every role, global and scoped.
"""

from __future__ import annotations

import uuid

import httpx
import pytest

from embank.schemas.roles import ROLES


def _client(server, token: str) -> httpx.Client:
    return server.client(token)


def _mint(admin, role: str, sites: list[str]) -> dict:
    r = admin.post("/v1/tokens", json={"role": role, "sites": sites})
    assert r.status_code == 201, r.text
    return r.json()


@pytest.fixture()
def sites():
    tag = uuid.uuid4().hex[:8]
    return f"a-{tag}", f"b-{tag}"


@pytest.mark.parametrize("role", ["designer", "excavator", "viewer"])
@pytest.mark.parametrize("scope", ["global", "scoped"])
def test_non_admins_get_403_on_every_token_route(server, admin, sites, role, scope):
    site_a, _ = sites
    token = _mint(admin, role, ["*"] if scope == "global" else [site_a])
    victim = _mint(admin, "viewer", [site_a])
    with _client(server, token["token"]) as c:
        for r in (
            c.post("/v1/tokens", json={"role": "viewer", "sites": [site_a]}),
            c.get("/v1/tokens"),
            c.delete(f"/v1/tokens/{victim['id']}"),
        ):
            assert r.status_code == 403, r.text
            assert r.json()["detail"] == f"role {role!r} may not admin"
    listed = {t["id"]: t for t in admin.get("/v1/tokens").json()}
    assert listed[victim["id"]]["revoked"] is False


@pytest.mark.parametrize("role", ROLES)
def test_scoped_admin_creates_tokens_of_any_role_within_its_sites_only(server, admin, sites, role):
    site_a, site_b = sites
    scoped = _mint(admin, "admin", [site_a])
    with _client(server, scoped["token"]) as c:
        made = c.post("/v1/tokens", json={"role": role, "sites": [site_a]})
        assert made.status_code == 201, made.text
        assert made.json()["sites"] == [site_a]
        for outside in (["*"], [site_b], [site_a, site_b], [site_a, "*"]):
            r = c.post("/v1/tokens", json={"role": role, "sites": outside})
            assert r.status_code == 403, (outside, r.text)
            assert r.json()["detail"] == (
                f"a token scoped to {[site_a]!r} manages only tokens within those sites, "
                f"not one scoped to {outside!r}"
            )
    minted = [t for t in admin.get("/v1/tokens").json() if t["sites"] != [site_a]]
    assert not any(site_b in t["sites"] for t in minted if t["id"] > scoped["id"])


def test_scoped_admin_lists_only_tokens_within_its_sites(server, admin, sites):
    site_a, site_b = sites
    scoped = _mint(admin, "admin", [site_a, site_b])
    inside = [_mint(admin, "viewer", [site_a]), _mint(admin, "designer", [site_a, site_b])]
    outside = [_mint(admin, "viewer", ["*"]), _mint(admin, "viewer", [site_b, "other-x"])]
    with _client(server, scoped["token"]) as c:
        r = c.get("/v1/tokens")
    assert r.status_code == 200
    ids = [t["id"] for t in r.json()]
    assert ids == sorted(ids)
    assert set(ids) >= {scoped["id"], *(t["id"] for t in inside)}
    assert not set(ids) & {t["id"] for t in outside}
    assert all(set(t["sites"]) <= {site_a, site_b} for t in r.json())
    assert all("token" not in t and "token_sha256" not in t for t in r.json())
    everything = {t["id"] for t in admin.get("/v1/tokens").json()}
    assert everything >= set(ids) | {t["id"] for t in outside}


def test_scoped_admin_revokes_only_tokens_within_its_sites(server, admin, sites):
    site_a, site_b = sites
    scoped = _mint(admin, "admin", [site_a])
    own = _mint(admin, "excavator", [site_a])
    foreign = _mint(admin, "excavator", [site_b])
    global_admin = _mint(admin, "admin", ["*"])
    with _client(server, scoped["token"]) as c:
        assert c.delete(f"/v1/tokens/{foreign['id']}").status_code == 403
        assert c.delete(f"/v1/tokens/{global_admin['id']}").status_code == 403
        assert c.delete(f"/v1/tokens/{own['id']}").status_code == 204
        assert c.delete("/v1/tokens/999999999").status_code == 404
    with _client(server, global_admin["token"]) as c:
        assert c.get("/v1/sites").status_code == 200  # still valid
    with _client(server, foreign["token"]) as c:
        assert c.get("/v1/sites").status_code == 200
    with _client(server, own["token"]) as c:
        assert c.get("/v1/sites").status_code == 401
    listed = {t["id"]: t["revoked"] for t in admin.get("/v1/tokens").json()}
    assert (listed[own["id"]], listed[foreign["id"]], listed[global_admin["id"]]) == (
        True,
        False,
        False,
    )


def test_global_admin_creates_lists_and_revokes_any_token(server, admin, sites):
    site_a, _ = sites
    made = _mint(admin, "admin", ["*"])
    scoped = _mint(admin, "viewer", [site_a])
    listed = {t["id"]: t for t in admin.get("/v1/tokens").json()}
    assert listed[made["id"]]["role"] == "admin" and listed[made["id"]]["sites"] == ["*"]
    assert listed[scoped["id"]]["sites"] == [site_a]
    assert admin.delete(f"/v1/tokens/{made['id']}").status_code == 204
    assert admin.delete(f"/v1/tokens/{scoped['id']}").status_code == 204
    listed = {t["id"]: t for t in admin.get("/v1/tokens").json()}
    assert listed[made["id"]]["revoked"] and listed[scoped["id"]]["revoked"]


def test_token_cli_lists_and_revokes(sites, tmp_path, capsys):
    """`embank token list` and `embank token revoke`, run by the command's main() here (the
    command as a process: test_crash.py)."""
    from embank.cli import main
    from embank.service.auth import create_token
    from embank.service.storage.db import Database

    url = f"sqlite:///{tmp_path / 'cli.db'}"
    db = Database(url)
    db.migrate()
    token_id, _ = create_token(db, role="excavator", sites=[sites[0]], label="digger")
    db.dispose()

    def token(*argv: str) -> tuple[int, str, str]:
        code = main(["token", *argv, "--db", url])
        out = capsys.readouterr()
        return code, out.out, out.err

    code, listed, _ = token("list")
    assert code == 0
    fields = listed.strip().split("\t")
    assert (fields[0], fields[1], fields[2], fields[3], fields[5]) == (
        str(token_id),
        "excavator",
        sites[0],
        "active",
        "digger",
    )
    code, revoked, _ = token("revoke", str(token_id))
    assert code == 0
    assert revoked.strip() == f"revoked token {token_id} (excavator, {sites[0]})"
    code, listed, _ = token("list")
    assert code == 0 and listed.strip().split("\t")[3] == "revoked"
    code, _, refused = token("revoke", "424242")
    assert code != 0
    assert "token 424242 does not exist" in refused
