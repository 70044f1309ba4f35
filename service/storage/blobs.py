"""Arrays in the database: zlib-compressed bytes with a sha256 checksum verified on read."""

from __future__ import annotations

import hashlib
import zlib

import numpy as np

# Level 1: float32 heights compress little more at higher levels, and 1 M cells stay ~20 ms.
ZLIB_LEVEL = 1


class BlobCorrupted(RuntimeError):
    """A stored array does not match its checksum or its shape."""


def pack_array(values: np.ndarray, dtype: str) -> tuple[bytes, str]:
    """(zlib bytes, sha256 hex of the raw little-endian bytes) of an array."""
    raw = np.ascontiguousarray(values, dtype=dtype).tobytes()
    return zlib.compress(raw, ZLIB_LEVEL), hashlib.sha256(raw).hexdigest()


def unpack_array(blob: bytes, sha256: str, dtype: str, shape: tuple[int, int]) -> np.ndarray:
    """The array back; raises BlobCorrupted when the checksum or the size does not match."""
    try:
        raw = zlib.decompress(blob)
    except zlib.error as exc:
        raise BlobCorrupted(f"stored array does not decompress: {exc}") from None
    if hashlib.sha256(raw).hexdigest() != sha256:
        raise BlobCorrupted("stored array fails its sha256 checksum")
    values = np.frombuffer(raw, dtype=dtype)
    if values.size != shape[0] * shape[1]:
        raise BlobCorrupted(f"stored array holds {values.size} values, expected {shape}")
    return values.reshape(shape)
