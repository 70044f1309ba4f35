"""ElevationMap layers <-> grid_map_msgs/GridMap as rosbridge JSON (ROS 1 and ROS 2 layouts).

grid_map stores every layer as an Eigen matrix ``M[i, j]`` in column-major order, ``i``
along x and ``j`` along y, both counted from the cell at max x and max y::

    our frame (row = y up, col = x right)        GridMap index (i, j)

      row 1 | z[1,0] z[1,1] z[1,2]                (2,0) (1,0) (0,0)   <- max y
      row 0 | z[0,0] z[0,1] z[0,2]                (2,1) (1,1) (0,1)
              col 0  col 1  col 2                              ^ max x

So ``M = z.T[::-1, ::-1]`` and the data array, ``M`` raveled column-major (``i`` fastest),
equals ``z[::-1, ::-1]`` raveled row-major. Layout: ``dim[0] = column_index`` (size = cells
along y, stride = all cells), ``dim[1] = row_index`` (size = cells along x, stride = cells
along x); data_offset 0. The pose is the centre of the map, orientation identity.

ROS 1 keeps the header in ``info.header`` (stamp ``secs/nsecs``), ROS 2 at the top level
(stamp ``sec/nanosec``). NaN goes out as the JSON ``NaN`` literal (a null fails rosbridge's
float32 check) and a ``null`` read back is NaN (rosbridge emits NaN as null).

Heights go out bit-exact but short: each float32 is replaced by the float64 nearest to a
decimal with just enough digits (``10**-d`` at most the float32 spacing) that it reads back
as the same float32, so ``400.25146`` travels instead of ``400.25146484375`` (about 11
instead of 19 bytes a cell); a value where that check fails goes as its exact float64.
``decimals`` rounds to a stated precision instead (an error of at most half a unit).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from embank.bridge.errors import GridMapError
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

GRIDMAP_TYPE = {1: "grid_map_msgs/GridMap", 2: "grid_map_msgs/msg/GridMap"}
DEFAULT_FRAME_ID = "map"
# Origins recovered from the centre pose are snapped to this many decimals of a metre, so an
# origin given with up to 9 decimals survives centre = origin + L/2, origin = centre - L/2.
ORIGIN_DECIMALS = 9


@dataclass(frozen=True, eq=False)
class GridMapLayers:
    """What a GridMap message holds, in our grid convention.

    ``layers`` maps each layer name to a read-only float32 array of shape (rows, cols).
    """

    frame: MapFrame
    layers: Mapping[str, np.ndarray]
    basic_layers: tuple[str, ...] = ()
    frame_id: str = DEFAULT_FRAME_ID
    stamp_ns: int = 0

    def map(self, layer: str = "elevation") -> ElevationMap:
        """One layer as an ElevationMap."""
        if layer not in self.layers:
            raise GridMapError(
                f"layer {layer!r} is not in the message (layers: {list(self.layers)})"
            )
        return ElevationMap(self.frame, self.layers[layer])


# --- headers ------------------------------------------------------------------------------
def header_msg(*, ros_version: int, frame_id: str, stamp_ns: int) -> dict[str, Any]:
    """std_msgs/Header as JSON for ROS 1 (seq, secs/nsecs) or ROS 2 (sec/nanosec)."""
    secs, nsecs = divmod(int(stamp_ns), 1_000_000_000)
    if ros_version == 1:
        return {"seq": 0, "stamp": {"secs": secs, "nsecs": nsecs}, "frame_id": frame_id}
    return {"stamp": {"sec": secs, "nanosec": nsecs}, "frame_id": frame_id}


def stamp_ns_of(header: Mapping) -> int:
    """Nanoseconds of a ROS 1 or ROS 2 header stamp (0 when absent)."""
    stamp = header.get("stamp") or {}
    keys = ("secs", "nsecs") if "secs" in stamp else ("sec", "nanosec")  # ROS 1 : ROS 2
    secs, nsecs = (stamp.get(k, 0) for k in keys)
    return int(secs or 0) * 1_000_000_000 + int(nsecs or 0)


def _check_ros_version(ros_version: int) -> None:
    if ros_version not in (1, 2):
        raise GridMapError(f"ros_version must be 1 or 2, got {ros_version!r}")


# --- encoding -----------------------------------------------------------------------------
def layer_data(z_m: np.ndarray, *, decimals: int | None = None) -> list[float]:
    """The GridMap data list of one layer: ``z[::-1, ::-1]`` row-major, as Python floats.

    Parameters
    ----------
    z_m : ndarray of shape (rows, cols), heights in [m], NaN = unknown.
    decimals : round to this many decimals of a metre; None keeps the float32 values exactly.
    """
    values32 = np.asarray(z_m, dtype=np.float32)[::-1, ::-1].ravel()
    if decimals is not None:
        return np.round(values32.astype(np.float64), decimals).tolist()
    return short_float32_values(values32).tolist()


def short_float32_values(values32: np.ndarray) -> np.ndarray:
    """float64 values with short decimal reprs that convert back to exactly values32.

    Parameters
    ----------
    values32 : float32 ndarray of any shape.

    Returns
    -------
    float64 ndarray of the same shape; NaN, zeros and any value whose short form fails the
    round trip are the exact float64 copies.
    """
    exact = values32.astype(np.float64)
    out = exact.copy()
    todo = np.isfinite(exact) & (exact != 0.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        spacing = np.spacing(np.abs(values32)).astype(np.float64)
        digits = np.ceil(-np.log10(np.where(todo, spacing, 1.0)))
        for extra in (1.0, 0.0):  # d + 1 digits first, then d: keep the shortest that holds
            scale = 10.0 ** (digits + extra)
            candidate = np.round(exact * scale) / scale
            holds = todo & (candidate.astype(np.float32) == values32)
            out = np.where(holds, candidate, out)
    return out


def multiarray_msg(
    z_m: np.ndarray, *, decimals: int | None = None, data: object = None
) -> dict[str, Any]:
    """std_msgs/Float32MultiArray of one layer in grid_map's column-major layout.

    ``data`` replaces the values (bridge/tiles.py puts a placeholder there and splices in
    text it encoded row by row).
    """
    rows, cols = np.shape(z_m)
    return {
        "layout": {
            "dim": [
                {"label": "column_index", "size": rows, "stride": rows * cols},
                {"label": "row_index", "size": cols, "stride": cols},
            ],
            "data_offset": 0,
        },
        "data": layer_data(z_m, decimals=decimals) if data is None else data,
    }


def gridmap_msg(
    layers: Mapping[str, ElevationMap],
    *,
    ros_version: int = 1,
    frame_id: str = DEFAULT_FRAME_ID,
    stamp_ns: int = 0,
    basic_layers: tuple[str, ...] | None = None,
    decimals: int | None = None,
    data_placeholder: bool = False,
) -> dict[str, Any]:
    """A grid_map_msgs/GridMap as rosbridge JSON from maps that share one grid.

    ``basic_layers`` defaults to ``("elevation",)`` when that layer is present, else none.
    ``data_placeholder`` puts the string ``"@embank-data-<k>@"`` where layer k's values go.
    """
    _check_ros_version(ros_version)
    if not layers:
        raise GridMapError("layers must hold at least one map")
    names = list(layers)
    frame = layers[names[0]].frame
    for name in names[1:]:
        if not layers[name].frame.same_grid(frame):
            raise GridMapError(f"layer {name!r} is on another grid than layer {names[0]!r}")
    if basic_layers is None:
        basic_layers = ("elevation",) if "elevation" in layers else ()
    missing = [b for b in basic_layers if b not in layers]
    if missing:
        raise GridMapError(f"basic_layers {missing} are not among the layers {names}")
    if decimals is not None and (int(decimals) != decimals or decimals < 0):
        raise GridMapError(f"decimals must be an integer >= 0 or None, got {decimals!r}")
    centre_x_m, centre_y_m = frame.center_m
    header = header_msg(ros_version=ros_version, frame_id=frame_id, stamp_ns=stamp_ns)
    info = {
        "resolution": frame.resolution_m,
        "length_x": frame.length_x_m,
        "length_y": frame.length_y_m,
        "pose": {
            "position": {"x": centre_x_m, "y": centre_y_m, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        },
    }
    msg: dict = {}
    if ros_version == 1:
        msg["info"] = {"header": header, **info}
    else:
        msg["header"] = header
        msg["info"] = info
    msg["layers"] = names
    msg["basic_layers"] = list(basic_layers)
    msg["data"] = [
        multiarray_msg(
            layers[n].z_m,
            decimals=decimals,
            data=f"@embank-data-{k}@" if data_placeholder else None,
        )
        for k, n in enumerate(names)
    ]
    msg["outer_start_index"] = 0
    msg["inner_start_index"] = 0
    return msg


# --- decoding -----------------------------------------------------------------------------
def _layout_shape(array_msg: Mapping, name: str) -> tuple[int, int]:
    """(cells along y, cells along x) from a Float32MultiArray layout."""
    dims = (array_msg.get("layout") or {}).get("dim") or []
    if len(dims) != 2:
        raise GridMapError(f"layer {name!r}: layout.dim must have 2 entries, got {len(dims)}")
    if dims[0].get("label") != "column_index" or dims[1].get("label") != "row_index":
        labels = [d.get("label") for d in dims]
        raise GridMapError(
            f"layer {name!r}: layout labels must be column_index, row_index; got {labels}"
        )
    return int(dims[0]["size"]), int(dims[1]["size"])


def layer_array(
    array_msg: Mapping, *, name: str, outer_start: int = 0, inner_start: int = 0
) -> np.ndarray:
    """One layer's data as z[row, col] (float32, null -> NaN), undoing a circular buffer start.

    Parameters
    ----------
    array_msg : std_msgs/Float32MultiArray with grid_map's column-major layout.
    outer_start, inner_start : grid_map start index along x and along y.
    """
    size_y, size_x = _layout_shape(array_msg, name)
    data = np.asarray(array_msg.get("data", []), dtype=np.float32)
    if data.size != size_x * size_y:
        raise GridMapError(
            f"layer {name!r}: data has {data.size} values, the layout needs {size_x} x {size_y}"
        )
    buffer_yx = data.reshape(size_y, size_x)  # [j, i]: the transposed Eigen matrix
    if outer_start or inner_start:
        buffer_yx = np.roll(buffer_yx, (-inner_start, -outer_start), axis=(0, 1))
    z = np.ascontiguousarray(buffer_yx[::-1, ::-1])
    z.flags.writeable = False
    return z


def _info_and_header(msg: Mapping) -> tuple[Mapping, Mapping]:
    info = msg.get("info")
    if not isinstance(info, Mapping):
        raise GridMapError("the message has no info")
    header = msg.get("header") if "header" in msg else info.get("header")
    return info, header or {}


def _frame_of(info: Mapping, size_y: int, size_x: int, *, crs: str | None) -> MapFrame:
    resolution_m = float(info.get("resolution", 0.0))
    if not resolution_m > 0:
        raise GridMapError(f"info.resolution must be > 0, got {resolution_m!r}")
    for axis, length, size in (
        ("x", info.get("length_x"), size_x),
        ("y", info.get("length_y"), size_y),
    ):
        if length is not None and not math.isclose(
            float(length), size * resolution_m, rel_tol=1e-6
        ):
            raise GridMapError(
                f"info.length_{axis} = {length} does not match {size} cells of {resolution_m} m"
            )
    pose = info.get("pose") or {}
    quat = pose.get("orientation") or {}
    if abs(float(quat.get("z", 0.0))) > 1e-9 or abs(float(quat.get("x", 0.0))) > 1e-9:
        raise GridMapError(
            "info.pose.orientation must be the identity (grid maps are axis-aligned)"
        )
    position = pose.get("position") or {}
    origin_x_m = round(float(position.get("x", 0.0)) - 0.5 * size_x * resolution_m, ORIGIN_DECIMALS)
    origin_y_m = round(float(position.get("y", 0.0)) - 0.5 * size_y * resolution_m, ORIGIN_DECIMALS)
    return MapFrame(origin_x_m, origin_y_m, resolution_m, size_y, size_x, crs)


def gridmap_from_msg(msg: Mapping, *, crs: str | None = None) -> GridMapLayers:
    """Read a ROS 1 or ROS 2 GridMap (rosbridge JSON) into layers on our frame."""
    info, header = _info_and_header(msg)
    names = list(msg.get("layers") or [])
    arrays = list(msg.get("data") or [])
    if not names:
        raise GridMapError("the message has no layers")
    if len(arrays) != len(names):
        raise GridMapError(f"the message has {len(names)} layers but {len(arrays)} data arrays")
    size_y, size_x = _layout_shape(arrays[0], names[0])
    frame = _frame_of(info, size_y, size_x, crs=crs)
    outer = int(msg.get("outer_start_index", 0) or 0)
    inner = int(msg.get("inner_start_index", 0) or 0)
    layers = {
        name: layer_array(array, name=name, outer_start=outer, inner_start=inner)
        for name, array in zip(names, arrays, strict=True)
    }
    for name, z in layers.items():
        if z.shape != frame.shape:
            raise GridMapError(
                f"layer {name!r} has shape {z.shape}, layer {names[0]!r} {frame.shape}"
            )
    return GridMapLayers(
        frame=frame,
        layers=layers,
        basic_layers=tuple(msg.get("basic_layers") or ()),
        frame_id=str(header.get("frame_id", DEFAULT_FRAME_ID)),
        stamp_ns=stamp_ns_of(header),
    )
