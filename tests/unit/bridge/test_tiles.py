"""Tiling: every message within the limit, tiles cover the map once, exact reassembly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from embank.bridge.errors import TileError
from embank.bridge.tiles import (
    FULL_PRECISION_BYTES_PER_VALUE,
    TileAssembler,
    bytes_per_cell_bound,
    envelope_bytes,
    manifest_from_msg,
    manifest_msg,
    map_messages,
    plan_tiles,
    publish_frame,
)
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

FRAME = MapFrame(100.0, 200.0, 0.25, rows=60, cols=90, crs="EPSG:2056")


def _layers(seed=0):
    rng = np.random.default_rng(seed)
    z = rng.normal(450.0, 5.0, FRAME.shape)
    z[rng.random(FRAME.shape) < 0.1] = np.nan
    return {
        "elevation": ElevationMap(FRAME, z),
        "desired_elevation": ElevationMap(FRAME, rng.normal(0.0, 1e-5, FRAME.shape)),
    }


def _size(text: str, topic: str = "/some/topic/tile_99") -> int:
    """Bytes of the publish frame that carries text, as RosClient sends it."""
    return len(publish_frame(topic, text, id_=f"publish:{topic}:123", latch=True).encode())


def test_plan_covers_every_cell_exactly_once():
    blocks = plan_tiles(FRAME, bytes_per_cell=52, max_message_bytes=60_000)
    count = np.zeros(FRAME.shape, dtype=int)
    for r0, c0, rows, cols in blocks:
        count[r0 : r0 + rows, c0 : c0 + cols] += 1
        assert rows * cols * 52 <= 60_000 - 4096
    assert len(blocks) > 1 and (count == 1).all()


def test_a_map_within_the_limit_goes_whole():
    msgs = map_messages(_layers(), stamp_ns=5, revision=3)
    assert msgs.tiles == () and msgs.whole is not None and msgs.manifest["tiles"] == []
    assert msgs.manifest["revision"] == 3


def test_full_precision_bound_holds_for_awkward_values():
    values = np.array(
        [-1.2345678e-5, 3.4028235e38, -1.1754944e-38, 1e-4, 0.1, -1234.5677], dtype=np.float32
    )
    longest = max(len(json.dumps(v)) for v in values.astype(np.float64).tolist()) + 2
    assert longest <= FULL_PRECISION_BYTES_PER_VALUE


def test_decimals_bound_counts_the_digits_needed():
    m = ElevationMap(FRAME, np.full(FRAME.shape, -452.123))
    assert bytes_per_cell_bound({"e": m}, decimals=3) == len("-452.123, ")


@pytest.mark.parametrize("decimals", [None, 2])
def test_tiles_stay_under_the_limit_and_reassemble_exactly(decimals):
    layers = _layers()
    msgs = map_messages(
        layers, stamp_ns=10, revision=4, max_message_bytes=30_000, decimals=decimals
    )
    assert msgs.whole is None and len(msgs.tiles) >= 3
    assert all(_size(t) <= 30_000 for t in msgs.tile_texts)
    assembler = TileAssembler()
    tiles = [json.loads(json.dumps(t)) for t in msgs.tiles]
    results = [assembler.add_tile(k, t) for k, t in reversed(list(enumerate(tiles)))]
    assert results == [None] * len(tiles)  # nothing before the manifest
    received = assembler.add_manifest(
        manifest_from_msg(json.loads(json.dumps(manifest_msg(msgs.manifest))))
    )
    assert received is not None and received.revision == 4 and received.tile_count == len(tiles)
    assert received.maps.frame == FRAME
    for name, m in layers.items():
        expected = (
            m.z_m
            if decimals is None
            else np.round(m.z_m.astype(np.float64), decimals).astype(np.float32)
        )
        assert np.array_equal(received.maps.layers[name], expected, equal_nan=True)


def test_only_newer_complete_maps_are_delivered():
    layers = _layers()
    old = map_messages(layers, stamp_ns=1, max_message_bytes=100_000)
    new = map_messages(layers, stamp_ns=2, max_message_bytes=100_000)
    assembler = TileAssembler()
    assembler.add_manifest(new.manifest)
    for k, t in enumerate(new.tiles[:-1]):
        assert assembler.add_tile(k, t) is None
    assert assembler.add_tile(len(new.tiles) - 1, new.tiles[-1]).maps.stamp_ns == 2
    assert assembler.add_manifest(old.manifest) is None
    assert assembler.add_tile(0, old.tiles[0]) is None
    assert assembler.add_whole(map_messages(layers, stamp_ns=2).whole) is None
    whole = assembler.add_whole(map_messages(layers, stamp_ns=3).whole)
    assert whole.maps.stamp_ns == 3 and whole.maps.map("elevation").equals(
        ElevationMap(MapFrame(100.0, 200.0, 0.25, rows=60, cols=90), layers["elevation"].z_m)
    )


def test_whole_map_takes_the_crs_of_its_manifest():
    msgs = map_messages(_layers(), stamp_ns=7)
    assembler = TileAssembler()
    assert assembler.add_manifest(msgs.manifest) is None
    assert assembler.add_whole(msgs.whole).maps.frame == FRAME


def test_a_limit_too_small_for_one_cell_is_refused():
    with pytest.raises(TileError, match="max_message_bytes"):
        map_messages(_layers(), stamp_ns=1, max_message_bytes=1000)


def test_a_manifest_of_another_scheme_is_refused():
    with pytest.raises(TileError, match="scheme"):
        manifest_from_msg({"data": json.dumps({"scheme": "other"})})


@pytest.mark.parametrize(
    ("field", "value", "named"),
    [
        ("tiles", [[0, 0, 3]], "tiles"),
        ("tiles", {"0": [0, 0, 3, 4]}, "tiles"),
        ("layers", ["elevation", 7], "layers"),
        ("stamp_ns", "12", "stamp_ns"),
        ("revision", 2.5, "revision"),
    ],
)
def test_a_manifest_with_a_field_of_the_wrong_shape_is_refused_naming_it(field, value, named):
    manifest = dict(map_messages(_layers(), stamp_ns=1, revision=2).manifest)
    manifest[field] = value
    with pytest.raises(TileError, match=named):
        manifest_from_msg({"data": json.dumps(manifest)})


def test_a_manifest_reads_back_as_written():
    manifest = map_messages(_layers(), stamp_ns=5, revision=2, max_message_bytes=40_000).manifest
    assert manifest["tiles"]
    assert manifest_from_msg(json.loads(json.dumps(manifest_msg(manifest)))) == manifest


def test_the_map_goes_whole_exactly_when_its_measured_frame_fits():
    layers = _layers()
    text = map_messages(layers, stamp_ns=5, topic="/d").whole_text
    limit = len(text) + envelope_bytes("/d")
    assert map_messages(layers, stamp_ns=5, topic="/d", max_message_bytes=limit).whole_text == text
    tiled = map_messages(layers, stamp_ns=5, topic="/d", max_message_bytes=limit - 1)
    assert tiled.whole_text is None and len(tiled.tile_texts) == 2
    assert all(_size(t, "/d/tile_1") <= limit - 1 for t in tiled.tile_texts)


def test_tiles_are_runs_of_whole_rows_and_each_an_ordinary_gridmap():
    msgs = map_messages(_layers(), stamp_ns=10, max_message_bytes=30_000)
    blocks = msgs.manifest["tiles"]
    assert [b[1] for b in blocks] == [0] * len(blocks) and {b[3] for b in blocks} == {90}
    assert [b[0] for b in blocks] == [0] + list(np.cumsum([b[2] for b in blocks])[:-1])
    for (_, _, rows, cols), tile in zip(blocks, msgs.tiles, strict=True):
        assert tile["info"]["length_y"] == rows * 0.25 and tile["info"]["length_x"] == cols * 0.25
        assert [d["size"] for d in tile["data"][0]["layout"]["dim"]] == [rows, cols]


def test_the_readme_site_at_a_tenth_of_a_metre_goes_as_one_gridmap_with_four_layers():
    frame = MapFrame(0.0, 0.0, 0.1, rows=300, cols=360)
    rng = np.random.default_rng(1)
    z = ElevationMap(frame, 400.0 + rng.random(frame.shape) * 3.0)
    layers = {
        "desired_elevation": z,
        "part": z.with_z(np.ones(frame.shape)),
        "elevation": z,
        "error": z,
    }
    msgs = map_messages(layers, stamp_ns=1, topic="/design/desired_elevation_map")
    assert msgs.tile_texts == () and msgs.manifest["tiles"] == []
    assert len(msgs.whole_text) < 8_000_000


def test_a_whole_map_before_its_manifest_waits_for_it_when_manifests_are_expected():
    msgs = map_messages(_layers(), stamp_ns=7, revision=12)
    waiting = TileAssembler(expect_manifest=True)
    assert waiting.add_whole(msgs.whole) is None
    assert waiting.add_manifest(msgs.manifest).revision == 12
    plain = TileAssembler()
    assert plain.add_whole(msgs.whole).revision is None
