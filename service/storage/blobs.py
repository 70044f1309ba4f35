"""Arrays in the database: zlib-compressed bytes with a sha256 checksum verified on read.

Layout of a blob: one marker byte 0x01, then zlib of the array's bytes shuffled by byte
position (all first bytes of every value, then all second bytes, ...). Heights change slowly
from cell to cell, so their high-order bytes repeat: the shuffled stream compresses to about
half to a third of its size and about 40 % faster than the plain one. A blob without the
marker (it starts with zlib's own 0x78) is plain zlib, as first stored. The sha256 is of the
raw little-endian array bytes, so it checks the whole path back from the database.

The zlib streams are written and read with ISA-L (python-isal): the same format, so any
zlib reads these blobs and ISA-L reads those written by the standard library before. On the
bench's heights its level 2 compresses several times faster than zlib's level 1, to about
the same size, and inflates faster (bench/RESULTS.md). A revision
packs its desired map and a worker unpacks the state it revises on, so both are on the
path of every revision.
"""

from __future__ import annotations

import hashlib
from typing import cast

import numpy as np
from isal import isal_zlib

ISAL_LEVEL = 2  # of 0-3: level 3 gains 2 % in size at 3.6 times the time
# isal_zlib.error is the class of its inflate errors; python-isal's stub declares an instance
_INFLATE_ERROR = cast(type[Exception], isal_zlib.error)
SHUFFLED = b"\x01"


class BlobCorrupted(RuntimeError):
    """A stored array does not match its checksum or its shape."""


def pack_array(values: np.ndarray, dtype: str) -> tuple[bytes, str]:
    """(blob, sha256 hex of the raw little-endian bytes) of an array."""
    array = np.ascontiguousarray(values, dtype=dtype)
    raw = array.tobytes()
    width = array.dtype.itemsize
    shuffled = _by_position(raw, width) if width > 1 else raw
    return SHUFFLED + isal_zlib.compress(shuffled, ISAL_LEVEL), hashlib.sha256(raw).hexdigest()


def unpack_array(blob: bytes, sha256: str, dtype: str, shape: tuple[int, int]) -> np.ndarray:
    """The array back; raises BlobCorrupted when the checksum or the size does not match."""
    width = np.dtype(dtype).itemsize
    shuffled = blob[:1] == SHUFFLED
    try:
        data = isal_zlib.decompress(blob[1:] if shuffled else blob)
    except _INFLATE_ERROR as exc:
        raise BlobCorrupted(f"stored array does not decompress: {exc}") from None
    if shuffled and width > 1:
        if len(data) % width:
            raise BlobCorrupted(f"stored array of {len(data)} bytes is not whole {dtype} values")
        data = _by_value(data, width)
    if hashlib.sha256(data).hexdigest() != sha256:
        raise BlobCorrupted("stored array fails its sha256 checksum")
    values = np.frombuffer(data, dtype=dtype)
    if values.size != shape[0] * shape[1]:
        raise BlobCorrupted(f"stored array holds {values.size} values, expected {shape}")
    return values.reshape(shape)


def _by_position(raw: bytes, width: int) -> bytes:
    """The bytes of width-byte values grouped by position: every value's first byte, then
    every second byte, ..."""
    values = np.frombuffer(raw, np.uint8).reshape(-1, width)
    out = np.empty((width, values.shape[0]), np.uint8)
    for i in range(width):
        out[i] = values[:, i]
    return out.tobytes()


def _by_value(shuffled: bytes, width: int) -> bytes:
    """_by_position undone. One strided column at a time: numpy's transpose of the whole
    (width, n) byte array copies several times slower."""
    positions = np.frombuffer(shuffled, np.uint8).reshape(width, -1)
    out = np.empty((positions.shape[1], width), np.uint8)
    for i in range(width):
        out[:, i] = positions[i]
    return out.tobytes()
