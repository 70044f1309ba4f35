"""The type check of ``make test``: plain ``mypy`` from the root covers all of embank.

The coverage is read from pyproject's ``[tool.mypy]``, and the modules mypy reads are
compared with every module of the package; a type error in a copy of the checkout fails.
"""

from __future__ import annotations

import os
import re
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
    done = subprocess.run(
        [*MYPY, "--no-incremental", "--verbose", "--no-error-summary", "-p", "embank.worker"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    read = set(re.findall(r"Parsing \S+ \((embank\.worker[\w.]*)\)", done.stderr))
    assert read == {m for m in every_module() if m.startswith("embank.worker")}
    assert len(every_module()) > 150


def test_no_module_has_its_errors_ignored():
    """The baseline of modules owing fixes has ended: none is exempt from the check."""
    assert ignored_modules() == set()


def test_a_type_error_in_a_copy_of_the_checkout_fails_the_check(tmp_path):
    tree = copy_checkout(tmp_path)
    command = [*MYPY, "--no-incremental", "-p", "embank.terrain"]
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
