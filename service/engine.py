"""The design engine behind the service: parse specs, compute revisions, export and draw them.

``DesignEngine`` is the small Protocol the service calls; ``DesignPackageEngine`` adapts the
``design`` package (imported lazily at each call, so the service starts without it).
``Settings.design_engine`` names the class as ``module:attr``; tests name a stand-in.
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol

from terrain.elevation_map import ElevationMap


class DesignEngine(Protocol):
    def parse(self, spec_doc: dict) -> dict:
        """A summary of a valid spec ({kind, swell_factor, ...}); raises ValueError naming the field."""

    def compute(self, spec_doc: dict, original: ElevationMap, current: ElevationMap) -> Any:
        """A RevisionResult (docs/ARCHITECTURE.md); raises ValueError when the design cannot be made."""

    def export(self, kind: str, desired: ElevationMap, part, design_line_xy) -> bytes:
        """Bytes of a mesh (obj, stl, glb) or LandXML (landxml) of the desired surface."""

    def picture(self, kind: str, **maps) -> bytes:
        """PNG bytes of a picture kind (cutfill, error, section)."""


def load_engine(path: str) -> DesignEngine:
    """The engine named by 'module:attr' (a class or a factory taking no arguments)."""
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise ValueError(f"design_engine must be 'module:attr', got {path!r}")
    return getattr(importlib.import_module(module_name), attr)()


SUMMARY_KEYS = ("swell_factor", "max_slope_deg", "locked_parts", "free_parts")


class DesignPackageEngine:
    """The real engine: design.spec, design.revision, design.exports, design.pictures."""

    def parse(self, spec_doc: dict) -> dict:
        from design.spec import parse_spec

        spec = parse_spec(spec_doc)
        return spec_summary(spec_doc, spec)

    def compute(self, spec_doc: dict, original: ElevationMap, current: ElevationMap) -> Any:
        from design.revision import compute_revision

        return compute_revision(spec_doc, original, current)

    def export(self, kind: str, desired: ElevationMap, part, design_line_xy) -> bytes:
        from design import exports

        return exports.export_bytes(kind, desired, part=part, design_line_xy=design_line_xy)

    def picture(self, kind: str, **maps) -> bytes:
        from design import pictures

        return pictures.picture_png(kind, **maps)


def spec_summary(spec_doc: dict, spec: Any = None) -> dict:
    """What a design shows besides its spec: kind, swell factor, slope, locked and free parts."""
    out: dict[str, Any] = {"kind": str(spec_doc.get("kind", "parametric"))}
    for key in SUMMARY_KEYS:
        value = getattr(spec, key, None) if spec is not None else None
        out[key] = value if value is not None else spec_doc.get(key)
    for key in ("locked_parts", "free_parts"):
        out[key] = [str(getattr(p, "key", p)) for p in (out[key] or [])]
    for key in ("swell_factor", "max_slope_deg"):
        out[key] = float(out[key]) if isinstance(out[key], int | float) else None
    return out
