"""A copy of the project and a fresh venv to `pip install` it into, as a user does.

The copy holds the files git tracks or would track, so a build neither writes build/ or
*.egg-info into the work tree nor sees files git ignores. The venv is made without a pip of
its own: this venv's pip installs into it (``pip --python``), a modern pip whose resolver is
several times faster than the one ``ensurepip`` bundles; the install is the same
non-editable PEP 517 build and dependency resolution.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def copy_project(dest: Path) -> Path:
    """The files git tracks or would track (untracked but not ignored), else all but caches;
    symlinks (embank/terrain -> ../terrain) stay links."""
    try:
        listed = subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=REPO,
            capture_output=True,
            check=True,
            timeout=60,
        ).stdout.split(b"\0")
    except (OSError, subprocess.CalledProcessError):
        ignore = shutil.ignore_patterns(".git", ".venv", "__pycache__", "build", "*.egg-info")
        shutil.copytree(REPO, dest, ignore=ignore, symlinks=True)
        return dest
    for name in filter(None, (raw.decode() for raw in listed)):
        source = REPO / name
        if source.is_symlink():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            (dest / name).symlink_to(os.readlink(source))
        elif source.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, dest / name)
    return dest


def fresh_venv(folder: Path) -> Path:
    """A new, empty venv (no pip, no setuptools) in folder: its python."""
    subprocess.run(
        [sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True, timeout=120
    )
    return folder / "bin" / "python"


def pip_install(python: Path, source: Path, *, cwd: Path) -> subprocess.CompletedProcess:
    """`pip install source` into the venv of python (no bytecode compiled ahead)."""
    return subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-compile"]
        + [str(source)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=900,
    )


def distributions(python: Path) -> set[str]:
    """The normalised names of the distributions installed in python's venv."""
    probe = (
        "import importlib.metadata as m; "
        "print('\\n'.join(d.metadata['Name'] for d in m.distributions()))"
    )
    done = subprocess.run(
        [str(python), "-c", probe], capture_output=True, text=True, check=True, cwd="/"
    )
    return {name.lower().replace("_", "-") for name in done.stdout.split()}
