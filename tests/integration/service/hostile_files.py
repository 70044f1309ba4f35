"""Builders of the hostile corpus (issue 16): lying headers, decompression bombs, truncations.

Every file is made by the test from a real writer (laspy, rasterio, numpy) and then, where
the attack is a lie, patched at the header offset the format defines.
"""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np

from embank.terrain.io.las import write_las


def las_bytes(tmp: Path, xyz: np.ndarray, *, suffix: str = ".las", point_format: int = 3) -> bytes:
    path = write_las(tmp / f"cloud{suffix}", xyz, point_format=point_format)
    return path.read_bytes()


def cloud(n: int, *, x0: float = 10.0, y0: float = 7.0, seed: int = 0) -> np.ndarray:
    """n points over a 15 x 14 m patch of the S-curve site, z = 0.02 x (a gentle ramp)."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform((x0, y0), (x0 + 15.0, y0 + 14.0), size=(n, 2))
    return np.column_stack([xy, 0.02 * xy[:, 0]])


def las_vlr_bomb(tmp: Path) -> bytes:
    """The review's 375 bytes: a LAS 1.2 header claiming 0xFFFFFFFF VLRs (offset 100)."""
    data = bytearray(las_bytes(tmp, cloud(8))[:375])
    struct.pack_into("<I", data, 100, 0xFFFFFFFF)
    return bytes(data)


def las_scale_zero(tmp: Path) -> bytes:
    data = bytearray(las_bytes(tmp, cloud(100)))
    struct.pack_into("<d", data, 131, 0.0)  # x scale
    return bytes(data)


def las_truncated(tmp: Path) -> bytes:
    data = las_bytes(tmp, cloud(1000))
    return data[: len(data) // 2]


def las_offset_past_end(tmp: Path) -> bytes:
    data = bytearray(las_bytes(tmp, cloud(10)))
    struct.pack_into("<I", data, 96, 2_000_000_000)  # offset to point data
    return bytes(data)


def laz_claiming_points(tmp: Path, claimed: int) -> bytes:
    """A small real LAZ (1.4) whose header claims `claimed` points (offsets 107 and 247)."""
    data = bytearray(las_bytes(tmp, cloud(1000), suffix=".laz", point_format=6))
    struct.pack_into("<I", data, 107, 0)
    struct.pack_into("<Q", data, 247, claimed)
    return bytes(data)


def laz_identical_points(tmp: Path, n: int) -> bytes:
    """A LAZ of n identical points: compresses to almost nothing (the review: 20 M in 200 KB)."""
    return las_bytes(tmp, np.tile([[12.0, 9.0, 0.3]], (n, 1)), suffix=".laz", point_format=6)


TIF_TILE = 512  # cells a side of the tiles of the large GeoTIFFs below


def _tiled_tif(path: Path, side: int, **creation):
    """rasterio's writer of a tiled side x side float32 GeoTIFF of 0.1 m cells at path."""
    import rasterio
    from affine import Affine

    return rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=side,
        height=side,
        count=1,
        dtype="float32",
        tiled=True,
        blockxsize=TIF_TILE,
        blockysize=TIF_TILE,
        transform=Affine(0.1, 0, 0, 0, -0.1, side * 0.1),
        **creation,
    )


def tif_sparse(tmp: Path, side: int) -> bytes:
    """A tiled, deflated, sparse side x side float32 GeoTIFF: a few hundred KB on disk."""
    path = tmp / f"sparse{side}.tif"
    with _tiled_tif(path, side, compress="deflate", sparse_ok=True):
        pass
    return path.read_bytes()


def tif_slow(tmp: Path, side: int) -> bytes:
    """A tiled side x side float32 GeoTIFF of ones in LZMA-compressed tiles, a few KB on disk
    that take GDAL seconds to inflate (8000 x 8000: 1.4-2.3 s on this machine, where a sparse
    one of the same size took 0.46 s once the heap was warm). One tile is written; the
    TileOffsets and TileByteCounts tags then point every tile at its bytes."""
    from rasterio.windows import Window

    path = tmp / f"lzma{side}.tif"
    with _tiled_tif(path, side, compress="lzma", sparse_ok=True) as ds:
        tile = np.ones((TIF_TILE, TIF_TILE), np.float32)
        ds.write(tile, 1, window=Window(0, 0, TIF_TILE, TIF_TILE))
    return _every_tile_the_first(path.read_bytes())


TIFF_TILE_TAGS = (324, 325)  # TileOffsets, TileByteCounts
TIFF_TYPES = {3: "H", 4: "I"}  # SHORT, LONG


def _every_tile_the_first(tif: bytes) -> bytes:
    """A little-endian classic TIFF whose tiles all read the first tile's bytes."""
    data = bytearray(tif)
    assert data[:4] == b"II*\x00", "a little-endian classic TIFF"
    (ifd,) = struct.unpack_from("<I", data, 4)
    (entries,) = struct.unpack_from("<H", data, ifd)
    for i in range(entries):
        tag, kind, count, at = struct.unpack_from("<HHII", data, ifd + 2 + 12 * i)
        if tag in TIFF_TILE_TAGS:
            item = "<" + TIFF_TYPES[kind]
            first = struct.unpack_from(item, data, at)[0]
            for k in range(count):
                struct.pack_into(item, data, at + k * struct.calcsize(item), first)
    return bytes(data)


def tif_bands(tmp: Path, *, count: int = 1, dtype: str = "float32") -> bytes:
    import rasterio
    from affine import Affine

    path = tmp / f"bands{count}{dtype}.tif"
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=360,
        height=300,
        count=count,
        dtype=dtype,
        transform=Affine(0.1, 0, 0, 0, -0.1, 30.0),
    ) as dst:
        dst.write(np.ones((count, 300, 360), dtype=dtype))
    return path.read_bytes()


def npy(array: np.ndarray) -> bytes:
    out = io.BytesIO()
    np.save(out, array, allow_pickle=False)
    return out.getvalue()


def npy_header_claiming(shape: tuple[int, ...], dtype: str = "<f8") -> bytes:
    """An NPY 1.0 header claiming shape, followed by 8 bytes: the review's 1.1 KB bomb."""
    out = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        out, {"descr": dtype, "fortran_order": False, "shape": shape}
    )
    return out.getvalue() + b"\0" * 8


def ply_with_comment(comment_bytes: int) -> bytes:
    header = (
        "ply\nformat ascii 1.0\ncomment "
        + "x" * comment_bytes
        + "\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    return header.encode() + b"12 9 0.3\n"


def ply_vertex_lie() -> bytes:
    header = (
        "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    return header.encode() + struct.pack("<3f", 12, 9, 0.3)


def deep_json(depth: int) -> bytes:
    return ('{"name": "deep", "spec": ' + "[" * depth + "]" * depth + "}").encode()


def long_line_spec(spec: dict, vertices: int) -> bytes:
    doc = json.loads(json.dumps(spec))
    doc["design_line"] = {
        "points": [[10.0 + 15.0 * i / vertices, 7.0 + (i % 2) * 1e-3] for i in range(vertices)]
    }
    return json.dumps({"name": "long", "spec": doc}).encode()
