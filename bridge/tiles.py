"""Maps too big for one rosbridge message travel as tiles: the scheme and the reassembly.

Real rosbridge drops incoming frames over 10 MiB and roslibpy cannot reassemble rosbridge's
fragments, so no message may exceed ``max_message_bytes`` (8 MB of JSON by default). A map
on topic ``T`` is published as:

* ``T/tiles`` (std_msgs/String, latched): a manifest, JSON in ``data``::

      {"scheme": "embank-gridmap-tiles/1", "stamp_ns": ..., "revision": 7,
       "layers": ["elevation"], "frame": {"origin_x_m", "origin_y_m", "resolution_m",
       "rows", "cols", "crs"}, "tiles": [[row0, col0, rows, cols], ...]}

* when ``tiles`` is empty the whole map is one grid_map_msgs/GridMap on ``T`` (latched), so
  a plain GridMap consumer (rviz) sees it; otherwise tile ``k`` is a GridMap of the block
  ``z[row0:row0+rows, col0:col0+cols]`` with its own centre pose on ``T/tile_<k>`` (each
  latched, so a late subscriber gets every tile, not only the last).

Every message of one map carries the same header stamp; stamps grow with every map, and a
receiver keeps only the newest complete map.

Sizes are measured, not estimated: each row of each layer is encoded once (ujson, NaN as
the ``NaN`` literal) and the message texts are put together from those row texts, so the
length checked against ``max_message_bytes`` is the length of the publish frame actually
sent (``publish_frame``). The map goes whole when that frame fits; otherwise tiles are runs
of whole rows, as many as fit. Only a single row too long for one message falls back to
blocks planned from the worst-case bound of 26 bytes per value (``plan_tiles``).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any, TypedDict

import numpy as np

from embank.bridge.checks import MachineLimits, check_manifest, check_tile_block, gridmap_window
from embank.bridge.errors import InputRefused, TileError
from embank.bridge.gridmap import (
    DEFAULT_FRAME_ID,
    ORIGIN_DECIMALS,
    GridMapLayers,
    gridmap_from_msg,
    gridmap_msg,
    short_float32_values,
    stamp_ns_of,
)
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

SCHEME = "embank-gridmap-tiles/1"
DEFAULT_MAX_MESSAGE_BYTES = 8_000_000
MESSAGE_OVERHEAD_BYTES = 4096  # header, info, layout and the rosbridge envelope, generously
FULL_PRECISION_BYTES_PER_VALUE = 26


def manifest_topic(topic: str) -> str:
    return f"{topic}/tiles"


def tile_topic(topic: str, index: int) -> str:
    return f"{topic}/tile_{index}"


class FrameDoc(TypedDict):
    """A map's grid in a manifest (terrain/frame.py's fields)."""

    origin_x_m: float
    origin_y_m: float
    resolution_m: float
    rows: int
    cols: int
    crs: str | None


class Manifest(TypedDict):
    """The manifest of one map (the ``data`` of ``T/tiles``); ``tiles`` holds one
    ``[row0, col0, rows, cols]`` block per tile, none for a whole map."""

    scheme: str
    stamp_ns: int
    revision: int | None
    layers: list[str]
    frame: FrameDoc
    tiles: list[list[int]]


class _Encoding(TypedDict):
    """gridmap_msg's options shared by every message of one map."""

    ros_version: int
    stamp_ns: int
    decimals: int | None
    frame_id: str


@dataclass(frozen=True, eq=False)
class MapMessages:
    """Everything to publish for one map: the manifest, then the whole map or its tiles.

    ``whole_text`` and ``tile_texts`` are the GridMap messages as the JSON text that goes
    into the publish frame; ``whole`` and ``tiles`` parse them back (for tests and tools).
    """

    manifest: Manifest
    whole_text: str | None
    tile_texts: tuple[str, ...]

    @property
    def whole(self) -> dict[str, Any] | None:
        return None if self.whole_text is None else json.loads(self.whole_text)

    @property
    def tiles(self) -> tuple[dict[str, Any], ...]:
        return tuple(json.loads(t) for t in self.tile_texts)


