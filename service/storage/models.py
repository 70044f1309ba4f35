"""ORM tables: sites, surveys, designs, revisions, jobs, events, tokens, idempotency keys.

The schema itself is created by the Alembic migrations in ``service/storage/migrations``; these
classes map the same tables (a test checks that both agree).
"""

from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
    false,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator

from embank.schemas.roles import Role

# BigInteger ids that are still INTEGER PRIMARY KEY (rowid) on SQLite.
Id = BigInteger().with_variant(Integer(), "sqlite")


def utcnow() -> datetime:
    return datetime.now(UTC)


def as_utc(moment: datetime) -> datetime:
    """A moment given at an edge (an upload's taken_at, a machine's stamp) in UTC; a naive one
    is read as UTC. What is stored goes through UtcDateTime, which refuses naive values."""
    return moment.replace(tzinfo=UTC) if moment.tzinfo is None else moment.astimezone(UTC)


class UtcDateTime(TypeDecorator[datetime]):
    """A moment, stored in UTC and read back as an aware UTC datetime on every database.

    SQLite keeps no zone (it gives back the naive wall time it was given) and PostgreSQL
    answers in the connection's time zone: both come back in UTC here, so no reader fixes
    them up. A naive datetime is refused rather than guessed: its zone is not known.
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"datetime {value.isoformat()} has no time zone; give it one (UTC)")
        return value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class Base(DeclarativeBase):
    type_annotation_map = {datetime: UtcDateTime()}


class Token(Base):
    __tablename__ = "tokens"
    id: Mapped[int] = mapped_column(Id, primary_key=True)
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[Role] = mapped_column(String(16))
    sites: Mapped[list] = mapped_column(JSON)
    label: Mapped[str] = mapped_column(String(200), default="")
    revoked: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Site(Base):
    __tablename__ = "sites"
    id: Mapped[int] = mapped_column(Id, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    origin_x_m: Mapped[float] = mapped_column(Float)
    origin_y_m: Mapped[float] = mapped_column(Float)
    resolution_m: Mapped[float] = mapped_column(Float)
    rows: Mapped[int] = mapped_column(Integer)
    cols: Mapped[int] = mapped_column(Integer)
    crs: Mapped[str | None] = mapped_column(Text, nullable=True)
    description: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    # the local origin (design.georef), all three or none: None is the default, the grid's
    # lower-left corner in whole metres (store.site_local_origin_m); before migration 0010 none
    local_origin_x_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    local_origin_y_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    local_origin_z_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    # a survey's heights lie within the site's known heights +/- this (terrain.plausibility);
    # None: settings.height_margin_m (migration 0011)
    height_margin_m: Mapped[float | None] = mapped_column(Float, nullable=True)


class Survey(Base):
    __tablename__ = "surveys"
    id: Mapped[int] = mapped_column(Id, primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id"), index=True)
    source: Mapped[str] = mapped_column(String(16))
    taken_at: Mapped[datetime] = mapped_column()
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    input_format: Mapped[str] = mapped_column(String(16))
    reprojected_from: Mapped[str | None] = mapped_column(Text, nullable=True)
    valid_share: Mapped[float] = mapped_column(Float)
    z_zlib: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
    z_sha256: Mapped[str] = mapped_column(String(64))
    # the site's fused state after this survey (service.pipeline.site_state); None before migration 0003
    state_zlib: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True, deferred=True)
    state_sha256: Mapped[str | None] = mapped_column(String(64), nullable=True)
    provenance_zlib: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True, deferred=True)
    provenance_sha256: Mapped[str | None] = mapped_column(String(64), nullable=True)
    replaces_reference: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    overlap_share: Mapped[float | None] = mapped_column(Float, nullable=True)
    median_abs_dz_m: Mapped[float | None] = mapped_column(Float, nullable=True)


class Design(Base):
    __tablename__ = "designs"
    id: Mapped[int] = mapped_column(Id, primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    spec: Mapped[dict] = mapped_column(JSON)
    state: Mapped[str] = mapped_column(String(16), default="active")
    original_survey_id: Mapped[int | None] = mapped_column(ForeignKey("surveys.id"), nullable=True)
    last_number: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Revision(Base):
    __tablename__ = "revisions"
    __table_args__ = (UniqueConstraint("design_id", "number", name="uq_revisions_design_number"),)
    id: Mapped[int] = mapped_column(Id, primary_key=True)
    design_id: Mapped[int] = mapped_column(ForeignKey("designs.id"), index=True)
    number: Mapped[int] = mapped_column(Integer)
    cause: Mapped[str] = mapped_column(String(16))
    survey_id: Mapped[int | None] = mapped_column(ForeignKey("surveys.id"), nullable=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    desired_zlib: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
    desired_sha256: Mapped[str] = mapped_column(String(64))
    part_zlib: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
    part_sha256: Mapped[str] = mapped_column(String(64))
    design_line: Mapped[list] = mapped_column(JSON)
    volumes: Mapped[dict] = mapped_column(JSON)
    free_parameter: Mapped[str] = mapped_column(String(100))
    free_value: Mapped[float] = mapped_column(Float)
    balanced: Mapped[bool] = mapped_column(Boolean)
    imbalance_m3: Mapped[float] = mapped_column(Float)
    mean_error_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    p95_abs_error_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    mean_error_by_part_m: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    moved_share: Mapped[float | None] = mapped_column(Float, nullable=True)
    spec: Mapped[dict | None] = mapped_column(JSON, nullable=True)  # what it was computed with
    # the design-check report (design.checks), made with the revision; NULL before 0006
    checks: Mapped[dict | None] = mapped_column(JSON, nullable=True, deferred=True)


CHECKS_CAUSE = "checks"  # the cause of a job that makes the design checks of a stored revision


class Job(Base):
    __tablename__ = "jobs"
    id: Mapped[int] = mapped_column(Id, primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id"))
    design_id: Mapped[int] = mapped_column(ForeignKey("designs.id"), index=True)
    survey_id: Mapped[int] = mapped_column(ForeignKey("surveys.id"))
    state: Mapped[str] = mapped_column(String(16), default="pending", index=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    cause: Mapped[str] = mapped_column(String(16), default="survey", server_default="survey")
    lease_owner: Mapped[str | None] = mapped_column(String(100), nullable=True)
    lease_until: Mapped[datetime | None] = mapped_column(nullable=True)
    spec: Mapped[dict | None] = mapped_column(JSON, nullable=True)  # a spec change to revise with
    # the number of the revision a "checks" job checks (0008); NULL for a revision job
    number: Mapped[int | None] = mapped_column(Integer, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(nullable=True)


class Event(Base):
    __tablename__ = "events"
    id: Mapped[int] = mapped_column(Id, primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id"), index=True)
    kind: Mapped[str] = mapped_column(String(32))
    payload: Mapped[dict] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class IdempotencyKey(Base):
    __tablename__ = "idempotency_keys"
    __table_args__ = (UniqueConstraint("site_id", "key", name="uq_idempotency_site_key"),)
    id: Mapped[int] = mapped_column(Id, primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id"))
    key: Mapped[str] = mapped_column(String(200))
    request_sha256: Mapped[str] = mapped_column(String(64))
    survey_id: Mapped[int] = mapped_column(ForeignKey("surveys.id"))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Machine(Base):
    """A machine of a site: its ROS namespace and version, and the design it builds."""

    __tablename__ = "machines"
    __table_args__ = (
        UniqueConstraint("site_id", "name", name="uq_machines_site_name"),
        UniqueConstraint("ros_namespace", name="uq_machines_ros_namespace"),
    )
    id: Mapped[int] = mapped_column(Id, primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id"), index=True)
    name: Mapped[str] = mapped_column(String(64))
    ros_namespace: Mapped[str] = mapped_column(String(200))
    ros_version: Mapped[int] = mapped_column(Integer)
    design_id: Mapped[int] = mapped_column(ForeignKey("designs.id"))
    # the tf frame of its maps, path and pose, and whether they are local or in the CRS
    frame_id: Mapped[str] = mapped_column(String(200), default="map", server_default="map")
    coordinates: Mapped[str] = mapped_column(String(8), default="local", server_default="local")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class MachineSurvey(Base):
    """Which machine sent a survey (source "excavator") over ROS."""

    __tablename__ = "machine_surveys"
    survey_id: Mapped[int] = mapped_column(ForeignKey("surveys.id"), primary_key=True)
    machine_id: Mapped[int] = mapped_column(ForeignKey("machines.id"), index=True)


class MachinePose(Base):
    """Where a machine reported it stood: position [m] and heading [rad] (ENU, x east)."""

    __tablename__ = "machine_poses"
    id: Mapped[int] = mapped_column(Id, primary_key=True)
    machine_id: Mapped[int] = mapped_column(ForeignKey("machines.id"), index=True)
    x_m: Mapped[float] = mapped_column(Float)
    y_m: Mapped[float] = mapped_column(Float)
    heading_rad: Mapped[float] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
