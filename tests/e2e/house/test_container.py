"""The Dockerfile, built with podman and run: serve on a SQLite volume and on PostgreSQL, the
demo, the corner experiment, openapi, as the image's non-root user.

podman runs through ``shared/container/podman-here`` beside the repository (the runc runtime,
cgroupfs, the host network) on the local stand-ins of the public base images that
``shared/container/base-images`` builds. The image is built once per session under a tag of
its own (other work trees share the machine's podman store) and untagged at the end; its
layers stay cached, so a re-run builds in about half a minute. The tests skip only when
podman cannot run (no podman-here beside the repository, or ``podman info`` fails); under CI
a podman that cannot run where podman-here exists is a failure, not a skip.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import subprocess
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from embank.examples import example_spec
from embank.processes import Child, free_port, wait_http_ready
from tests.support import site_walk
from tests.support.ahead import Ahead, start_ahead
from tests.support.names import unique
from tests.support.postgres import fresh_database, postgres_available

# one worker builds the image and runs every container (pytest-xdist, --dist loadgroup)
pytestmark = [
    pytest.mark.slow,
    pytest.mark.container,
    pytest.mark.timeout(1200),
    pytest.mark.xdist_group("container"),
]

REPO = Path(__file__).resolve().parents[3]
DOCKERFILE = (REPO / "Dockerfile").read_text()
PNG = b"\x89PNG\r\n\x1a\n"
BASE_IMAGE = "docker.io/library/python:3.11-slim"


def _tools() -> Path | None:
    """shared/container beside the repository (or beside a folder above it, for work trees)."""
    for parent in REPO.parents:
        if (parent / "shared" / "container" / "podman-here").is_file():
            return parent / "shared" / "container"
    return None


TOOLS = _tools()


def podman(*args: str, timeout: float = 120, check: bool = True) -> subprocess.CompletedProcess:
    assert TOOLS is not None
    done = subprocess.run(
        ["bash", str(TOOLS / "podman-here"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )
    if check:
        assert done.returncode == 0, (
            f"podman {' '.join(args)}: {done.stdout[-3000:]}\n{done.stderr[-3000:]}"
        )
    return done


def _cannot_run(reason: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (under CI, where podman-here exists, the container test must run)")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def image() -> Iterator[str]:
    """The image of this work tree's Dockerfile, built once: its tag."""
    if TOOLS is None:
        pytest.skip("podman cannot run here: no shared/container/podman-here beside the repository")
    info = podman("info", timeout=900, check=False)  # installs podman and runc when missing
    if info.returncode != 0:
        _cannot_run(f"podman cannot run here: {(info.stderr or info.stdout).strip()[-500:]}")
    if podman("image", "exists", BASE_IMAGE, check=False).returncode != 0:
        subprocess.run(["bash", str(TOOLS / "base-images")], check=True, timeout=900)
    tag = f"localhost/embank:e2e-{uuid.uuid4().hex[:8]}"
    podman("build", "-t", tag, str(REPO), timeout=1500)
    yield tag
    # untag, not rmi: rmi would delete the build's cached layers too (the copied venv), and the
    # next build would redo them; what stays is an untagged image sharing its layers
    podman("untag", tag, tag, check=False)


def healthcheck_command() -> str:
    """The Dockerfile's HEALTHCHECK command, as written (it reads EMBANK_PORT)."""
    (command,) = re.findall(r"HEALTHCHECK[^\n]*\\\n\s*CMD (.+)", DOCKERFILE)
    return command


def dockerfile_uid() -> int:
    (uid,) = re.findall(r"useradd\b[^\n]*--uid\s+(\d+)", DOCKERFILE)
    return int(uid)


@dataclass
class Container:
    name: str
    url: str
    child: Child

    def exec(self, *argv: str) -> str:
        return podman("exec", self.name, *argv).stdout.strip()


@contextlib.contextmanager
def serving(image: str, log_dir: Path, *run_args: str) -> Iterator[Container]:
    """`serve` in a container on a free host port, ready; stopped (SIGTERM) and removed after."""
    name = unique("embank-e2e")
    port = free_port()
    argv = ["bash", str(TOOLS / "podman-here"), "run", "--rm", "--name", name, *run_args]
    # host and port through the environment, as the image's own CMD and HEALTHCHECK take them
    argv += ["-e", "EMBANK_HOST=127.0.0.1", "-e", f"EMBANK_PORT={port}"]
    argv += [image, "serve", "--insecure-dev"]
    log = log_dir / f"{name}.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            argv, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )
    container = Container(name, f"http://127.0.0.1:{port}", Child(name, proc, log))
    try:
        wait_http_ready(container.url + "/readyz", timeout_s=120, child=container.child)
        yield container
        podman("stop", "-t", "20", name, timeout=60)
        assert proc.wait(timeout=60) == 0, container.child.log_tail()
    finally:
        if proc.poll() is None:
            podman("rm", "-f", "-t", "5", name, check=False, timeout=60)
            proc.wait(timeout=30)


@pytest.fixture(scope="module")
def corner_out(tmp_path_factory) -> Path:
    """The host folder the corner experiment's container writes to (at /out)."""
    return volume(tmp_path_factory.mktemp("corner"), "out")


