"""LAS/LAZ point clouds via laspy (LAZ through lazrs, multi-threaded when available).

Coordinates are the stored integers times the header's scales plus its offsets, so files
from any source (point formats 0-10, any scales and offsets) read the same way. The CRS is
the one the file's VLRs declare (GeoTIFF keys or WKT), as 'EPSG:n' when it has a code.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from embank.terrain.io.errors import CorruptFileError, EmptyPointCloudError, TerrainIOError
from embank.terrain.io.las_header import check_las_header
from embank.terrain.io.limits import DEFAULT_LIMITS, ReadLimits
from embank.terrain.io.point_source import PointSource, first_line


def open_las(path: Path, *, limits: ReadLimits = DEFAULT_LIMITS) -> PointSource:
    """Open a LAS/LAZ file after checking its header against its length and the limits."""
    with open(path, "rb") as handle:
        head = handle.read(limits.max_header_bytes + 4096)
        size = handle.seek(0, 2)
    check_las_header(head, size, str(path), limits)
    return _open(lambda: str(path), str(path))


def open_las_bytes(data: bytes, *, name: str, limits: ReadLimits = DEFAULT_LIMITS) -> PointSource:
    """A LAS/LAZ file held in memory (an upload); name stands for it in messages."""
    check_las_header(data, len(data), name, limits)
    return _open(lambda: io.BytesIO(data), name)


def _open(source: Callable, name: str) -> PointSource:
    import laspy

    try:
        with laspy.open(source()) as reader:
            header = reader.header
            count = int(header.point_count)
            mins, maxs = header.mins, header.maxs
    except Exception as exc:  # noqa: BLE001 - laspy raises many kinds on damaged input
        raise CorruptFileError(
            f"{name} is not a readable LAS/LAZ file ({first_line(exc)})"
        ) from exc
    if count == 0:
        raise EmptyPointCloudError(f"{name} holds no points (its header says 0)")
    crs = _crs_of(header, name)
    bounds = (float(mins[0]), float(mins[1]), float(maxs[0]), float(maxs[1]))
    return PointSource(name, crs, count, bounds, lambda n: _chunks(source, name, count, n))


def _crs_of(header, path: str) -> str | None:
    try:
        crs = header.parse_crs()
    except Exception as exc:  # noqa: BLE001
        raise CorruptFileError(
            f"{path} declares a CRS that cannot be parsed ({first_line(exc)})"
        ) from exc
    if crs is None:
        return None
    epsg = crs.to_epsg()
    return f"EPSG:{epsg}" if epsg is not None else crs.to_wkt()


def _chunks(source: Callable, path: str, count: int, chunk_points: int) -> Iterator[np.ndarray]:
    import laspy

    backends = laspy.LazBackend.detect_available()
    # layered LAZ (point formats 6-10) lets us skip decompressing everything but x, y, z
    xyz_only = laspy.DecompressionSelection.XY_RETURNS_CHANNEL | laspy.DecompressionSelection.Z
    read = 0
    try:
        with laspy.open(
            source(),
            laz_backend=backends[0] if backends else None,
            decompression_selection=xyz_only,
        ) as reader:
            scales = reader.header.scales
            offsets = reader.header.offsets
            for points in reader.chunk_iterator(chunk_points):
                xyz = np.empty((len(points), 3), dtype=np.float64, order="F")  # columns contiguous
                for axis, name in enumerate("XYZ"):
                    np.multiply(points.array[name], scales[axis], out=xyz[:, axis])
                    xyz[:, axis] += offsets[axis]
                read += xyz.shape[0]
                yield xyz
    except Exception as exc:  # noqa: BLE001 - truncated data surfaces as many kinds
        raise CorruptFileError(f"{path} is truncated or damaged ({first_line(exc)})") from exc
    if read != count:
        raise CorruptFileError(
            f"{path} is truncated: its header promises {count:,} points, it holds {read:,}"
        )


def write_las(
    path: str | Path,
    xyz_m: np.ndarray,
    *,
    crs: str | None = None,
    scale_m: float = 0.001,
    point_format: int = 6,
    chunk_points: int = 2_000_000,
) -> Path:
    """Write (N, 3) points as LAS or LAZ (by the extension), with a CRS VLR when crs is given.

    Offsets are the floor of the minimum coordinates; coordinates are stored to scale_m.
    The default point format 6 (LAS 1.4) is what current drone LiDAR delivers; its LAZ
    decompresses faster than format 3's.
    """
    import laspy

    xyz_m = np.asarray(xyz_m, dtype=np.float64)
    if xyz_m.ndim != 2 or xyz_m.shape[1] != 3 or xyz_m.shape[0] == 0:
        raise TerrainIOError(f"xyz_m must have shape (N, 3) with N >= 1, got {xyz_m.shape}")
    header = laspy.LasHeader(
        point_format=point_format, version="1.4" if point_format >= 6 else "1.2"
    )
    header.scales = np.full(3, scale_m)
    header.offsets = np.floor([xyz_m[:, axis].min() for axis in range(3)])
    if crs is not None:
        from pyproj import CRS

        header.add_crs(CRS.from_user_input(crs))
    path = Path(path)
    with laspy.open(str(path), mode="w", header=header) as writer:
        for start in range(0, xyz_m.shape[0], chunk_points):
            part = xyz_m[start : start + chunk_points]
            points = laspy.ScaleAwarePointRecord.zeros(part.shape[0], header=header)
            points.x, points.y, points.z = part[:, 0], part[:, 1], part[:, 2]
            writer.write_points(points)
    return path
