"""The design engine behind the service: parse specs, compute revisions, export and draw them.

``DesignEngine`` is the small Protocol the service calls; ``DesignPackageEngine`` adapts the
``design`` package (imported lazily at each call, so the service starts without it).
``Settings.design_engine`` names the class as ``module:attr``; tests name a stand-in.
"""

from __future__ import annotations

import importlib
import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from datetime import datetime
from typing import (
    TYPE_CHECKING,
    Any,
    Generic,
    Literal,
    NotRequired,
    Protocol,
    TypedDict,
    TypeVar,
    Unpack,
)

import numpy as np

from embank.terrain.elevation_map import ElevationMap

if TYPE_CHECKING:
    from embank.design.checks import DesignChecks
    from embank.design.result import RevisionResult
    from embank.design.spec_fields import SpecDocument


CACHED_SPECS = 8  # designs whose section models an engine keeps (its RevisionCache)
PictureKind = Literal["cutfill", "error", "section", "heights"]
CheckReport = dict[str, Any]  # the JSON report of design.checks (DesignChecks.report)
T = TypeVar("T")


class SpecSummary(TypedDict):
    """What a design shows besides its spec (schemas.service.DesignPublic)."""

    kind: str
    swell_factor: float
    max_slope_deg: float
    locked_parts: list[str]
    free_parts: list[str]


class PictureMaps(TypedDict):
    """The maps a picture of a revision draws (keyword arguments of DesignEngine.picture)."""

    original: ElevationMap
    desired: ElevationMap
    current: ElevationMap
    design_line_xy: np.ndarray
    part: NotRequired[np.ndarray | None]


class StoredRevision(TypedDict):
    """A stored revision as its design checks read it (keyword arguments of the checks)."""

    desired: ElevationMap
    part: np.ndarray
    design_line_xy: np.ndarray
    original: ElevationMap
    current: ElevationMap
    free_parameter: str
    free_value: float


class ComputeStopped(RuntimeError):
    """The service stopped while (or before) an engine computed: the job is given back
    without counting the attempt (the revision did not stop its worker)."""


class DesignEngine(Protocol):
    def parse(self, spec_doc: SpecDocument) -> SpecSummary:
        """The summary of a valid spec; raises a domain error (design.errors.SpecError)
        naming the field."""
        ...

    def compute(
        self,
        spec_doc: SpecDocument,
        original: ElevationMap,
        current: ElevationMap,
    ) -> RevisionResult:
        """A RevisionResult (docs/ARCHITECTURE.md); raises a domain error (service.errors.
        DOMAIN_ERRORS) when the design cannot be made. Safe to call from several threads.
        It makes no design checks: service.pipeline.revision_work makes them from the revision's
        stored form (service.pipeline.revision_checks), and a preview shows none."""
        ...

    def export(
        self,
        kind: str,
        desired: ElevationMap,
        part: np.ndarray | None,
        design_line_xy: np.ndarray,
        *,
        created_at: datetime | None = None,
        name: str = "desired",
        existing: ElevationMap | None = None,
        coordinates: str | None = None,
        origin_m: tuple[float, float, float] | None = None,
    ) -> bytes:
        """Bytes of a mesh (obj, stl, glb, ply, 3dm), COMPAS JSON (compas) or LandXML
        (landxml, dated created_at, with the existing ground) of the desired surface; name
        ("<site>-d<design>-r<n>") names its surfaces and objects; coordinates: "local" or
        "absolute" mesh vertices (design.exports.mesh_origin_m); origin_m: the site's local
        origin (default: design.georef's)."""
        ...

    def picture(self, kind: PictureKind, **maps: Unpack[PictureMaps]) -> bytes:
        """PNG bytes of a picture of the revision."""
        ...

    # The design checks: a stand-in engine may make none (callers look for these with getattr).
    def checks(
        self,
        fmt: Literal["json", "png"],
        spec_doc: SpecDocument,
        *,
        key: Hashable,
        **revision: Unpack[StoredRevision],
    ) -> CheckReport | bytes:
        """The design checks of a stored revision (design/checks.py): the JSON report or a
        PNG; key names the revision (its checks are made once)."""
        ...

    def check_report(
        self, spec_doc: SpecDocument, **revision: Unpack[StoredRevision]
    ) -> CheckReport:
        """The JSON report of the design checks of a revision (service.pipeline.revision_checks)."""
        ...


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
        self._checks: _Memo[DesignChecks] = _Memo(size=2)  # by revision: it never changes

    def parse(self, spec_doc: SpecDocument) -> SpecSummary:
        from embank.design.spec import parse_spec

        _refuse_server_paths(spec_doc)
        parse_spec(spec_doc)
        return spec_summary(spec_doc)

    def compute(
        self,
        spec_doc: SpecDocument,
        original: ElevationMap,
        current: ElevationMap,
    ) -> RevisionResult:
        from embank.design.revision import compute_revision

        # The checks are made from the stored form (service.pipeline.revision_work), not here.
        return compute_revision(spec_doc, original, current, cache=self._cache)

    def checks(
        self,
        fmt: Literal["json", "png"],
        spec_doc: SpecDocument,
        *,
        key: Hashable,
        **revision: Unpack[StoredRevision],
    ) -> CheckReport | bytes:
        from embank.design.pictures import checks_png

        result = self._checks.get(key, lambda: self._design_checks(spec_doc, revision))
        return result.report if fmt == "json" else checks_png(revision["desired"], result)

    def check_report(
        self, spec_doc: SpecDocument, **revision: Unpack[StoredRevision]
    ) -> CheckReport:
        return self._design_checks(spec_doc, revision).report

    def _design_checks(self, spec_doc: SpecDocument, revision: StoredRevision) -> DesignChecks:
        from embank.design.checks import design_checks
        from embank.design.result import RevisionResult, Volumes
        from embank.design.spec import parse_spec

        # the checks read no volumes
        unread = Volumes(cut_m3=math.nan, fill_m3=math.nan, swell_factor=math.nan)
        result = RevisionResult(
            revision["desired"],
            revision["part"],
            revision["design_line_xy"],
            unread,
            revision["free_parameter"],
            revision["free_value"],
            True,
            0.0,
        )
        current, original = revision["current"], revision["original"]
        built = None if current is original else current
        return design_checks(parse_spec(spec_doc), result, current=built, cache=self._cache)

    def export(
        self,
        kind: str,
        desired: ElevationMap,
        part: np.ndarray | None,
        design_line_xy: np.ndarray,
        *,
        created_at: datetime | None = None,
        name: str = "desired",
        existing: ElevationMap | None = None,
        coordinates: str | None = None,
        origin_m: tuple[float, float, float] | None = None,
    ) -> bytes:
        from embank.design import exports

        return exports.export_bytes(
            desired,
            kind,
            name=name,
            part=part,
            design_line_xy=design_line_xy,
            existing=existing,
            created=created_at,
            coordinates=coordinates,
            origin_m=origin_m,
        )

    def picture(self, kind: PictureKind, **maps: Unpack[PictureMaps]) -> bytes:
        from embank.design import pictures

        original, desired, current = maps["original"], maps["desired"], maps["current"]
        design_line_xy, part = maps["design_line_xy"], maps.get("part")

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
                part=part,
            )
        raise ValueError(f"picture kind must be cutfill, error, section or heights, got {kind!r}")


