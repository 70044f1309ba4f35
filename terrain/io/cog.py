"""Cloud-Optimized GeoTIFF written window by window: a map larger than memory, chunk by chunk.

``CogWriter`` writes windows (a chunk of the map at a time) into a tiled, deflate-compressed
GeoTIFF beside the output, then GDAL's COG driver copies it into the output with overviews
(averaged, NaN as nodata) and removes the partial file. Neither step holds the whole map.
Profile and EMBANK_* tags are the ones of terrain.io.geotiff, so read_map gives the frame
back exactly.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from embank.terrain.frame import MapFrame
from embank.terrain.io.errors import TerrainIOError
from embank.terrain.io.geotiff import frame_tags, geotiff_profile


class CogWriter:
    """``with CogWriter(path, frame) as out: out.write(row0, col0, z)``; the COG appears on a
    clean exit (nothing on an error). block_cells: the tile size of the partial file (best
    the windows' size), a multiple of 16; cog_block_cells: the COG's, a multiple of 16 >= 128
    (GDAL's COG driver)."""

    def __init__(
        self,
        path: str | os.PathLike,
        frame: MapFrame,
        *,
        block_cells: int = 512,
        cog_block_cells: int = 512,
    ):
        if block_cells < 16 or block_cells % 16:
            raise TerrainIOError(f"block_cells must be a multiple of 16, got {block_cells}")
        if cog_block_cells < 128 or cog_block_cells % 16:
            raise TerrainIOError(
                f"cog_block_cells must be a multiple of 16, >= 128, got {cog_block_cells}"
            )
        self.path = Path(path)
        self.frame = frame
        self.block_cells = int(block_cells)
        self.cog_block_cells = int(cog_block_cells)
        self._partial = self.path.with_name(f".{self.path.name}.partial.tif")
        self._dst: Any = None  # the partial file's rasterio dataset while open

    def __enter__(self) -> CogWriter:
        import rasterio

        profile = geotiff_profile(self.frame)
        profile.update(tiled=True, blockxsize=self.block_cells, blockysize=self.block_cells)
        self._dst = rasterio.open(self._partial, "w", **profile)
        self._dst.update_tags(**frame_tags(self.frame))
        return self

    def write(self, row0: int, col0: int, z_m: np.ndarray) -> None:
        """Write heights z_m (rows south to north, as ElevationMap) at cell (row0, col0)."""
        from rasterio.windows import Window

        rows, cols = z_m.shape
        if row0 < 0 or col0 < 0 or row0 + rows > self.frame.rows or col0 + cols > self.frame.cols:
            raise TerrainIOError(
                f"window of {rows} x {cols} cells at ({row0}, {col0}) leaves the "
                f"{self.frame.rows} x {self.frame.cols} map"
            )
        top = self.frame.rows - (row0 + rows)  # the GeoTIFF's rows run north to south
        window = Window(col0, top, cols, rows)
        self._dst.write(np.ascontiguousarray(z_m[::-1], dtype=np.float32), 1, window=window)

    def __exit__(self, exc_type, exc, tb) -> None:
        from rasterio.shutil import copy

        self._dst.close()
        try:
            if exc_type is None:
                copy(
                    self._partial,
                    self.path,
                    driver="COG",
                    compress="DEFLATE",
                    predictor="YES",  # the floating-point predictor: lossless
                    blocksize=self.cog_block_cells,
                    resampling="AVERAGE",  # overviews average the known cells
                    overviews="AUTO",
                    bigtiff="IF_SAFER",
                )
        finally:
            self._partial.unlink(missing_ok=True)
