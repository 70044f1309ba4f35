"""A plain `pip install .` (not editable) into a fresh venv, run from a folder outside the repo.

The project's files are copied to a temporary folder first (tests/support/installs.py), so
the build neither writes into the work tree nor sees files git ignores. The venv is made once
for this module; every command then runs in a fresh folder with the repository on neither
PYTHONPATH nor the cwd.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from embank.processes import Child, free_port, stop, wait_http_ready
from embank.terrain.io import read_map
from tests.support import installs, site_walk
from tests.support.ahead import Ahead, start_ahead
from tests.support.names import unique

# one worker makes the venv and runs every command in it (pytest-xdist, --dist loadgroup)
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900), pytest.mark.xdist_group("installed")]

REPO = Path(__file__).resolve().parents[3]
PNG = b"\x89PNG\r\n\x1a\n"
# the repository's top-level folders: none of them may be importable on its own
AREAS = ("terrain", "design", "fabrication", "schemas", "service", "bridge", "clients", "examples")


class Installed:
    """The fresh venv with embank installed, and a way to run its commands outside the repo."""

    def __init__(self, venv: Path, work: Path, install_s: float):
        self.venv = venv
        self.work = work
        self.install_s = install_s
        self.bin = venv / "bin"
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
        env["PATH"] = f"{self.bin}{os.pathsep}{env.get('PATH', '')}"
        env["VIRTUAL_ENV"] = str(venv)
        env["MPLBACKEND"] = "Agg"
        self.env = env

    @property
    def site_packages(self) -> Path:
        (found,) = self.venv.glob("lib/python3*/site-packages")
        return found

    def folder(self, name: str) -> Path:
        """A new empty folder outside the repository to run a command in."""
        path = self.work / unique(name)
        path.mkdir()
        return path

    def run(self, *argv: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
        return subprocess.run(
            [str(self.bin / argv[0]), *argv[1:]],
            cwd=cwd,
            env=self.env,
            capture_output=True,
            text=True,
            timeout=timeout,
            stdin=subprocess.DEVNULL,
        )

    def embank(self, *args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
        done = self.run("embank", *args, cwd=cwd, timeout=timeout)
        assert done.returncode == 0, (
            f"embank {' '.join(args)}: {done.returncode}\n{done.stdout}\n{done.stderr}"
        )
        return done


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Installed:
    root = tmp_path_factory.mktemp("installed")
    source = installs.copy_project(root / "src")
    venv = root / "venv"
    python = installs.fresh_venv(venv)
    started = time.monotonic()
    pip = installs.pip_install(python, source, cwd=root)
    assert pip.returncode == 0, pip.stdout + pip.stderr
    work = root / "work"
    work.mkdir()
    return Installed(venv, work, time.monotonic() - started)


@pytest.fixture(scope="module", autouse=True)
def ahead(installed) -> Iterator[dict[str, tuple[Path, Ahead]]]:
    """`embank demo --small` and `embank simulate corner`, each in its folder, started as
    soon as the venv is made (tests/support/ahead.py): {name: (folder, started)}. Their
    tests, the module's last, read what they printed and wrote."""
    commands = {
        "demo": ["demo", "--small"],
        "corner": ["simulate", "corner", "-o", "corner", "--no-progress"],
    }
    started = {}
    for name, args in commands.items():
        here = installed.folder(name)
        argv = [str(installed.bin / "embank"), *args]
        run = start_ahead(argv, log_dir=here, name=name, cwd=here, env=installed.env)
        started[name] = (here, run)
    yield started
    for _, run in started.values():
        run.stop()  # Ctrl-C: the demo stops the processes it started


def test_the_install_adds_one_top_level_import_package_embank(installed):
    site = installed.site_packages
    (dist,) = site.glob("embank-*.dist-info")
    assert (dist / "top_level.txt").read_text().split() == ["embank"]
    record = [line.split(",")[0] for line in (dist / "RECORD").read_text().splitlines()]
    tops = {Path(entry).parts[0] for entry in record if not entry.startswith("..")}
    assert tops == {"embank", dist.name}
    assert (site / "embank" / "examples" / "s-curve.json").is_file()
    assert (
        not (dist / "direct_url.json").exists()
        or "editable" not in (dist / "direct_url.json").read_text()
    )
    # run where the repository is not on sys.path: only embank imports, from site-packages
    probe = (
        "import importlib.util, json, embank, embank.examples; "
        f"print(json.dumps({{'file': embank.__file__, 'areas': [n for n in {AREAS!r} "
        "if importlib.util.find_spec(n)], 'examples': sorted(embank.examples.listing())}))"
    )
    done = installed.run("python", "-c", probe, cwd=installed.folder("probe"))
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout)
    assert Path(found["file"]).is_relative_to(site)
    assert found["areas"] == []
    assert {"s-curve.json", "corner.json", "corner-plan-1.obj"} <= set(found["examples"])
    print(f"pip install . into a fresh venv: {installed.install_s:.0f} s")


@pytest.fixture(scope="module")
def gridded(installed):
    """`embank grid` of a small XYZ survey: (folder, the map, what grid printed)."""
    here = installed.folder("grid")
    site_walk.write_xyz(here / "survey.xyz", site_walk.survey_points())
    done = installed.embank(
        "grid",
        "survey.xyz",
        "-o",
        "ground.tif",
        "--resolution",
        str(site_walk.RESOLUTION_M),
        "--stat",
        "mean",
        "-q",
        cwd=here,
    )
    return here, here / "ground.tif", done.stdout + done.stderr


