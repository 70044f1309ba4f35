"""Stored arrays: zlib (written by ISA-L, readable by any zlib) + sha256, verified on read."""

from __future__ import annotations

import hashlib
import zlib

import numpy as np
import pytest

from embank.service.storage.blobs import BlobCorrupted, pack_array, unpack_array


def test_pack_unpack_round_trip_keeps_nan_bit_for_bit():
    z = np.array([[0.0, np.nan, 1.5], [-2.25, 3.0, np.nan]], dtype=np.float32)
    blob, sha = pack_array(z, "<f4")
    back = unpack_array(blob, sha, "<f4", (2, 3))
    assert back.tobytes() == z.astype("<f4").tobytes()
    assert len(sha) == 64


def test_a_flipped_byte_fails_the_checksum():
    blob, sha = pack_array(np.arange(6, dtype=np.float32).reshape(2, 3), "<f4")
    raw = bytearray(zlib.decompress(blob[1:]))
    raw[5] ^= 0x01
    with pytest.raises(BlobCorrupted, match="sha256"):
        unpack_array(blob[:1] + zlib.compress(bytes(raw)), sha, "<f4", (2, 3))


def test_bytes_are_shuffled_by_position_before_compression():
    z = np.array([[1.0, 2.0]], dtype="<f4")
    blob, _ = pack_array(z, "<f4")
    a, b = z.astype("<f4").tobytes()[:4], z.astype("<f4").tobytes()[4:]
    assert blob[:1] == b"\x01"
    assert zlib.decompress(blob[1:]) == bytes([a[0], b[0], a[1], b[1], a[2], b[2], a[3], b[3]])


@pytest.mark.parametrize("dtype", ["<f4", "<f8", "<i4", "<u2", "u1"])
def test_every_width_packs_to_its_bytes_grouped_by_position_and_back(dtype):
    rng = np.random.default_rng(3)
    values = (rng.normal(size=(7, 11)) * 1000).astype(dtype)
    blob, sha = pack_array(values, dtype)
    width = np.dtype(dtype).itemsize
    grouped = np.frombuffer(values.tobytes(), np.uint8).reshape(-1, width).T.tobytes()
    assert zlib.decompress(blob[1:]) == grouped  # the standard library reads what ISA-L wrote
    assert unpack_array(blob, sha, dtype, (7, 11)).tobytes() == values.tobytes()


def test_shuffled_blobs_the_standard_library_wrote_still_read():
    z = np.array([[0.5, np.nan, -3.25]], dtype="<f4")
    grouped = np.frombuffer(z.tobytes(), np.uint8).reshape(-1, 4).T.tobytes()
    blob = b"\x01" + zlib.compress(grouped, 1)
    sha = hashlib.sha256(z.tobytes()).hexdigest()
    assert unpack_array(blob, sha, "<f4", (1, 3)).tobytes() == z.tobytes()


def test_plain_zlib_blobs_of_the_first_layout_still_read():
    z = np.array([[0.5, np.nan]], dtype="<f4")
    raw = z.tobytes()
    back = unpack_array(zlib.compress(raw), hashlib.sha256(raw).hexdigest(), "<f4", (1, 2))
    assert back.tobytes() == raw


def test_garbage_and_wrong_sizes_are_refused():
    blob, sha = pack_array(np.zeros((2, 3), np.float32), "<f4")
    with pytest.raises(BlobCorrupted, match="decompress"):
        unpack_array(b"not zlib", sha, "<f4", (2, 3))
    with pytest.raises(BlobCorrupted, match="expected"):
        unpack_array(blob, sha, "<f4", (3, 3))
