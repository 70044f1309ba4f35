"""Arrays in the database: zlib-compressed bytes with a sha256 checksum verified on read.

Layout of a blob: one marker byte 0x01, then zlib of the array's bytes shuffled by byte
position (all first bytes of every value, then all second bytes, ...). Heights change slowly
from cell to cell, so their high-order bytes repeat: the shuffled stream compresses to about
half to a third of its size and about 40 % faster than the plain one. A blob without the
marker (it starts with zlib's own 0x78) is plain zlib, as first stored. The sha256 is of the
raw little-endian array bytes, so it checks the whole path back from the database.
"""

from __future__ import annotations

import hashlib
import zlib

import numpy as np

ZLIB_LEVEL = 1  # higher levels gain little on float data and cost several times the time
SHUFFLED = b"\x01"


class BlobCorrupted(RuntimeError):
    """A stored array does not match its checksum or its shape."""


def pack_array(values: np.ndarray, dtype: str) -> tuple[bytes, str]:
    """(blob, sha256 hex of the raw little-endian bytes) of an array."""
    array = np.ascontiguousarray(values, dtype=dtype)
    raw = array.tobytes()
    width = array.dtype.itemsize
    shuffled = np.frombuffer(raw, np.uint8).reshape(-1, width).T.tobytes() if width > 1 else raw
    return SHUFFLED + zlib.compress(shuffled, ZLIB_LEVEL), hashlib.sha256(raw).hexdigest()


def unpack_array(blob: bytes, sha256: str, dtype: str, shape: tuple[int, int]) -> np.ndarray:
    """The array back; raises BlobCorrupted when the checksum or the size does not match."""
    width = np.dtype(dtype).itemsize
    shuffled = blob[:1] == SHUFFLED
    try:
        data = zlib.decompress(blob[1:] if shuffled else blob)
    except zlib.error as exc:
        raise BlobCorrupted(f"stored array does not decompress: {exc}") from None
    if shuffled and width > 1:
        if len(data) % width:
            raise BlobCorrupted(f"stored array of {len(data)} bytes is not whole {dtype} values")
        data = np.frombuffer(data, np.uint8).reshape(width, -1).T.tobytes()
    if hashlib.sha256(data).hexdigest() != sha256:
        raise BlobCorrupted("stored array fails its sha256 checksum")
    values = np.frombuffer(data, dtype=dtype)
    if values.size != shape[0] * shape[1]:
        raise BlobCorrupted(f"stored array holds {values.size} values, expected {shape}")
    return values.reshape(shape)
