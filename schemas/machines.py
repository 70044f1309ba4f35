"""Wire models of a site's machines (``/v1/sites/{site}/machines``)."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from embank.schemas.service import MAX_ID

MACHINE_NAME_PATTERN = r"^[a-z][a-z0-9_]{0,63}$"
# a ROS graph name: "/" then components of letters, digits and "_", starting with a letter
ROS_NAMESPACE_PATTERN = r"^(/[A-Za-z][A-Za-z0-9_]*)+$"
# a tf frame id (bridge/frames.py checks the same)
FRAME_ID_PATTERN = r"^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$"


class MachineCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str = Field(pattern=MACHINE_NAME_PATTERN, description="machine name, e.g. heap1")
    ros_namespace: str = Field(
        max_length=200,
        pattern=ROS_NAMESPACE_PATTERN,
        description="prefix of the machine's topics, e.g. /heap1",
    )
    ros_version: Literal[1, 2] = Field(default=1, description="message layout of its ROS graph")
    design_id: int = Field(ge=1, le=MAX_ID, description="the design this machine builds")
    frame_id: str = Field(
        default="map",
        max_length=200,
        pattern=FRAME_ID_PATTERN,
        description="tf frame of the maps, path and pose it gets and sends",
    )
    coordinates: Literal["local", "crs"] = Field(
        default="local",
        description="local: site coordinates less the site's local origin (the transform "
        "from the CRS frame is on /tf_static); crs: the site's CRS coordinates",
    )


class InputRefusal(BaseModel):
    """One message of the machine the service refused, before any work."""

    reason: str = Field(
        description="frame, layout, resolution, position, off_site, size, manifest, tile, "
        "survey (the map was refused when stored) or pose_rate (a pose coalesced away)"
    )
    detail: str = Field(description="what was wrong, and the limit")
    at: datetime


class MachineInput(BaseModel):
    """What this service process refused of the machine's maps, tiles and poses."""

    refused: dict[str, int] = Field(
        default_factory=dict, description="refused messages by reason since the service started"
    )
    last_refusal: InputRefusal | None = None


class MachinePublic(MachineCreate):
    id: int
    site: str
    topics: dict[str, str] = Field(
        description="this machine's topics by role: desired map, design line, excavator "
        "map, pose and progress (bridge/topics.py)"
    )
    input: MachineInput = Field(
        default_factory=MachineInput, description="its refused messages (docs/service.md)"
    )


class PoseCreate(BaseModel):
    """Where the machine stands now, as its own localisation says."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    x_m: float = Field(ge=-1e9, le=1e9, description="position east in site coordinates [m]")
    y_m: float = Field(ge=-1e9, le=1e9, description="position north in site coordinates [m]")
    heading_rad: float = Field(
        ge=-100.0, le=100.0, description="chassis heading [rad], 0 = east, counter-clockwise"
    )


class PoseHeld(BaseModel):
    """A pose over the machine's rate (machine_pose_hz): held, stored within store_within_s
    unless a newer pose replaces it."""

    machine: str
    held: Literal[True] = True
    store_within_s: float
    detail: str


class PosePublic(BaseModel):
    id: int
    machine: str
    design_id: int
    x_m: float
    y_m: float
    heading_rad: float = Field(description="the reported heading wrapped to (-pi, pi]")
    created_at: datetime


class DrivingPathPublic(BaseModel):
    """The path a machine drives to build a revision (fabrication.driving_path)."""

    design_id: int
    revision: int
    path_xy_m: list[list[float]] = Field(description="[x, y] vertices in site coordinates [m]")
    offset_m: float = Field(description="signed offset of the base line (> 0 left of it) [m]")
    base: Literal["design_line", "face_line"] = Field(
        description="the line the path is offset from: the design line, or for mesh plans "
        "the line along their faces"
    )
    length_m: float
    clearance_m: float = Field(description="kept from every footprint cell [m]")
    reach_max_m: float = Field(description="every worked cell lies this close to the path [m]")
