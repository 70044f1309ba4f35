"""Compensations: what a request that commits in steps removes when it fails after a step.

Every writing request commits once, its answer built before the commit, except the two use
cases whose revision is computed between commits, outside any write transaction
(service.pipeline.revisions): a new design (the design and its claimed revision-1 job first, so that
a kill during the compute is redone by a worker) and a spec change (its job, then the
revision). When one of them fails unexpectedly (a 500) after its first commit, the function
here removes, in one transaction, every row the request wrote, so the database is as it was
before the request. A row a concurrent request has built on since (a later revision of the
design) is left, with an error in the log: removing it would undo another request's work.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from embank.service.storage import models, store
from embank.service.storage.db import Database

if TYPE_CHECKING:
    from embank.design.spec_fields import SpecDocument

log = logging.getLogger("embank.service.pipeline.undo")


def remove_new_design(db: Database, design_id: int) -> None:
    """Delete a design this request created, with its jobs, revisions and events."""
    with db.write() as session:
        design = session.get(models.Design, design_id)
        if design is None:  # its revision 1 was refused: removed already
            return
        machine = session.execute(
            select(models.Machine.id).where(models.Machine.design_id == design_id).limit(1)
        ).first()
        if machine is not None:
            log.error("design %s is built by a machine since; it is kept", design_id)
            return
        _delete_events(session, design.site_id, lambda p: p.get("design_id") == design_id)
        session.execute(delete(models.Revision).where(models.Revision.design_id == design_id))
        session.execute(delete(models.Job).where(models.Job.design_id == design_id))
        session.delete(design)
    log.warning("design %s removed: the request that created it failed", design_id)


def undo_spec_change(
    db: Database, design_id: int, job_id: int, *, old_spec: SpecDocument, number: int | None
) -> None:
    """Delete a spec change's job and, when it made revision `number`, that revision and its
    events, the design's spec and number set back; a later revision keeps them."""
    with db.write() as session:
        design = store.lock_design(session, design_id)
        job = session.get(models.Job, job_id)
        if job is not None:
            session.delete(job)
        if number is None:
            return
        if design.last_number != number:
            log.error(
                "design %s has revision %s since spec revision %s: the spec change stays",
                design_id,
                design.last_number,
                number,
            )
            return
        _delete_events(
            session,
            design.site_id,
            lambda p: p.get("design_id") == design_id and p.get("number") == number,
        )
        session.execute(
            delete(models.Revision).where(
                models.Revision.design_id == design_id, models.Revision.number == number
            )
        )
        design.last_number = number - 1
        design.spec = old_spec
    log.warning("spec revision %s of design %s removed: its request failed", number, design_id)


def _delete_events(
    session: Session, site_id: int, matches: Callable[[dict[str, object]], bool]
) -> None:
    """Delete the site's events whose payload matches (read in Python: JSON differs by
    database; the site lock orders it with the inserts)."""
    from embank.service.storage.events import lock_site

    lock_site(session, site_id)
    rows = session.execute(
        select(models.Event.id, models.Event.payload).where(models.Event.site_id == site_id)
    ).all()
    ids = [row.id for row in rows if isinstance(row.payload, dict) and matches(row.payload)]
    if ids:
        session.execute(delete(models.Event).where(models.Event.id.in_(ids)))
