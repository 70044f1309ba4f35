"""The CPU work of one revision, done in one place: compute, stored form, progress, checks.

No database here: the pipeline reads the inputs before and stores the outcome after
(service.pipeline.revisions, store.insert_revision). ``revision_work`` runs where the engine computes.
An engine that computes in child processes (service.compute.processes) offers
``revision_work`` itself and runs all of it in one call there, so the maps cross the process
boundary once each way. (As two calls, compute and check report, original and current went
over twice, and desired came back and went over again.) Any other engine runs it here.

The stored form is what the revision row keeps: desired on the site's grid, packed as
float32, and the part layer as uint8. The check report is made from the float32 heights,
so the report made now and one made later from the row are the same
(service.pipeline.revision_checks). The desired map is packed in a thread while the progress and
the checks are made (zlib and sha256 release the GIL).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from embank.service.pipeline import revision_checks
from embank.service.pipeline.engine import CheckReport, DesignEngine
from embank.service.pipeline.progress import Progress, progress_of
from embank.service.storage.blobs import pack_array
from embank.terrain.elevation_map import ElevationMap

if TYPE_CHECKING:
    from embank.design.result import RevisionResult
    from embank.design.spec_fields import SpecDocument

# packs beside the progress and checks, of up to two revisions of this process at once
_PACKERS = ThreadPoolExecutor(max_workers=2, thread_name_prefix="embank-pack")


@dataclass(frozen=True, eq=False)
class RevisionWork:
    """A computed revision in its stored form, with its progress and its check report."""

    result: RevisionResult
    desired_packed: tuple[bytes, str]  # storage.blobs.pack_array of desired on the site's grid
    part_packed: tuple[bytes, str]  # the part layer's, uint8
    progress: Progress
    check_report: CheckReport | None  # None: the engine makes none, or they failed
    check_error: str | None  # why the checks failed (they are advisory)


def revision_work(
    engine: DesignEngine, spec_doc: SpecDocument, original: ElevationMap, current: ElevationMap
) -> RevisionWork:
    """The engine's revision of spec_doc on original, re-balanced on current, in its stored
    form, with its progress and checks. A domain error of the compute propagates."""
    in_child = getattr(engine, "revision_work", None)
    if in_child is not None:
        return in_child(spec_doc, original, current)
    return work_here(engine, spec_doc, original, current)


def work_here(
    engine: DesignEngine, spec_doc: SpecDocument, original: ElevationMap, current: ElevationMap
) -> RevisionWork:
    """revision_work in this process (a compute child calls it with its own engine)."""
    result = engine.compute(spec_doc, original, current)
    desired, part = stored_form(result, original)
    packing = _PACKERS.submit(pack_array, desired.z_m, "<f4")
    part_packed = pack_array(part, "u1")
    progress = progress_of(original, current, desired, part)
    report, error = revision_checks.report_of_result(
        engine, spec_doc, result, desired, part, original, current
    )
    return RevisionWork(result, packing.result(), part_packed, progress, report, error)


def stored_form(result: RevisionResult, site: ElevationMap) -> tuple[ElevationMap, np.ndarray]:
    """(desired, part) of a RevisionResult as the row keeps them, on the grid of `site`."""
    frame = site.frame
    desired = result.desired
    if not desired.frame.same_grid(frame):
        desired = desired.resampled_to(frame)
    part = np.asarray(result.part, dtype=np.uint8)
    if part.shape != frame.shape:  # an engine on another grid: its labels do not carry over
        part = np.zeros(frame.shape, dtype=np.uint8)  # all Part.OUTSIDE
    return desired, part
