"""The designer's client installs light: a fresh venv with `pip install <repo>/packaging/client` gets
numpy, httpx, pydantic and compas (and what they need) and none of the server stack; the
README's Python snippet and the COMPAS example run there, as written, against a real service."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

from tests.support import installs

ROOT = Path(__file__).resolve().parents[3]
SERVER_STACK = {
    "fastapi", "starlette", "uvicorn", "sqlalchemy", "alembic", "psycopg", "rasterio",
    "laspy", "trimesh", "matplotlib", "pyproj", "shapely", "roslibpy", "rhino3dm",
}  # fmt: skip
pytestmark = pytest.mark.xdist_group("light-client")  # one worker makes the venv (--dist loadgroup)


@pytest.fixture(scope="module")
def light_python(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("light")
    source = installs.copy_project(root / "src")
    python = installs.fresh_venv(root / "venv")
    run = installs.pip_install(python, source / "packaging" / "client", cwd=root)
    assert run.returncode == 0, run.stderr[-3000:]
    return python


def _readme_python_snippet() -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index("**From Python**")
    return re.search(r"```python\n(.*?)```", text[start:], re.S).group(1)


@pytest.mark.slow
def test_the_client_extra_brings_no_server_stack(light_python):
    names = installs.distributions(light_python)
    assert {"numpy", "httpx", "pydantic", "compas", "embank-client"} <= names
    assert names & SERVER_STACK == set()
    probe = (
        "import sys, embank.clients.design_client, embank.clients.compas_mesh, "
        "embank.schemas.hops; print(sorted({m.split('.')[0] for m in sys.modules} & "
        f"set({sorted(SERVER_STACK)!r})))"
    )
    out = subprocess.run(
        [str(light_python), "-c", probe], capture_output=True, text=True, check=True, cwd="/"
    )
    assert out.stdout.strip() == "[]"


@pytest.mark.slow
def test_the_readme_snippet_and_the_compas_example_run_there(
    light_python,
    secured_service,
    tmp_path,
):
    url, token = secured_service
    snippet = _readme_python_snippet().replace("http://127.0.0.1:8000", url)
    run = subprocess.run(
        [str(light_python), "-c", f"token = {token!r}\n" + snippet],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    first = run.stdout.splitlines()[0].split()
    assert float(first[1]) < float(first[0])  # the wider crest balances lower
    env = os.environ | {"EMBANK_URL": url, "EMBANK_TOKEN": token, "EMBANK_SITE": "s-curve"}
    run = subprocess.run(
        [str(light_python), "examples/scripts/compas_grasshopper.py"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env=env,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert re.match(r"revision 1: \d+ vertices, \d+ faces; cut [0-9.]+ m3", run.stdout), run.stdout
    # A GeoTIFF without rasterio: the map names the extra to install, the file's bytes come
    probe = (
        "from embank.clients.design_client import DesignClient\n"
        "from embank.clients.errors import MissingExtraError\n"
        f"with DesignClient({url!r}, {token!r}) as client:\n"
        "    design = client.designs('s-curve')[0]\n"
        "    try:\n"
        "        client.desired_map('s-curve', design.id, format='tif')\n"
        "    except MissingExtraError as exc:\n"
        "        print(exc.extra, str(exc))\n"
        "    print(client.desired_file('s-curve', design.id, 'tif')[:4])\n"
    )
    run = subprocess.run(
        [str(light_python), "-c", probe], capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    assert run.returncode == 0, run.stderr[-3000:]
    refused, tif = run.stdout.splitlines()
    assert refused.startswith("tif ") and "pip install 'embank-client[tif]'" in refused
    assert tif == "b'II*\\x00'"  # a little-endian TIFF
