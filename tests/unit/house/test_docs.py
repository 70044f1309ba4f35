"""The docs point at what exists: every link, every repository path and every module name.

The README, docs/*.md and bench/RESULTS.md name files (`terrain/parts.py`), modules
(`service.pipeline.progress.WORKED_PARTS`) and other docs; a file that moves leaves a stale
name behind, and these tests name it.
"""

from __future__ import annotations

import importlib
import re

import pytest

from tests.support.checkout import ROOT

DOCS = [ROOT / "README.md", ROOT / "bench" / "RESULTS.md", *sorted((ROOT / "docs").glob("*.md"))]
AREAS = ("terrain", "design", "fabrication", "schemas", "service", "bridge", "worker", "clients")
FOLDERS = (*AREAS, "experiments", "examples", "bench", "tests", "docs", "embank", "packaging")
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
CODE = re.compile(r"`([^`\n]+)`")
PATH = re.compile(rf"(?:{'|'.join(FOLDERS)})/[\w./-]*\.\w+")
MODULE = re.compile(rf"(?:embank|{'|'.join(AREAS)})(?:\.[A-Za-z_]\w*)+")
NOT_FILES = {"bench/NAME.py"}  # a pattern for any benchmark
NOT_MODULES = {"embank.origin_m", "embank.crs"}  # user strings of a Rhino file (docs/design.md)
PY_NAMES = {p.name for folder in FOLDERS for p in (ROOT / folder).rglob("*.py")}


def code_words(text: str) -> list[str]:
    return [w.strip(":;'\"") for span in CODE.findall(text) for w in re.split(r"[\s,()]+", span)]


def named_object(dotted: str) -> object | None:
    """The module or attribute a dotted name names (``design.x`` is ``embank.design.x``)."""
    parts = dotted.split(".")
    if parts[0] != "embank":
        parts.insert(0, "embank")
    for split in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for attr in parts[split:]:
            obj = getattr(obj, attr, None)
            if obj is None:
                return None
        return obj
    return None


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_link_of_a_doc_resolves(doc):
    targets = [t for t in LINK.findall(doc.read_text()) if not t.startswith(("http", "#"))]
    missing = [t for t in targets if not (doc.parent / t.split("#")[0]).exists()]
    assert missing == []


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_repository_path_a_doc_names_exists(doc):
    paths = {w for w in code_words(doc.read_text()) if PATH.fullmatch(w)} - NOT_FILES
    missing = sorted(p for p in paths if not (ROOT / p).exists() and not (doc.parent / p).exists())
    assert missing == []


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_file_name_a_doc_names_is_in_the_repository(doc):
    names = {w for w in code_words(doc.read_text()) if re.fullmatch(r"[\w-]+\.py", w)}
    assert sorted(names - PY_NAMES) == []


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_module_name_a_doc_names_imports(doc):
    names = {w for w in code_words(doc.read_text()) if MODULE.fullmatch(w)} - NOT_MODULES
    assert sorted(n for n in names if named_object(n) is None) == []


def test_the_readme_fits_in_200_lines():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 200