@pytest.fixture(scope="module")
def spec_file(installed):
    """The shipped S-curve spec, written out from the installed package data."""
    here = installed.folder("spec")
    read = (
        "import sys; from importlib.resources import files; "
        "sys.stdout.write(files('embank.examples').joinpath('s-curve.json').read_text())"
    )
    done = installed.run("python", "-c", read, cwd=here)
    assert done.returncode == 0, done.stderr
    path = here / "s-curve.json"
    path.write_text(done.stdout)
    return path


def test_grid_makes_the_map_of_the_points(gridded):
    _, path, _ = gridded
    elevation = read_map(path)
    frame = site_walk.site_frame()
    assert (elevation.frame.rows, elevation.frame.cols) == (frame.rows, frame.cols)
    assert elevation.frame.resolution_m == site_walk.RESOLUTION_M
    assert elevation.valid_share == 1.0  # every cell has its points
    x, y = elevation.frame.cell_centers()
    error = elevation.z_m - site_walk.ground_m(x, y)
    assert np.nanmax(np.abs(error)) < 0.03  # 1 cm noise, 6 points per cell


def test_design_of_the_shipped_spec_on_the_gridded_terrain(installed, gridded, spec_file):
    here, ground, _ = gridded
    done = installed.embank(
        "design", str(spec_file), "--terrain", str(ground), "-o", "design", cwd=here
    )
    assert done.stdout.startswith("balanced: cut"), done.stdout
    volumes = json.loads((here / "design" / "volumes.json").read_text())
    assert 5.0 < volumes["cut_m3"] < 200.0
    assert volumes["fill_m3"] == pytest.approx(1.05 * volumes["cut_m3"], rel=0.02)
    for name in ("desired.tif", "cutfill.tif"):
        assert read_map(here / "design" / name).frame.cols == site_walk.site_frame().cols
    for name in ("plan.png", "section.png"):
        assert (here / "design" / name).read_bytes()[:8] == PNG


def test_serve_answers_and_keeps_a_site(installed, gridded, spec_file):
    here = installed.folder("serve")
    port = free_port()
    log = here / "service.log"
    argv = [str(installed.bin / "embank"), "serve", "--db", "sqlite:///embank.db"]
    argv += ["--port", str(port), "--insecure-dev"]
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            argv,
            cwd=here,
            env=installed.env,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    child = Child("service", proc, log)
    try:
        url = f"http://127.0.0.1:{port}"
        wait_http_ready(url + "/readyz", timeout_s=90, child=child)
        spec = json.loads(spec_file.read_text())
        done = site_walk.walk(url, site=unique("house"), survey=gridded[1], spec=spec)
        site_walk.read_back(url, done)
    finally:
        assert stop(child) == 0, child.log_tail()
    assert (here / "embank.db").stat().st_size > 0  # the relative URL is the cwd's file


def test_info_token_and_openapi(installed, gridded):
    here, ground, _ = gridded
    info = installed.embank("info", str(ground), cwd=here).stdout
    assert "frame:  120 rows x 144 cols at 0.25 m" in info and "valid:  100.0%" in info, info
    token = installed.embank(
        "token", "create", "--role", "admin", "--site", "*", "--db", "sqlite:///tokens.db", cwd=here
    ).stdout.strip()
    assert token.startswith("emb_") and (here / "tokens.db").stat().st_size > 0
    printed = installed.embank("openapi", "--output", "openapi.json", cwd=here).stdout
    assert printed.split() == ["openapi.json", "map.schema.json"]  # map schema beside it
    document = json.loads((here / "openapi.json").read_text())
    assert "/v1/sites/{site}/designs" in document["paths"]
    assert json.loads((here / "map.schema.json").read_text())["title"] == "MapPayload"


def test_demo_small_builds_the_embankment(ahead):
    here, demo = ahead["demo"]
    printed = demo.finished(timeout_s=400)
    assert "stopped relay, service, worker" in printed
    label = "mean |error| overall [m]"  # its first column: the final revision
    overall = next(
        float(line[len(label) :].split()[0])
        for line in printed.splitlines()
        if line.startswith(label)
    )
    assert 0.0 < overall < 0.1, printed
    out = here / "demo-out"  # the default --out, beside the cwd
    for name in ("survey.png", "final-error.png", "built.png"):
        assert (out / name).read_bytes()[:8] == PNG
    assert (out / "survey.laz").stat().st_size > 10_000


def test_simulate_corner_finishes_both_plans(ahead):
    here, corner = ahead["corner"]
    assert "corner (paper, seed 0, work zone paper): mean error" in corner.finished()
    report = json.loads((here / "corner" / "report.json").read_text())
    assert report["experiment"] == "corner" and report["cycles"] > 50
    # that it runs, not how well: the corner with the error causes is 0.075 m, an open gap
    # (docs/results.md, "The corner with the causes")
    assert 0.0 < report["mean_error_m"] < 0.1, report["mean_error_m"]
    assert [r["message"][:9] for r in report["revisions"]] == ["plan 1 of", "plan 2 of"]
    assert report["cut_m3"] > 5.0
    for name in ("error_map.png", "error_histogram.png", "snapshots.png"):
        assert (here / "corner" / name).read_bytes()[:8] == PNG
