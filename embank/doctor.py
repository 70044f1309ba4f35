"""Where this installation's code comes from: ``embank doctor`` and ``embank --version``.

Every area (terrain, design, service, ...) is a subpackage of ``embank``. In a checkout,
``embank/terrain`` is a symlink to the top-level ``terrain/`` folder, so an area's files
lie in the same checkout as ``embank/`` itself. A venv installed from one clone and used
in another imports the first clone's code: that is what the warnings here are for.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from pathlib import Path

import embank


@dataclass(frozen=True)
class AreaOrigin:
    """Where one area was imported from: ``folder`` as Python sees it, ``real`` resolved."""

    name: str
    folder: Path
    real: Path


def area_names() -> list[str]:
    """The subpackages of ``embank``: every area, found in the package, never listed."""
    return sorted(m.name for m in pkgutil.iter_modules(embank.__path__) if m.ispkg)


def area_origins() -> list[AreaOrigin]:
    origins = []
    for name in area_names():
        module = importlib.import_module(f"embank.{name}")
        folder = Path(module.__file__ or "").parent
        origins.append(AreaOrigin(name, folder, folder.resolve()))
    return origins


def package_root() -> Path:
    """The folder that holds ``embank/``: a checkout's root, or site-packages."""
    return Path(embank.__file__ or "").resolve().parent.parent


def checkout_of(folder: Path) -> Path | None:
    """The embank checkout that holds ``folder`` (a parent with pyproject.toml and embank/)."""
    for candidate in (folder, *folder.parents):
        if (candidate / "pyproject.toml").is_file() and (candidate / "embank").is_dir():
            text = (candidate / "pyproject.toml").read_text(errors="replace")
            if 'name = "embank"' in text:
                return candidate.resolve()
    return None


def warnings(origins: list[AreaOrigin], *, cwd: Path) -> list[str]:
    """One sentence per problem: areas from several folders, or code from another clone."""
    found = []
    root = package_root()
    for origin in origins:
        if origin.real.parent != root:
            found.append(
                f"embank.{origin.name} comes from {origin.real}, outside {root}, "
                "where embank itself comes from"
            )
    here = checkout_of(cwd.resolve())
    if here is not None and here != root and (root / "pyproject.toml").is_file():
        found.append(
            f"you are in the checkout {here}, but embank is imported from {root}: "
            f"reinstall here (make -C {here} test creates its own .venv)"
        )
    return found


def report(*, cwd: Path | None = None) -> tuple[str, int]:
    """The doctor's text and its exit code (0, or 1 when there is a warning)."""
    origins = area_origins()
    lines = [f"embank {embank.__version__} from {package_root()}"]
    width = max(len(o.name) for o in origins)
    for origin in origins:
        lines.append(f"  embank.{origin.name:<{width}}  {origin.real}")
    problems = warnings(origins, cwd=cwd or Path.cwd())
    lines += [f"warning: {p}" for p in problems]
    return "\n".join(lines), 1 if problems else 0
