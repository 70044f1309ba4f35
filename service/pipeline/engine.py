"""The design engine behind the service: parse specs, compute revisions, export and draw them.

``DesignEngine`` is the small Protocol the service calls; ``DesignPackageEngine`` adapts the
``design`` package (imported lazily at each call, so the service starts without it).
``Settings.design_engine`` names the class as ``module:attr``; tests name a stand-in.
"""

from __future__ import annotations

import importlib
import threading
from collections import OrderedDict
from typing import TYPE_CHECKING, Protocol

import numpy as np

from embank.terrain.elevation_map import ElevationMap

if TYPE_CHECKING:
    from embank.design.result import RevisionResult


CACHED_SPECS = 8  # designs whose section models an engine keeps (its RevisionCache)


class ComputeStopped(RuntimeError):
    """The service stopped while (or before) an engine computed: the job is given back
    without counting the attempt (the revision did not stop its worker)."""


class DesignEngine(Protocol):
    def parse(self, spec_doc: dict) -> dict:
        """A summary of a valid spec ({kind, swell_factor, ...}); raises a domain error
        (design.errors.SpecError) naming the field."""

    def compute(
        self,
        spec_doc: dict,
        original: ElevationMap,
        current: ElevationMap,
    ) -> RevisionResult:
        """A RevisionResult (docs/ARCHITECTURE.md); raises a domain error (service.errors.
        DOMAIN_ERRORS) when the design cannot be made. Safe to call from several threads.
        It makes no design checks: service.pipeline.revision_work makes them from the revision's
        stored form (service.pipeline.revision_checks), and a preview shows none."""

    def export(
        self, kind: str, desired: ElevationMap, part, design_line_xy, *, created_at=None
    ) -> bytes:
        """Bytes of a mesh (obj, stl, glb, ply, 3dm), COMPAS JSON (compas) or LandXML
        (landxml, dated created_at) of the desired surface."""

    def picture(self, kind: str, **maps) -> bytes:
        """PNG bytes of a picture kind (cutfill, error, section, heights)."""

    def checks(self, fmt: str, spec_doc: dict, *, key, **revision) -> dict | bytes:
        """The design checks of a stored revision (design/checks.py): the JSON report or a PNG."""

    def check_report(self, spec_doc: dict, **revision) -> dict:
        """The JSON report of the design checks of a revision (service.pipeline.revision_checks)."""


def load_engine(path: str) -> DesignEngine:
    """The engine named by 'module:attr' (a class or a factory taking no arguments)."""
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise ValueError(f"design_engine must be 'module:attr', got {path!r}")
    return getattr(importlib.import_module(module_name), attr)()


class DesignPackageEngine:
    """The real engine: design.spec, design.revision, design.exports, design.pictures.

    The engine owns the RevisionCache it passes to compute_revision (section models of the
    last designs), so later surveys of a design reuse its model; computes of several
    threads run at once (the cache is safe for threads, compute_revision is pure).
    """

    def __init__(self) -> None:
        from embank.design.revision_cache import RevisionCache

        self._cache = RevisionCache(capacity=CACHED_SPECS)
        self._checks = _Memo(size=2)  # DesignChecks by revision: a revision never changes

    def parse(self, spec_doc: dict) -> dict:
        from embank.design.spec import parse_spec

        _refuse_server_paths(spec_doc)
        parse_spec(spec_doc)
        return spec_summary(spec_doc)

    def compute(
        self,
        spec_doc: dict,
        original: ElevationMap,
        current: ElevationMap,
    ) -> RevisionResult:
        from embank.design.revision import compute_revision

        # The checks are made from the stored form (service.pipeline.revision_work), not here.
        return compute_revision(spec_doc, original, current, cache=self._cache)

    def checks(self, fmt: str, spec_doc: dict, *, key, **revision) -> dict | bytes:
        from embank.design.pictures import checks_png

        result = self._checks.get(key, lambda: self._design_checks(spec_doc, **revision))
        return result.report if fmt == "json" else checks_png(revision["desired"], result)

    def check_report(self, spec_doc: dict, **revision) -> dict:
        return self._design_checks(spec_doc, **revision).report

    def _design_checks(
        self,
        spec_doc: dict,
        *,
        desired,
        part,
        design_line_xy,
        original,
        current,
        free_parameter: str,
        free_value: float,
    ):
        from embank.design.checks import design_checks
        from embank.design.result import RevisionResult
        from embank.design.spec import parse_spec

        revision = RevisionResult(
            desired, part, design_line_xy, {}, free_parameter, free_value, True, 0.0
        )
        built = None if current is original else current
        return design_checks(parse_spec(spec_doc), revision, current=built, cache=self._cache)

    def export(
        self, kind: str, desired: ElevationMap, part, design_line_xy, *, created_at=None
    ) -> bytes:
        from embank.design import exports

        return exports.export_bytes(
            desired, kind, part=part, design_line_xy=design_line_xy, created=created_at
        )

    def picture(self, kind: str, *, original, desired, current, design_line_xy, part=None) -> bytes:
        from embank.design import pictures

        if kind == "cutfill":
            return pictures.plan_png(original, desired, design_line_xy=design_line_xy)
        if kind == "heights":
            return pictures.height_png(desired, design_line_xy=design_line_xy)
        if kind == "error":
            return _error_png(current, desired, part, design_line_xy)
        if kind == "section":
            return pictures.section_png(
                original,
                desired,
                design_line_xy,
                station_m=_mid_station_m(design_line_xy),
                current=current,
            )
        raise ValueError(f"picture kind must be cutfill, error, section or heights, got {kind!r}")


