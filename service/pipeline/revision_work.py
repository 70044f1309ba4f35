"""The CPU work of one revision, done in one place: compute, stored form, progress.

No database here: the pipeline reads the inputs before and stores the outcome after
(service.pipeline.revisions, store.insert_revision). ``revision_work`` runs where the engine computes.
An engine that computes in child processes (service.compute.processes) offers
``revision_work`` itself and runs all of it in one call there, so the maps cross the process
boundary once each way. Any other engine runs it here.

The stored form is what the revision row keeps: desired on the site's grid, packed as
float32, and the part layer as uint8. The design checks are not made here: they follow the
stored revision as a job of their own, from its row (service.pipeline.revision_checks), so
the machine gets the map without waiting for them. The desired map is packed in a thread
while the progress is made (zlib and sha256 release the GIL).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from embank.service.pipeline.engine import DesignEngine
from embank.service.pipeline.progress import Progress, progress_of
from embank.service.storage.blobs import pack_array
from embank.terrain.elevation_map import ElevationMap

if TYPE_CHECKING:
    from embank.design.result import RevisionResult
    from embank.design.spec_fields import SpecDocument

# packs beside the progress, of up to two revisions of this process at once
_PACKERS = ThreadPoolExecutor(max_workers=2, thread_name_prefix="embank-pack")


@dataclass(frozen=True, eq=False)
class RevisionWork:
    """A computed revision in its stored form, with its progress."""

    result: RevisionResult
    desired_packed: tuple[bytes, str]  # storage.blobs.pack_array of desired on the site's grid
    part_packed: tuple[bytes, str]  # the part layer's, uint8
    progress: Progress


def revision_work(
    engine: DesignEngine, spec_doc: SpecDocument, original: ElevationMap, current: ElevationMap
) -> RevisionWork:
    """The engine's revision of spec_doc on original, re-balanced on current, in its stored
    form, with its progress. A domain error of the compute propagates."""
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
    return RevisionWork(result, packing.result(), part_packed, progress)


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
