"""The wheel holds every module of every area: nothing is listed by hand, so nothing is left out.

The packages are found by setuptools below ``embank/``, whose symlinks point to the area
folders; a new area folder needs its symlink, and a test says which one is missing.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile

from tests.support.checkout import ROOT, area_links, copy_checkout
from tests.unit.house.test_typecheck import every_module

NOT_AREAS = {"embank", "tests"}  # the command line itself, and the test suite


def test_every_top_level_package_folder_is_an_area_of_embank():
    folders = {
        d.name for d in ROOT.iterdir() if (d / "__init__.py").is_file() and d.name not in NOT_AREAS
    }
    assert set(area_links()) == folders
    assert all(target == ROOT / name for name, target in area_links().items())


def test_the_wheel_holds_every_module_and_the_package_data(tmp_path):
    (tmp_path / "src").mkdir()
    tree = copy_checkout(tmp_path / "src")
    shutil.copy2(ROOT / "README.md", tree / "README.md")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "-q",
            "-w",
            str(tmp_path / "dist"),
            str(tree),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (wheel,) = (tmp_path / "dist").glob("embank-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    modules = {
        n[:-3].replace("/", ".").removesuffix(".__init__") for n in names if n.endswith(".py")
    }
    assert modules == every_module()
    for data in (
        "embank/service/storage/alembic.ini",
        "embank/service/storage/migrations/script.py.mako",
        "embank/service/http/web/static/index.html",
        "embank/service/http/web/static/app.js",
    ):
        assert data in names
