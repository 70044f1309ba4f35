"""The type check of ``make test``: plain ``mypy`` from the root covers all of embank.

The coverage is read from pyproject's ``[tool.mypy]``, and the modules mypy reads are
compared with every module of the package; a type error in a copy of the checkout fails.
Both ask mypy itself: its own option parser lists the sources a plain run checks, and the
copy is checked from a copy of the checkout's cache (``make test`` runs mypy first), so
only what the broken file touches is checked again.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

from tests.support.checkout import PYPROJECT, ROOT, copy_checkout

MYPY = [sys.executable, "-m", "mypy"]
BAD_RETURN = '\n\ndef _cell_count() -> int:\n    return "many"\n'


def mypy_config() -> dict:
    return tomllib.loads(PYPROJECT.read_text())["tool"]["mypy"]


def ignored_modules() -> set[str]:
    return {
        m for o in mypy_config().get("overrides", []) if o.get("ignore_errors") for m in o["module"]
    }


def every_module() -> set[str]:
    """Every module of embank, from the files of the checkout (symlinked areas followed)."""
    names = set()
    for folder, _, files in os.walk(ROOT / "embank", followlinks=True):
        for name in files:
            if name.endswith(".py"):
                parts = (Path(folder) / name).relative_to(ROOT).with_suffix("").parts
                names.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def test_the_check_covers_the_whole_package():
    assert mypy_config()["packages"] == ["embank"]
    # the files a plain `mypy` from the root checks, as its own option parser finds them (a
    # folder without __init__.py is listed too, as a namespace package: its files count)
    listing = (
        "import json; from mypy.main import process_options; print(json.dumps(sorted("
        "s.module for s in process_options([])[0] if (s.path or '').endswith('.py'))))"
    )
    done = subprocess.run(
        [sys.executable, "-c", listing], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert set(json.loads(done.stdout)) == every_module()
    assert len(every_module()) > 150


def test_no_module_has_its_errors_ignored():
    """The baseline of modules owing fixes has ended: none is exempt from the check."""
    assert ignored_modules() == set()


def test_a_type_error_in_a_copy_of_the_checkout_fails_the_check(tmp_path):
    (tmp_path / "tree").mkdir()
    tree = copy_checkout(tmp_path / "tree")
    cache = tmp_path / "cache"
    if (ROOT / ".mypy_cache").is_dir():
        shutil.copytree(ROOT / ".mypy_cache", cache)
    command = [*MYPY, "--cache-dir", str(cache), "-p", "embank.terrain"]
    clean = subprocess.run(command, cwd=tree, capture_output=True, text=True, timeout=300)
    assert clean.returncode == 0, clean.stdout + clean.stderr
    frame = tree / "terrain" / "frame.py"
    frame.write_text(frame.read_text() + BAD_RETURN)
    broken = subprocess.run(command, cwd=tree, capture_output=True, text=True, timeout=300)
    assert broken.returncode == 1
    assert re.search(
        r'embank/terrain/frame\.py:\d+: error: Incompatible return value type \(got "str", '
        r'expected "int"\)',
        broken.stdout,
    ), broken.stdout