@pytest.fixture(scope="module", autouse=True)
def ahead(image, corner_out, tmp_path_factory) -> Iterator[dict[str, Ahead]]:
    """The demo and the corner experiment, each in its container, started as soon as the image
    is built (tests/support/ahead.py); their tests, the module's last, read what they printed
    and wrote."""
    logs = tmp_path_factory.mktemp("ahead")
    runs = {  # (podman run options, the image's command)
        "demo": ([], ["demo", "--small", "--out", "/tmp/demo-out"]),
        "corner": (
            ["-v", f"{corner_out}:/out"],
            ["simulate", "corner", "-o", "/out/corner", "--no-progress"],
        ),
    }
    names = {key: unique(f"embank-{key}") for key in runs}
    podman_run = ["bash", str(TOOLS / "podman-here"), "run", "--rm"]
    started = {
        key: start_ahead(
            [*podman_run, "--name", names[key], *options, image, *command],
            log_dir=logs,
            name=key,
        )
        for key, (options, command) in runs.items()
    }
    yield started
    for key, run in started.items():
        run.stop()  # podman hands the Ctrl-C to the container
        podman("rm", "-f", "-t", "5", names[key], check=False, timeout=60)


def volume(tmp_path: Path, name: str) -> Path:
    """A host folder the image's user may write to (its uid differs from ours)."""
    path = tmp_path / name
    path.mkdir()
    path.chmod(0o777)
    return path


def test_the_image_runs_as_its_non_root_user(image):
    uid = dockerfile_uid()
    assert uid != 0
    done = podman("run", "--rm", "--entrypoint", "id", image, timeout=120)
    assert re.search(rf"uid={uid}\(embank\)", done.stdout), done.stdout


def test_serve_on_a_sqlite_volume_keeps_its_data_in_a_new_container(image, tmp_path):
    data = volume(tmp_path, "data")
    survey = site_walk.write_survey_tif(tmp_path / "survey.tif")
    spec = example_spec("s-curve.json")
    # the image's default database: sqlite:////data/embank.db
    with serving(image, tmp_path, "-v", f"{data}:/data") as first:
        assert first.exec("id", "-u") == str(dockerfile_uid())  # serve runs as that user
        walked = site_walk.walk(first.url, site=unique("house"), survey=survey, spec=spec)
        first.exec("sh", "-c", healthcheck_command())
    db = data / "embank.db"
    assert db.stat().st_size > 0 and db.stat().st_uid == dockerfile_uid()
    with serving(image, tmp_path, "-v", f"{data}:/data") as second:
        site_walk.read_back(second.url, walked)


@pytest.mark.postgres
def test_serve_on_this_machines_postgres(image, tmp_path):
    if not postgres_available():
        pytest.skip("PostgreSQL on 127.0.0.1:5432 is not running (start it with .ci/run)")
    import psycopg

    survey = site_walk.write_survey_tif(tmp_path / "survey.tif")
    spec = example_spec("s-curve.json")
    with fresh_database("embank_container") as dsn:
        url = dsn.replace("postgresql://", "postgresql+psycopg://", 1)
        with serving(image, tmp_path, "-e", f"EMBANK_DATABASE_URL={url}") as service:
            walked = site_walk.walk(service.url, site=unique("house"), survey=survey, spec=spec)
        with psycopg.connect(dsn) as conn:  # the rows are in PostgreSQL, not in the container
            (sites,) = conn.execute(
                "SELECT count(*) FROM sites WHERE name = %s", (walked.site,)
            ).fetchone()
            (revisions,) = conn.execute("SELECT count(*) FROM revisions").fetchone()
            assert sites == 1 and revisions == 1
        with serving(image, tmp_path, "-e", f"EMBANK_DATABASE_URL={url}") as again:
            site_walk.read_back(again.url, walked)


def test_openapi_says_where_to_write_when_the_package_is_read_only(image):
    """The package's schemas/ belongs to root in the image: a message, not a traceback. The
    three commands run in one container, each exit status and stderr after a marker."""
    script = (
        'embank openapi 2>&1; echo "@rc=$?"; '
        'embank openapi --output /tmp/api/openapi.json 2>&1; echo "@rc=$?"; '
        'embank openapi --output /data/openapi.json; echo "@rc=$?"'
    )
    done = podman("run", "--rm", "--entrypoint", "sh", image, "-c", script, timeout=180)
    (default, default_rc), (chosen, chosen_rc), (written, written_rc) = _by_status(done.stdout)
    assert default_rc == "2", done.stdout
    assert "give --output PATH" in default and "Traceback" not in default
    assert chosen_rc == "2" and "cannot write to /tmp/api" in chosen
    assert written_rc == "0" and written.split() == ["/data/openapi.json", "/data/map.schema.json"]


def _by_status(printed: str) -> list[tuple[str, str]]:
    """(output, exit status) of each command of a script that echoes "@rc=$?" after each."""
    parts = re.split(r"^@rc=(\d+)$", printed, flags=re.MULTILINE)
    return [(parts[i], parts[i + 1]) for i in range(0, len(parts) - 1, 2)]


def test_demo_small(ahead):
    printed = ahead["demo"].finished()
    assert "stopped relay, service, worker" in printed
    label = "mean |error| overall [m]"  # its first column: the final revision
    overall = next(
        float(line[len(label) :].split()[0])
        for line in printed.splitlines()
        if line.startswith(label)
    )
    assert 0.0 < overall < 0.1, printed
    assert "picture  /tmp/demo-out/built.png" in printed


def test_simulate_corner(ahead, corner_out):
    printed = ahead["corner"].finished()
    assert "corner (paper, seed 0, work zone paper): mean error" in printed
    report = json.loads((corner_out / "corner" / "report.json").read_text())
    assert report["experiment"] == "corner" and report["cycles"] > 50
    # that it runs, not how well: the corner with the error causes is 0.075 m, an open gap
    # (docs/results.md, "The corner with the causes")
    assert 0.0 < report["mean_error_m"] < 0.1, report["mean_error_m"]
    assert [r["message"][:9] for r in report["revisions"]] == ["plan 1 of", "plan 2 of"]
    assert (corner_out / "corner" / "snapshots.png").read_bytes()[:8] == PNG
