"""Objects with their arrays in a memfd (service.compute.transport), read back in this process."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from embank.service.compute.transport import Inbox, Outbox, open_outbox
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame


@pytest.fixture
def ends():
    outbox = open_outbox("test")
    if outbox is None:
        pytest.skip("no memfd here")
    inbox = Inbox(outbox.path)
    yield outbox, inbox
    inbox.close()
    outbox.close()


def _map(rows: int, cols: int, offset_m: float) -> ElevationMap:
    z = np.arange(rows * cols, dtype=np.float32).reshape(rows, cols) * 0.01 + offset_m
    z[0, 0] = np.nan
    return ElevationMap(MapFrame(1.0, 2.0, 0.5, rows, cols), z)


def test_an_object_comes_back_equal_with_its_arrays_bit_for_bit(ends):
    outbox, inbox = ends
    heights, part = _map(300, 400, 7.25), np.arange(12, dtype=np.uint8).reshape(3, 4)
    back = inbox.load(outbox.dump(("spec", {"swell": 1.05}, heights, part)))
    assert back[:2] == ("spec", {"swell": 1.05})
    assert back[2].frame == heights.frame
    assert back[2].z_m.tobytes() == heights.z_m.tobytes()  # NaN included
    assert back[3].dtype == np.uint8 and np.array_equal(back[3], part)


def test_only_a_small_pickle_is_left_to_cross_the_pipe(ends):
    outbox, _ = ends
    maps = (_map(1000, 1000, 0.0), _map(1000, 1000, 1.0))  # 8 MB of heights
    packed = outbox.dump(maps)
    assert [length for _, length in packed.spans] == [4_000_000, 4_000_000]
    assert len(packed.data) < 2_000
    assert len(pickle.dumps(packed)) < 2_500


def test_what_was_read_is_the_readers_own_and_outlives_the_next_call(ends):
    outbox, inbox = ends
    first = inbox.load(outbox.dump(_map(20, 30, 0.0)))
    inbox.load(outbox.dump(_map(20, 30, 5.0)))  # the same bytes of the memfd, overwritten
    assert first.z_m.tobytes() == _map(20, 30, 0.0).z_m.tobytes()


def test_a_bigger_object_grows_the_memfd_and_the_reader_follows(ends):
    outbox, inbox = ends
    small = inbox.load(outbox.dump(_map(10, 10, 0.0)))
    big_map = _map(800, 900, 2.0)
    big = inbox.load(outbox.dump(big_map))
    assert small.z_m.shape == (10, 10)
    assert big.z_m.tobytes() == big_map.z_m.tobytes()


def test_an_object_without_arrays_crosses_in_the_pickle_alone(ends):
    outbox, inbox = ends
    packed = outbox.dump({"free_value": 0.5, "message": "balanced"})
    assert packed.spans == ()
    assert inbox.load(packed) == {"free_value": 0.5, "message": "balanced"}


def test_buffers_are_aligned_in_the_memfd(ends):
    outbox, _ = ends
    packed = outbox.dump((np.zeros(3, np.uint8), np.zeros(5, np.float64), np.zeros(1, np.int32)))
    assert [start for start, _ in packed.spans] == [0, 64, 128]


def test_an_outbox_is_a_memfd_that_another_process_opens_by_its_proc_path(ends):
    outbox, _ = ends
    assert isinstance(outbox, Outbox)
    assert outbox.path.startswith("/proc/") and "/fd/" in outbox.path