class _Memo(Generic[T]):
    """A small thread-safe LRU memo owned by the engine (no module-level cache)."""

    def __init__(self, *, size: int) -> None:
        self._size = size
        self._items: OrderedDict[Hashable, T] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable, make: Callable[[], T]) -> T:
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


def _error_png(
    current: ElevationMap,
    desired: ElevationMap,
    part: np.ndarray | None,
    design_line_xy: np.ndarray,
) -> bytes:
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


def _refuse_server_paths(spec_doc: SpecDocument) -> None:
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


def _mid_station_m(line_xy: np.ndarray) -> float:
    line = np.asarray(line_xy, dtype=float).reshape(-1, 2)
    if len(line) < 2:
        raise NotImplementedError("a section needs a design line of at least two points")
    return 0.5 * float(np.hypot(*np.diff(line, axis=0).T).sum())


def spec_summary(spec_doc: SpecDocument) -> SpecSummary:
    """What a design shows besides its spec: kind, swell factor, slope, locked and free parts.

    Read from the stored document without parsing it (a stand-in engine's spec is no design
    spec): a field left out, or not of its type, takes the default design.spec_fields declares
    for the spec's kind (an unknown kind: the default kind's).
    """
    from embank.design.spec_fields import DEFAULT_KIND, KINDS, default_of, is_number

    kind = str(spec_doc.get("kind", DEFAULT_KIND))
    declared = kind if kind in KINDS else DEFAULT_KIND

    def given(path: str, fits: Callable[[object], bool]) -> Any:
        group, key = path.split(".")
        holder = spec_doc.get(group)
        value = holder.get(key) if isinstance(holder, dict) else None
        return value if fits(value) else default_of(declared, path)

    locked = given("rebalance.locked_parts", lambda v: isinstance(v, list))
    free = given("balance.free_parameter", lambda v: isinstance(v, str))
    return {
        "kind": kind,
        "swell_factor": float(given("soil.swell_factor", is_number)),
        "max_slope_deg": float(given("soil.max_slope_deg", is_number)),
        "locked_parts": [str(part) for part in locked or ()],
        "free_parts": [] if free is None else [free],
    }
