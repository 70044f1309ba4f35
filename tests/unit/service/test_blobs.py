"""Stored arrays: zlib + sha256, verified on read."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from service.storage.blobs import BlobCorrupted, pack_array, unpack_array


def test_pack_unpack_round_trip_keeps_nan_bit_for_bit():
    z = np.array([[0.0, np.nan, 1.5], [-2.25, 3.0, np.nan]], dtype=np.float32)
    blob, sha = pack_array(z, "<f4")
    back = unpack_array(blob, sha, "<f4", (2, 3))
    assert back.tobytes() == z.astype("<f4").tobytes()
    assert len(sha) == 64


def test_a_flipped_byte_fails_the_checksum():
    blob, sha = pack_array(np.arange(6, dtype=np.float32).reshape(2, 3), "<f4")
    raw = bytearray(zlib.decompress(blob))
    raw[5] ^= 0x01
    with pytest.raises(BlobCorrupted, match="sha256"):
        unpack_array(zlib.compress(bytes(raw)), sha, "<f4", (2, 3))


def test_garbage_and_wrong_sizes_are_refused():
    blob, sha = pack_array(np.zeros((2, 3), np.float32), "<f4")
    with pytest.raises(BlobCorrupted, match="decompress"):
        unpack_array(b"not zlib", sha, "<f4", (2, 3))
    with pytest.raises(BlobCorrupted, match="expected"):
        unpack_array(blob, sha, "<f4", (3, 3))
