"""The dependency rule of docs/ARCHITECTURE.md, checked on the checkout itself.

``lint-imports`` runs plainly from the repository's root (embank/'s symlinks make the
checkout the package tree); a cycle search runs over every module, imports inside
functions included. The tests that break a file do it in a copy of the checkout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from tests.support.checkout import ROOT, copy_checkout

LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def lint_imports(tree: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


CYCLES = """
import json
import grimp
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

graph = grimp.build_graph("embank", cache_dir=None)
modules = sorted(graph.modules)
index = {name: i for i, name in enumerate(modules)}
edges = [(index[m], index[d]) for m in modules for d in graph.find_modules_directly_imported_by(m)]
rows, cols = np.array(edges).T
adjacency = coo_matrix((np.ones(len(edges)), (rows, cols)), shape=(len(modules),) * 2)
count, label = connected_components(adjacency, directed=True, connection="strong")
groups = [np.flatnonzero(label == k) for k in range(count)]
print(json.dumps([sorted(modules[i] for i in g) for g in groups if len(g) > 1]))
"""


def import_cycles(tree: Path) -> list[list[str]]:
    """Groups of embank modules that import each other in a circle (strongly connected),
    found by a fresh interpreter that imports embank from ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run(
        [sys.executable, "-c", CYCLES],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_the_checkout_keeps_every_contract():
    done = lint_imports(ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "0 broken" in done.stdout


def test_no_module_imports_itself_through_a_circle():
    assert import_cycles(ROOT) == []


def test_a_core_module_importing_the_service_breaks_the_layers(tmp_path):
    tree = copy_checkout(tmp_path)
    frame = tree / "terrain" / "frame.py"
    frame.write_text(
        frame.read_text() + "\n\ndef _late():\n    from embank.service.http import app\n"
    )
    done = lint_imports(tree)
    assert done.returncode != 0
    assert "embank.terrain.frame -> embank.service.http.app" in done.stdout


def test_a_lazy_import_back_into_a_package_is_a_cycle(tmp_path):
    tree = copy_checkout(tmp_path)
    volumes = tree / "terrain" / "volumes.py"
    volumes.write_text(
        volumes.read_text() + "\n\ndef _late():\n    from embank.terrain import holes\n"
    )
    holes = tree / "terrain" / "holes.py"
    holes.write_text(
        holes.read_text() + "\n\ndef _later():\n    from embank.terrain import volumes\n"
    )
    assert ["embank.terrain.holes", "embank.terrain.volumes"] in import_cycles(tree)
