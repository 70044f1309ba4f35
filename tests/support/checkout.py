"""The checkout as a tree of files: its areas, and a copy of it for tests that break a file."""

from __future__ import annotations

import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = ROOT / "pyproject.toml"
# shared/ beside the checkout (as CI lays it out), else the workplace's own
SHARED = ROOT.parent / "shared" if (ROOT.parent / "shared").is_dir() else Path("/work/shared")


def area_links(root: Path = ROOT) -> dict[str, Path]:
    """Each area's symlink in ``embank/`` -> the top-level folder it points to."""
    return {
        link.name: link.resolve()
        for link in sorted((root / "embank").iterdir())
        if link.is_symlink()
    }


def copy_checkout(target: Path, root: Path = ROOT) -> Path:
    """Copy pyproject.toml, ``embank/`` (its symlinks kept) and every area folder into target."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copy2(root / "pyproject.toml", target / "pyproject.toml")
    shutil.copytree(root / "embank", target / "embank", symlinks=True, ignore=ignore)
    for folder in area_links(root).values():
        shutil.copytree(folder, target / folder.name, symlinks=True, ignore=ignore)
    return target