@dataclass(frozen=True, eq=False)
class ReceivedMap:
    """A map put back together on the receiving side."""

    maps: GridMapLayers
    revision: int | None
    tile_count: int


def bytes_per_cell_bound(layers: Mapping[str, ElevationMap], *, decimals: int | None) -> int:
    """Upper bound of the JSON bytes one cell adds to a GridMap message, over all layers."""
    if decimals is None:
        return FULL_PRECISION_BYTES_PER_VALUE * len(layers)
    total = 0
    for m in layers.values():
        finite = np.abs(m.z_m[np.isfinite(m.z_m)])
        int_digits = len(str(int(finite.max()))) if finite.size else 1
        total += max(3, 1 + int_digits + 1 + decimals) + 2  # sign, digits, point, ", "; NaN is 3
    return total


def plan_tiles(
    frame: MapFrame, *, bytes_per_cell: int, max_message_bytes: int
) -> list[tuple[int, int, int, int]]:
    """Blocks (row0, col0, rows, cols) covering the frame, each within max_message_bytes."""
    budget = max_message_bytes - MESSAGE_OVERHEAD_BYTES
    if budget < bytes_per_cell:
        raise TileError(f"max_message_bytes = {max_message_bytes} leaves no room for one cell")
    cells_per_tile = budget // bytes_per_cell
    if frame.cell_count <= cells_per_tile:
        return []
    tile_cols = min(frame.cols, cells_per_tile)
    tile_rows = max(1, cells_per_tile // tile_cols)
    return [
        (r0, c0, min(tile_rows, frame.rows - r0), min(tile_cols, frame.cols - c0))
        for r0 in range(0, frame.rows, tile_rows)
        for c0 in range(0, frame.cols, tile_cols)
    ]


def _frame_doc(frame: MapFrame) -> FrameDoc:
    return {
        "origin_x_m": frame.origin_x_m,
        "origin_y_m": frame.origin_y_m,
        "resolution_m": frame.resolution_m,
        "rows": frame.rows,
        "cols": frame.cols,
        "crs": frame.crs,
    }


def publish_frame(topic: str, msg_text: str, *, id_: str, latch: bool) -> str:
    """The rosbridge publish op around an already encoded message (what goes on the wire)."""
    head = json.dumps({"op": "publish", "id": id_, "topic": topic, "latch": bool(latch)})
    return head[:-1] + ', "msg": ' + msg_text + "}"


def envelope_bytes(topic: str) -> int:
    """Bytes a publish frame adds around its msg on topic or any of its tiles (id of 20 digits)."""
    longest = tile_topic(topic, 99_999)
    return len(publish_frame(longest, "", id_=f"publish:{longest}:{10**19}", latch=True))


def _row_texts(z_m: np.ndarray, *, decimals: int | None) -> list[str]:
    """One layer's data row by row in GridMap order (max y first, each row max x first).

    Each entry is the comma-joined numbers of one row, without brackets.
    """
    import ujson

    values32 = np.asarray(z_m, dtype=np.float32)[::-1, ::-1]
    if decimals is None:
        values = short_float32_values(values32)
    else:
        values = np.round(values32.astype(np.float64), decimals)
    return [ujson.dumps(row)[1:-1] for row in values.tolist()]


def _message_text(
    layers: Mapping[str, ElevationMap], data_texts: list[str], options: _Encoding
) -> str:
    """A GridMap's JSON with each layer's data list put in as text (no re-encoding)."""
    import ujson

    skeleton = gridmap_msg(layers, data_placeholder=True, **options)
    text = ujson.dumps(skeleton, escape_forward_slashes=False)
    for k, data in enumerate(data_texts):
        text = text.replace(f'"@embank-data-{k}@"', "[" + data + "]", 1)
    return text


def map_messages(
    layers: Mapping[str, ElevationMap],
    *,
    stamp_ns: int,
    revision: int | None = None,
    ros_version: int = 1,
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
    decimals: int | None = None,
    topic: str = "/" + "x" * 200,
    frame_id: str = DEFAULT_FRAME_ID,
) -> MapMessages:
    """The manifest and the GridMap message(s) of one map under the tiling scheme.

    ``topic`` sizes the publish envelope counted against ``max_message_bytes``.
    """
    if not layers:
        raise TileError("layers must hold at least one map")
    frame = next(iter(layers.values())).frame
    options = _Encoding(
        ros_version=ros_version, stamp_ns=stamp_ns, decimals=decimals, frame_id=frame_id
    )
    gridmap_msg(layers, **options, data_placeholder=True)  # validates layers and options
    budget = max_message_bytes - envelope_bytes(topic)
    rows_text = [_row_texts(m.z_m, decimals=decimals) for m in layers.values()]
    # GridMap data order is max y first: z row r is data row rows-1-r
    row_cost = [sum(len(t[frame.rows - 1 - r]) + 1 for t in rows_text) for r in range(frame.rows)]
    whole_text = _message_text(layers, [",".join(t) for t in rows_text], options)
    blocks: list[tuple[int, int, int, int]] = []
    if len(whole_text) > budget:
        blocks = _row_runs(row_cost, frame, budget=budget - (len(whole_text) - sum(row_cost)) - 512)
        if not blocks:
            blocks = plan_tiles(
                frame,
                bytes_per_cell=bytes_per_cell_bound(layers, decimals=decimals),
                max_message_bytes=max_message_bytes,
            )
    manifest: Manifest = {
        "scheme": SCHEME,
        "stamp_ns": int(stamp_ns),
        "revision": revision,
        "layers": list(layers),
        "frame": _frame_doc(frame),
        "tiles": [list(b) for b in blocks],
    }
    if not blocks:
        return MapMessages(manifest, whole_text, ())
    tiles = []
    for k, (r0, c0, rows, cols) in enumerate(blocks):
        sub = frame.sub_frame(r0, c0, rows, cols)
        block = {
            n: ElevationMap(sub, m.z_m[r0 : r0 + rows, c0 : c0 + cols]) for n, m in layers.items()
        }
        if cols == frame.cols:
            first = frame.rows - (r0 + rows)  # data rows of z rows r0 .. r0+rows-1
            data = [",".join(t[first : first + rows]) for t in rows_text]
        else:
            data = [",".join(_row_texts(m.z_m, decimals=decimals)) for m in block.values()]
        text = _message_text(block, data, options)
        if len(text) > budget:
            raise TileError(f"tile {k} is {len(text)} bytes, over the budget of {budget}")
        tiles.append(text)
    return MapMessages(manifest, None, tuple(tiles))


def _row_runs(
    row_cost: list[int], frame: MapFrame, *, budget: int
) -> list[tuple[int, int, int, int]]:
    """Full-width blocks of consecutive rows whose data fits budget; [] if one row does not."""
    if budget <= 0 or max(row_cost) > budget:
        return []
    blocks, r0, used = [], 0, 0
    for r, cost in enumerate(row_cost):
        if used + cost > budget:
            blocks.append((r0, 0, r - r0, frame.cols))
            r0, used = r, 0
        used += cost
    blocks.append((r0, 0, frame.rows - r0, frame.cols))
    return blocks


def manifest_msg(manifest: Manifest) -> dict[str, str]:
    """The manifest as a std_msgs/String message."""
    return {"data": json.dumps(manifest)}


def manifest_from_msg(msg: Mapping[str, Any]) -> Manifest:
    """Parse and check a manifest std_msgs/String message."""
    try:
        manifest = json.loads(msg["data"])
    except (KeyError, TypeError, ValueError) as exc:
        raise TileError(f"the tile manifest is not JSON in a std_msgs/String: {exc}") from exc
    if not isinstance(manifest, dict) or manifest.get("scheme") != SCHEME:
        raise TileError(f"the tile manifest's scheme must be {SCHEME!r}")
    for key in ("stamp_ns", "layers", "frame", "tiles"):
        if key not in manifest:
            raise TileError(f"the tile manifest has no {key!r}")
    layers = _list(manifest, "layers")
    if not all(isinstance(n, str) for n in layers):
        raise TileError(f"the tile manifest's layers must be names, got {layers!r}")
    blocks = _list(manifest, "tiles")
    if not all(isinstance(b, list) and len(b) == 4 for b in blocks):
        raise TileError("the tile manifest's tiles must be [row0, col0, rows, cols] blocks")
    revision, stamp_ns = manifest.get("revision"), manifest["stamp_ns"]
    if not isinstance(stamp_ns, int) or not isinstance(revision, int | None):
        raise TileError(
            f"the tile manifest's stamp_ns and revision must be integers, got {stamp_ns!r}, "
            f"{revision!r}"
        )
    return Manifest(
        scheme=SCHEME,
        stamp_ns=stamp_ns,
        revision=revision,
        layers=layers,
        frame=manifest["frame"],
        tiles=blocks,
    )


def _list(manifest: dict[str, Any], key: str) -> list[Any]:
    value = manifest[key]
    if not isinstance(value, list):
        raise TileError(f"the tile manifest's {key} must be a list, got {value!r}")
    return value


def _frame_from_doc(doc: Mapping) -> MapFrame:
    try:
        return MapFrame(
            float(doc["origin_x_m"]),
            float(doc["origin_y_m"]),
            float(doc["resolution_m"]),
            int(doc["rows"]),
            int(doc["cols"]),
            doc.get("crs"),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise TileError(f"the tile manifest's frame is invalid: {exc}") from exc


def assemble(manifest: Manifest, tiles: Mapping[int, GridMapLayers]) -> ReceivedMap:
    """Put the tiles of one manifest back into one map; every tile must be present and fit."""
    frame = _frame_from_doc(manifest["frame"])
    names = list(manifest["layers"])
    full = {n: np.full(frame.shape, np.nan, dtype=np.float32) for n in names}
    tol_m = 10.0 ** -(ORIGIN_DECIMALS - 3)
    for k, (r0, c0, rows, cols) in enumerate(manifest["tiles"]):
        tile = tiles.get(k)
        if tile is None:
            raise TileError(f"tile {k} of the map stamped {manifest['stamp_ns']} is missing")
        expected = replace(frame.sub_frame(r0, c0, rows, cols), crs=tile.frame.crs)
        if not tile.frame.same_grid(expected, tol_m=tol_m) or tile.stamp_ns != manifest["stamp_ns"]:
            raise TileError(f"tile {k} does not fit block {(r0, c0, rows, cols)} of the manifest")
        if any(n not in tile.layers for n in names):
            raise TileError(f"tile {k} has layers {list(tile.layers)}, the manifest {names}")
        for n in names:
            full[n][r0 : r0 + rows, c0 : c0 + cols] = tile.layers[n]
    for z in full.values():
        z.flags.writeable = False
    basic = next(iter(tiles.values())).basic_layers if tiles else ()
    maps = GridMapLayers(
        frame=frame, layers=full, basic_layers=basic, stamp_ns=int(manifest["stamp_ns"])
    )
    return ReceivedMap(maps, manifest.get("revision"), len(manifest["tiles"]))


class TileAssembler:
    """Collects manifests, tiles and whole maps in any order; yields each newer complete map.

    Topics are not ordered against each other, so a whole map may come before its manifest.
    With ``expect_manifest`` (a publisher that follows this scheme, whose revision matters)
    such a map waits for its manifest; without, it is delivered at once (a plain GridMap
    publisher sends no manifest). Not thread-safe: call it from one thread (or under a lock).
    """

    def __init__(
        self,
        *,
        crs: str | None = None,
        keep_stamps: int = 4,
        expect_manifest: bool = False,
        limits: Callable[[], MachineLimits] | None = None,
    ) -> None:
        self.crs = crs
        self.keep_stamps = keep_stamps
        self.expect_manifest = expect_manifest
        # what a machine may send (bridge/checks.py), read at each message: every manifest,
        # whole map and tile is checked before it is decoded (InputRefused)
        self.limits = limits
        self.last_stamp_ns = -1
        self._manifests: dict[int, Manifest] = {}
        self._tiles: dict[int, dict[int, GridMapLayers]] = {}
        self._wholes: dict[int, Mapping[str, Any]] = {}

    def add_manifest(self, manifest: Manifest) -> ReceivedMap | None:
        stamp = int(manifest["stamp_ns"])
        if stamp <= self.last_stamp_ns:
            return None
        if self.limits is not None:
            check_manifest(manifest, self.limits(), what="a tile manifest")
        self._manifests[stamp] = manifest
        self._prune()
        if not manifest["tiles"] and stamp in self._wholes:
            return self.add_whole(self._wholes.pop(stamp))
        return self._try(stamp)

    def add_whole(self, msg: Mapping[str, Any]) -> ReceivedMap | None:
        if self.limits is not None:
            gridmap_window(msg, self.limits(), what="a map")
        maps = gridmap_from_msg(msg, crs=self.crs)
        if maps.stamp_ns <= self.last_stamp_ns:
            return None
        if self.expect_manifest and maps.stamp_ns not in self._manifests:
            self._wholes[maps.stamp_ns] = msg
            self._prune()
            return None
        manifest = self._manifests.get(maps.stamp_ns)
        crs = self.crs if manifest is None else manifest["frame"].get("crs", self.crs)
        if crs != maps.frame.crs:
            maps = GridMapLayers(
                frame=replace(maps.frame, crs=crs),
                layers=maps.layers,
                basic_layers=maps.basic_layers,
                frame_id=maps.frame_id,
                stamp_ns=maps.stamp_ns,
            )
        revision = None if manifest is None else manifest.get("revision")
        return self._deliver(ReceivedMap(maps, revision, 0))

    def add_tile(self, index: int, msg: Mapping[str, Any]) -> ReceivedMap | None:
        if self.limits is not None:
            self._check_tile(index, msg, self.limits())
        tile = gridmap_from_msg(msg, crs=self.crs)
        if tile.stamp_ns <= self.last_stamp_ns:
            return None
        self._tiles.setdefault(tile.stamp_ns, {})[index] = tile
        self._prune()
        return self._try(tile.stamp_ns)

    def _check_tile(self, index: int, msg: Mapping[str, Any], limits: MachineLimits) -> None:
        """A tile checked like a map and, once its manifest is here, against its block; one
        before its manifest may hold no more cells than a map may have, with its stamp's
        other early tiles."""
        what = f"tile {index}"
        header = msg.get("header") if "header" in msg else (msg.get("info") or {}).get("header")
        stamp = stamp_ns_of(header) if isinstance(header, Mapping) else 0
        manifest = self._manifests.get(stamp)
        if manifest is not None:
            if index >= len(manifest["tiles"]):
                raise InputRefused(
                    "tile", f"{what}: the manifest names {len(manifest['tiles'])} tiles"
                )
            check_tile_block(msg, manifest["tiles"][index], manifest["layers"], limits, what=what)
            return
        _, rows, cols = gridmap_window(msg, limits, what=what)
        early = sum(t.frame.cell_count for k, t in self._tiles.get(stamp, {}).items() if k != index)
        if early + rows * cols > limits.max_cells:
            raise InputRefused(
                "tile",
                f"{what}: {early + rows * cols:,} cells of tiles before their manifest, over "
                f"the limit of {limits.max_cells:,}",
            )

    def _try(self, stamp: int) -> ReceivedMap | None:
        manifest = self._manifests.get(stamp)
        if manifest is None or not manifest["tiles"]:
            return None
        tiles = self._tiles.get(stamp, {})
        if any(k not in tiles for k in range(len(manifest["tiles"]))):
            return None
        received = assemble(manifest, tiles)
        return self._deliver(received)

    def _deliver(self, received: ReceivedMap) -> ReceivedMap:
        self.last_stamp_ns = received.maps.stamp_ns
        self._prune()
        return received

    def _prune(self) -> None:
        for store in (self._manifests, self._tiles, self._wholes):
            for stamp in [s for s in store if s <= self.last_stamp_ns]:
                del store[stamp]
            for stamp in sorted(store)[: max(0, len(store) - self.keep_stamps)]:
                del store[stamp]