class _Memo:
    """A small thread-safe LRU memo owned by the engine (no module-level cache)."""

    def __init__(self, *, size: int) -> None:
        self._size = size
        self._items: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key, make):
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        value = make()  # outside the lock: two threads may both make it, both equal
        with self._lock:
            self._items[key] = value
            while len(self._items) > self._size:
                self._items.popitem(last=False)
        return value


def _error_png(current, desired, part, design_line_xy) -> bytes:
    """The survey's error along the desired normal over the design's footprint, paper colours."""
    from embank.fabrication.pictures import error_plan_png_bytes
    from embank.terrain.metrics import mean_abs_error_m, normal_error_m

    shape = desired.frame.shape
    footprint = np.asarray(part) > 0 if part is not None else np.ones(shape, dtype=bool)
    error_m = normal_error_m(current, desired)
    mean_m = mean_abs_error_m(current, desired, mask=footprint)
    title = f"error of the survey against the design: mean {mean_m:.3f} m over the footprint"
    return error_plan_png_bytes(
        error_m, desired.frame, mask=footprint, design_line_xy=design_line_xy, title=title
    )


def _refuse_server_paths(spec_doc: dict) -> None:
    """Mesh plans come inline over the API: a "path" would read a file of the server."""
    from embank.design.errors import SpecError

    plans = spec_doc.get("plans") if isinstance(spec_doc, dict) else None
    for i, plan in enumerate(plans if isinstance(plans, list) else []):
        if isinstance(plan, dict) and "path" in plan:
            raise SpecError(
                f"plans[{i}].path",
                ": the service reads no files of its own; send the mesh inline "
                "as vertices [[x, y, z], ...] and faces [[i, j, k], ...]",
            )


def _mid_station_m(line_xy) -> float:
    import numpy as np

    line = np.asarray(line_xy, dtype=float).reshape(-1, 2)
    if len(line) < 2:
        raise NotImplementedError("a section needs a design line of at least two points")
    return 0.5 * float(np.hypot(*np.diff(line, axis=0).T).sum())


def spec_summary(spec_doc: dict) -> dict:
    """What a design shows besides its spec: kind, swell factor, slope, locked and free parts.

    Read from the spec document as design.spec defines it (soil.*, rebalance.locked_parts,
    balance.free_parameter), with design.spec's defaults where a field is left out.
    """
    soil = spec_doc.get("soil") if isinstance(spec_doc.get("soil"), dict) else {}
    rebalance = spec_doc.get("rebalance") if isinstance(spec_doc.get("rebalance"), dict) else {}
    balance = spec_doc.get("balance") if isinstance(spec_doc.get("balance"), dict) else {}
    kind = str(spec_doc.get("kind", "embankment"))
    locked = rebalance.get("locked_parts", ["swale", "front_face"] if kind == "embankment" else [])
    free = balance.get("free_parameter", "crest.height_m" if kind == "embankment" else None)
    return {
        "kind": kind,
        "swell_factor": _number_or(soil.get("swell_factor"), 1.05),
        "max_slope_deg": _number_or(soil.get("max_slope_deg"), 45.0),
        "locked_parts": [str(p) for p in locked] if isinstance(locked, list) else [],
        "free_parts": [] if free is None else [str(free)],
    }


def _number_or(value, default: float) -> float:
    return (
        float(value) if isinstance(value, int | float) and not isinstance(value, bool) else default
    )
