"""A survey in tiles: several point files (LAZ tiles, usually) gridded as one cloud.

``open_tiles(paths)`` opens every tile (headers only, for LAS/LAZ) and checks that they share
one CRS; the survey's points are the tiles' points in the order given. ``grid_tiles`` grids
them in this process with PointGridder; terrain.io.gridding_dask grids the same points on a
Dask cluster with the same bits.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import DEFAULT_MAX_CELLS, MapFrame
from embank.terrain.gridding import (
    GridSummary,
    PointGridder,
    bounds_of_points,
    frame_for_bounds,
)
from embank.terrain.gridding_tiles import GridOptions
from embank.terrain.io.errors import CorruptFileError, TerrainIOError
from embank.terrain.io.limits import DEFAULT_LIMITS, ReadLimits
from embank.terrain.io.point_source import DEFAULT_CHUNK_POINTS, PointSource
from embank.terrain.io.points import open_points
from embank.terrain.reproject import Reprojection


@dataclass(frozen=True, eq=False)
class TiledSurvey:
    """The opened tiles, in order, and the one CRS they share (None: they declare none)."""

    paths: tuple[str, ...]
    sources: tuple[PointSource, ...]
    crs: str | None

    @property
    def point_count(self) -> int | None:
        counts = [source.point_count for source in self.sources]
        return None if None in counts else sum(c for c in counts if c is not None)

    def tile_bounds(self) -> list[tuple[float, float, float, float]]:
        """Each tile's (min_x, min_y, max_x, max_y) in its CRS (from its header when it has one)."""
        return [source_bounds(source) for source in self.sources]

    def frame(
        self, *, resolution_m: float, crs: str | None = None, max_cells: int = DEFAULT_MAX_CELLS
    ) -> MapFrame:
        """The frame covering every tile, in crs (default: the tiles' CRS)."""
        target_crs = crs if crs is not None else self.crs
        reprojection = Reprojection(self.crs, target_crs)
        union = _union([reprojection.bounds(box) for box in self.tile_bounds()])
        return frame_for_bounds(
            union, resolution_m=resolution_m, crs=target_crs, max_cells=max_cells
        )


def open_tiles(
    paths: Sequence[str | os.PathLike], *, limits: ReadLimits = DEFAULT_LIMITS
) -> TiledSurvey:
    """Open the tiles of a survey (any point format; LAS/LAZ read only their headers)."""
    if not paths:
        raise TerrainIOError("a tiled survey needs at least one tile, got none")
    sources = tuple(open_points(path, limits=limits) for path in paths)
    crss = {source.crs for source in sources}
    if len(crss) > 1:
        first = sources[0]
        other = next(source for source in sources if source.crs != first.crs)
        raise CorruptFileError(
            f"the tiles declare different CRSs: {first.name} {first.crs or 'none'}, "
            f"{other.name} {other.crs or 'none'}; one survey's tiles share one CRS"
        )
    return TiledSurvey(tuple(str(path) for path in paths), sources, sources[0].crs)


def source_bounds(source: PointSource) -> tuple[float, float, float, float]:
    """Bounds of a source: its header's, else scanned from its points."""
    if source.bounds is not None:
        return source.bounds
    return _union([bounds_of_points(chunk) for chunk in source.chunks(8_000_000)])


def _union(boxes: list[tuple[float, float, float, float]]) -> tuple[float, float, float, float]:
    return (
        min(b[0] for b in boxes),
        min(b[1] for b in boxes),
        max(b[2] for b in boxes),
        max(b[3] for b in boxes),
    )


def grid_tiles(
    survey: TiledSurvey,
    frame: MapFrame,
    options: GridOptions,
    *,
    chunk_points: int = DEFAULT_CHUNK_POINTS,
    progress: Callable[[int], None] | None = None,
) -> tuple[ElevationMap, GridSummary]:
    """Grid the survey's points in this process: the tiles in order, chunk_points at a time
    (progress gets the points of each chunk)."""
    gridder = PointGridder(
        frame,
        stat=options.stat,
        min_points=options.min_points,
        cluster_tolerance_m=options.cluster_tolerance_m,
        points_crs=survey.crs,
    )
    for source in survey.sources:
        for chunk in source.chunks(chunk_points):
            gridder.add(chunk)
            if progress is not None:
                progress(chunk.shape[0])
    return gridder.finish(), gridder.summary()
