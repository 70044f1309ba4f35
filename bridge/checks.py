"""What a machine may send: each map, tile manifest, tile and pose checked before any work.

A machine's messages come from outside, like an HTTP upload, so each is checked against its
link's ``MachineLimits`` before anything is decoded or allocated: its frame, its layout, its
resolution (finite, > 0, the site's), its position (finite, on the site), its size (cells
within the excavator role's ``max_cells``) and, for a tiled map, the manifest's bounds (tile
count, frame cells, bytes) and each tile against its block. A refused message raises
``InputRefused`` naming one of ``REASONS``; the link records it in a ``RefusalTally``, which
the machine's status, /readyz and /metrics read.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, Literal, TypeGuard, get_args

from embank.bridge.errors import InputRefused
from embank.fabrication.machine import Pose2
from embank.terrain.frame import MapFrame

Reason = Literal[
    "frame",  # header.frame_id is not the machine's frame
    "layout",  # layers, layout dims or data lengths that do not make a grid
    "resolution",  # not finite, not > 0, or not the site's
    "position",  # a pose or map position that is not finite, or a rotated map
    "off_site",  # a map window or pose outside the site (and its margin)
    "size",  # more cells than the role's max_cells
    "manifest",  # a tile manifest out of its bounds (tiles, bytes) or malformed
    "tile",  # a tile that does not fit its manifest's block
    "survey",  # a map the service refused when storing it (implausible heights, ...)
    "pose_rate",  # a pose coalesced away: more than the machine's poses per second
]
REASONS: tuple[Reason, ...] = get_args(Reason)
# A machine farther off its site than its arm's geometric reach (8.5 m, FACTS) cannot work
# it: a map or pose beyond this margin around the site's grid is refused.
SITE_MARGIN_M = 10.0
MAX_LAYERS = 8
MAX_TILES = 1024  # a 16 M-cell map in 1024 tiles is 16 k cells (~180 kB) a tile
MAX_MANIFEST_BYTES = 64 * 1024  # 1024 blocks of 4 integers and the frame, with room


def refuse(reason: Reason, detail: str) -> InputRefused:
    return InputRefused(reason, detail)


@dataclass(frozen=True)
class Box:
    """An axis-aligned rectangle [x0, x1] x [y0, y1] in [m]."""

    x0: float
    y0: float
    x1: float
    y1: float

    def grown(self, margin_m: float) -> Box:
        return Box(self.x0 - margin_m, self.y0 - margin_m, self.x1 + margin_m, self.y1 + margin_m)

    def holds(self, other: Box) -> bool:
        return (
            self.x0 <= other.x0
            and other.x1 <= self.x1
            and self.y0 <= other.y0
            and other.y1 <= self.y1
        )

    def meets(self, other: Box) -> bool:
        return (
            other.x0 < self.x1 and self.x0 < other.x1 and other.y0 < self.y1 and self.y0 < other.y1
        )

    def holds_point(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1

    def __str__(self) -> str:
        return f"x {self.x0:g}..{self.x1:g} m, y {self.y0:g}..{self.y1:g} m"


@dataclass(frozen=True)
class MachineLimits:
    """What one link takes from its machine, in the wire's coordinates.

    ``frame_id``, ``resolution_m`` and ``site`` (the site's grid on the wire) are None when
    unknown (a site link before its site exists): those checks are then skipped.
    """

    frame_id: str | None = None
    resolution_m: float | None = None
    site: Box | None = None
    max_cells: int = 16_000_000
    max_layers: int = MAX_LAYERS
    max_tiles: int = MAX_TILES
    max_manifest_bytes: int = MAX_MANIFEST_BYTES
    margin_m: float = SITE_MARGIN_M

    @classmethod
    def of_site(
        cls,
        site_frame: MapFrame | None,
        *,
        frame_id: str,
        offset_m: tuple[float, ...],
        max_cells: int,
    ) -> MachineLimits:
        """The limits of a machine in frame_id whose wire positions are site less offset_m."""
        if site_frame is None:
            return cls(frame_id=frame_id, max_cells=max_cells)
        x0, y0 = site_frame.origin_x_m - offset_m[0], site_frame.origin_y_m - offset_m[1]
        box = Box(x0, y0, x0 + site_frame.length_x_m, y0 + site_frame.length_y_m)
        return cls(frame_id, site_frame.resolution_m, box, max_cells=max_cells)

    # --- the checks, each raising InputRefused -------------------------------------------
    def check_frame_id(self, frame_id: object, what: str) -> None:
        if self.frame_id is not None and frame_id != self.frame_id:
            raise refuse(
                "frame",
                f"{what}: header.frame_id must be {self.frame_id!r} (the maps' frame), "
                f"got {frame_id!r}",
            )

    def check_resolution(self, resolution: object, what: str) -> float:
        if not _is_finite(resolution) or resolution <= 0:
            raise refuse(
                "resolution", f"{what}: resolution must be a finite number > 0, got {resolution!r}"
            )
        expected = self.resolution_m
        if expected is not None and not math.isclose(resolution, expected, rel_tol=1e-6):
            raise refuse(
                "resolution",
                f"{what}: resolution must be the site's {expected} m, got {resolution!r}",
            )
        return float(resolution)

    def check_cells(self, rows: int, cols: int, layers: int, what: str) -> None:
        if rows * cols > self.max_cells:
            raise refuse(
                "size",
                f"{what}: {rows} x {cols} = {rows * cols:,} cells, over the limit of "
                f"{self.max_cells:,} cells",
            )
        if not 1 <= layers <= self.max_layers:
            raise refuse("layout", f"{what}: {layers} layers, the limit is 1..{self.max_layers}")

    def check_window(self, window: Box, what: str) -> None:
        """The map's extent lies on the site (within margin_m of its grid) and meets it."""
        if self.site is None:
            return
        area = self.site.grown(self.margin_m)
        if not (area.holds(window) and self.site.meets(window)):
            raise refuse(
                "off_site",
                f"{what}: the map covers {window}, not within {self.margin_m:g} m of the "
                f"site ({self.site}) in frame {self.frame_id!r}",
            )

    def check_pose(self, pose: Pose2, what: str) -> None:
        if self.site is None:
            return
        area = self.site.grown(self.margin_m)
        if not area.holds_point(pose.x_m, pose.y_m):
            raise refuse(
                "off_site",
                f"{what}: pose ({pose.x_m:g}, {pose.y_m:g}) lies more than {self.margin_m:g} m "
                f"off the site ({self.site}) in frame {self.frame_id!r}",
            )


def _is_number(value: object) -> TypeGuard[float]:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _is_finite(value: object) -> TypeGuard[float]:
    return _is_number(value) and math.isfinite(value)


def _mapping(value: object) -> Mapping[str, Any]:
    return value if isinstance(value, Mapping) else {}


def _is_count(value: object) -> TypeGuard[int]:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


# --- GridMap messages ------------------------------------------------------------------------
def _layout_dims(array_msg: object, name: str, what: str) -> tuple[int, int]:
    """(size y, size x) of one layer's Float32MultiArray, its data length checked."""
    if not isinstance(array_msg, Mapping):
        raise refuse("layout", f"{what}: layer {name!r} is not a Float32MultiArray")
    layout = array_msg.get("layout")
    dims = layout.get("dim") if isinstance(layout, Mapping) else None
    if (
        not isinstance(dims, list)
        or len(dims) != 2
        or not all(isinstance(d, Mapping) for d in dims)
    ):
        raise refuse("layout", f"{what}: layer {name!r}: layout.dim must have 2 entries")
    labels = [d.get("label") for d in dims]
    sizes = [d.get("size") for d in dims]
    if labels != ["column_index", "row_index"] or not all(_is_count(s) for s in sizes):
        raise refuse(
            "layout",
            f"{what}: layer {name!r}: layout must be column_index, row_index with sizes >= 1, "
            f"got {labels} {sizes}",
        )
    return int(sizes[0]), int(sizes[1])


def _info_header(msg: Mapping[str, Any], what: str) -> tuple[Mapping, Mapping]:
    info = msg.get("info")
    if not isinstance(info, Mapping):
        raise refuse("layout", f"{what}: the message has no info")
    header = msg.get("header") if "header" in msg else info.get("header")
    return info, header if isinstance(header, Mapping) else {}


def gridmap_window(
    msg: Mapping[str, Any], limits: MachineLimits, *, what: str
) -> tuple[Box, int, int]:
    """Check a GridMap message before decoding it: (its extent, rows, cols) or InputRefused.

    Reads only the header, info, layers and layout (and the data lists' lengths), so a
    refused message costs nothing beyond its parsed JSON.
    """
    if not isinstance(msg, Mapping):
        raise refuse("layout", f"{what}: not a GridMap message")
    info, header = _info_header(msg, what)
    limits.check_frame_id(header.get("frame_id", ""), what)
    names, arrays = msg.get("layers"), msg.get("data")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise refuse("layout", f"{what}: layers must be a non-empty list of names")
    if not isinstance(arrays, list) or len(arrays) != len(names):
        raise refuse("layout", f"{what}: {len(names)} layers need as many data arrays")
    rows, cols = _layout_dims(arrays[0], names[0], what)
    limits.check_cells(rows, cols, len(names), what)
    for name, array in zip(names, arrays, strict=True):
        if _layout_dims(array, name, what) != (rows, cols):
            raise refuse("layout", f"{what}: layer {name!r} has another size than {names[0]!r}")
        data = array.get("data")
        if not isinstance(data, list) or len(data) != rows * cols:
            got = len(data) if isinstance(data, list) else type(data).__name__
            raise refuse(
                "layout", f"{what}: layer {name!r} has {got} values, the layout {rows} x {cols}"
            )
    for key, size in (("outer_start_index", cols), ("inner_start_index", rows)):
        start = msg.get(key, 0) or 0
        if not isinstance(start, int) or isinstance(start, bool) or not 0 <= start < size:
            raise refuse(
                "layout", f"{what}: {key} must be an integer in 0..{size - 1}, got {start!r}"
            )
    resolution = limits.check_resolution(info.get("resolution"), what)
    for axis, size in (("x", cols), ("y", rows)):
        length = info.get(f"length_{axis}")
        if length is not None and not (
            _is_number(length) and math.isclose(length, size * resolution, rel_tol=1e-6)
        ):
            raise refuse(
                "layout",
                f"{what}: info.length_{axis} = {length!r} is not {size} cells of {resolution} m",
            )
    window = _pose_window(info.get("pose"), rows * resolution, cols * resolution, what)
    limits.check_window(window, what)
    return window, rows, cols


def _pose_window(pose: object, length_y: float, length_x: float, what: str) -> Box:
    pose = pose if isinstance(pose, Mapping) else {}
    position, quat = (_mapping(pose.get(key)) for key in ("position", "orientation"))
    x, y = position.get("x", 0.0), position.get("y", 0.0)
    if not (_is_finite(x) and _is_finite(y)):
        raise refuse("position", f"{what}: info.pose.position must be finite, got ({x!r}, {y!r})")
    qx, qz = quat.get("x", 0.0), quat.get("z", 0.0)
    if not (_is_number(qx) and _is_number(qz) and abs(qx) <= 1e-9 and abs(qz) <= 1e-9):
        raise refuse("position", f"{what}: info.pose.orientation must be the identity")
    return Box(x - length_x / 2, y - length_y / 2, x + length_x / 2, y + length_y / 2)


# --- tile manifests ---------------------------------------------------------------------------
def check_manifest_bytes(msg: Mapping[str, Any], limits: MachineLimits, *, what: str) -> None:
    """The manifest's text within max_manifest_bytes, checked before it is parsed."""
    data = msg.get("data") if isinstance(msg, Mapping) else None
    if not isinstance(data, str):
        raise refuse("manifest", f"{what}: not a std_msgs/String")
    if len(data) > limits.max_manifest_bytes:
        raise refuse(
            "manifest",
            f"{what}: {len(data):,} bytes, over the limit of {limits.max_manifest_bytes:,} bytes",
        )


def check_manifest(manifest: Mapping[str, Any], limits: MachineLimits, *, what: str) -> MapFrame:
    """The manifest's frame and blocks within the limits, before any tile is awaited.

    The blocks must lie in the frame and their cells add up to the frame's, so what the tiles
    carry is what is allocated.
    """
    doc = manifest["frame"]
    if not isinstance(doc, Mapping):
        raise refuse("manifest", f"{what}: frame must be an object")
    rows, cols = doc.get("rows"), doc.get("cols")
    if not (_is_count(rows) and _is_count(cols)):
        raise refuse(
            "manifest", f"{what}: frame rows and cols must be integers >= 1, got {rows!r}, {cols!r}"
        )
    limits.check_cells(rows, cols, len(manifest["layers"]), what)
    resolution = limits.check_resolution(doc.get("resolution_m"), what)
    x, y = doc.get("origin_x_m"), doc.get("origin_y_m")
    if not (_is_finite(x) and _is_finite(y)):
        raise refuse("position", f"{what}: frame origin must be finite, got ({x!r}, {y!r})")
    limits.check_window(Box(x, y, x + cols * resolution, y + rows * resolution), what)
    blocks = manifest["tiles"]
    if len(blocks) > limits.max_tiles:
        raise refuse(
            "manifest", f"{what}: {len(blocks):,} tiles, over the limit of {limits.max_tiles:,}"
        )
    cells = 0
    for k, block in enumerate(blocks):
        r0, c0, n_rows, n_cols = block
        if not (
            all(isinstance(v, int) and not isinstance(v, bool) for v in block)
            and r0 >= 0 and c0 >= 0 and n_rows >= 1 and n_cols >= 1
            and r0 + n_rows <= rows and c0 + n_cols <= cols
        ):  # fmt: skip
            raise refuse(
                "manifest",
                f"{what}: tile {k}'s block {block} is not inside the {rows} x {cols} frame",
            )
        cells += n_rows * n_cols
    if blocks and cells != rows * cols:
        raise refuse(
            "manifest",
            f"{what}: the tiles hold {cells:,} cells, the frame {rows * cols:,}: they must cover it",
        )
    return MapFrame(float(x), float(y), resolution, rows, cols, doc.get("crs"))


def check_tile_block(
    msg: Mapping[str, Any], block: list[int], layers: list[str], limits: MachineLimits, *, what: str
) -> None:
    """A tile checked like a map, with its manifest's layers and its block's size."""
    _, rows, cols = gridmap_window(msg, limits, what=what)
    if msg.get("layers") != layers:
        raise refuse("tile", f"{what}: layers {msg.get('layers')!r}, its manifest's {layers!r}")
    if (rows, cols) != (block[2], block[3]):
        raise refuse(
            "tile",
            f"{what}: {rows} x {cols} cells, its block {block} needs {block[2]} x {block[3]}",
        )


# --- the record of refusals -----------------------------------------------------------------
@dataclass(frozen=True)
class Refusal:
    """One refused message: why (a REASONS entry), in words, and when (UTC)."""

    reason: Reason
    detail: str
    at: datetime

    def as_dict(self) -> dict[str, Any]:
        return {"reason": self.reason, "detail": self.detail, "at": self.at.isoformat()}


@dataclass(frozen=True)
class Refusals:
    """A snapshot of a tally: refusals by reason, and the last one."""

    counts: Mapping[str, int] = field(default_factory=dict)
    last: Refusal | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "refused": dict(self.counts),
            "last_refusal": None if self.last is None else self.last.as_dict(),
        }


class RefusalTally:
    """Thread-safe count of a machine's refused messages by reason, and the last one.

    Each listener gets the reason of every refusal (the /metrics counter).
    """

    def __init__(self, listeners: tuple[Callable[[Reason], None], ...] = ()) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}
        self._last: Refusal | None = None
        self.listeners = list(listeners)

    def add(self, refused: InputRefused) -> Refusal:
        reason: Reason = next((r for r in REASONS if r == refused.reason), "layout")
        refusal = Refusal(reason, str(refused), datetime.now(UTC))
        with self._lock:
            self._counts[reason] = self._counts.get(reason, 0) + 1
            self._last = refusal
        for listener in self.listeners:
            listener(reason)
        return refusal

    def snapshot(self) -> Refusals:
        with self._lock:
            return Refusals(dict(self._counts), self._last)
