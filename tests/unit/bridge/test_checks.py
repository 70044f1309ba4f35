"""A machine's messages checked before any work: each refusal names its reason and the limit."""

from __future__ import annotations

import copy
import json
import math
import tracemalloc

import numpy as np
import pytest

from embank.bridge.checks import (
    Box,
    MachineLimits,
    RefusalTally,
    check_manifest,
    check_manifest_bytes,
    check_tile_block,
    gridmap_window,
)
from embank.bridge.errors import InputRefused
from embank.bridge.gridmap import gridmap_msg
from embank.bridge.tiles import SCHEME, TileAssembler, map_messages
from embank.fabrication.machine import Pose2
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

# an LV95 site of 8 x 10 cells of 0.5 m; its machine speaks local coordinates (offset 2683100,
# 1247200): on the wire the site covers x 0..5 m, y 0..4 m
SITE = MapFrame(2683100.0, 1247200.0, 0.5, rows=8, cols=10, crs="EPSG:2056")
LIMITS = MachineLimits.of_site(
    SITE, frame_id="map", offset_m=(2683100.0, 1247200.0, 0.0), max_cells=100
)
WIRE = MapFrame(1.0, 1.0, 0.5, rows=4, cols=6)  # a window of the site, on the wire


def _msg(frame: MapFrame = WIRE, **options) -> dict:
    return gridmap_msg({"elevation": ElevationMap(frame, np.full(frame.shape, 451.0))}, **options)


def _reason(call) -> InputRefused:
    with pytest.raises(InputRefused) as caught:
        call()
    return caught.value


def test_the_site_on_the_wire_is_its_grid_less_the_offset():
    assert LIMITS.site == Box(0.0, 0.0, 5.0, 4.0)
    assert (LIMITS.frame_id, LIMITS.resolution_m, LIMITS.max_cells) == ("map", 0.5, 100)


def test_a_map_on_the_site_passes_with_its_extent():
    assert gridmap_window(_msg(), LIMITS, what="a map") == (Box(1.0, 1.0, 4.0, 3.0), 4, 6)


def test_a_map_in_another_frame_is_refused_naming_both_frames():
    refused = _reason(lambda: gridmap_window(_msg(frame_id="base_link"), LIMITS, what="a map"))
    assert refused.reason == "frame"
    assert "'map'" in str(refused) and "'base_link'" in str(refused)


@pytest.mark.parametrize("resolution", [0.0, -0.1, math.inf, math.nan, 0.25, "0.5", True])
def test_a_resolution_not_finite_positive_and_the_sites_is_refused(resolution):
    msg = _msg()
    msg["info"]["resolution"] = resolution
    refused = _reason(lambda: gridmap_window(msg, LIMITS, what="a map"))
    assert refused.reason == "resolution" and "resolution" in str(refused)


@pytest.mark.parametrize("axis", ["x", "y"])
@pytest.mark.parametrize("value", [math.nan, math.inf, None, "1"])
def test_a_position_that_is_not_a_finite_number_is_refused(axis, value):
    msg = _msg()
    msg["info"]["pose"]["position"][axis] = value
    assert _reason(lambda: gridmap_window(msg, LIMITS, what="a map")).reason == "position"


@pytest.mark.parametrize(
    "frame",
    [
        MapFrame(100.0, 1.0, 0.5, rows=4, cols=6),  # east of the site
        MapFrame(2683101.0, 1247201.0, 0.5, rows=4, cols=6),  # in CRS, not local, numbers
        MapFrame(-9.0, 1.0, 0.5, rows=4, cols=16),  # reaching 10.5 m past the west edge
        MapFrame(-9.0, -9.0, 0.5, rows=4, cols=4),  # in the margin, touching nothing
    ],
)
def test_a_window_off_the_site_is_refused_naming_the_site(frame):
    refused = _reason(lambda: gridmap_window(_msg(frame), LIMITS, what="a map"))
    assert refused.reason == "off_site" and "x 0..5 m, y 0..4 m" in str(refused)


def test_a_map_over_max_cells_is_refused_before_its_data_is_read():
    msg = _msg(MapFrame(0.0, 0.0, 0.5, rows=8, cols=10))
    msg["data"][0]["data"] = None  # never looked at: the size is refused first
    tight = MachineLimits(frame_id="map", max_cells=79)
    refused = _reason(lambda: gridmap_window(msg, tight, what="a map"))
    assert refused.reason == "size" and "8 x 10 = 80 cells" in str(refused) and "79" in str(refused)


@pytest.mark.parametrize(
    "spoil",
    [
        lambda m: m["data"][0]["layout"]["dim"].reverse(),
        lambda m: m["data"][0]["layout"]["dim"][0].update(size=0),
        lambda m: m["data"][0]["layout"]["dim"][1].update(size=2.5),
        lambda m: m["data"][0]["data"].pop(),
        lambda m: m.update(layers=[]),
        lambda m: m.update(layers=["elevation", "part"]),
        lambda m: m.update(layers=[f"l{k}" for k in range(9)], data=m["data"] * 9),
        lambda m: m.update(outer_start_index=6),
        lambda m: m["info"].update(length_x=99.0),
        lambda m: m.pop("info"),
    ],
)
def test_a_layout_that_does_not_make_a_grid_is_refused(spoil):
    msg = _msg()
    spoil(msg)
    assert _reason(lambda: gridmap_window(msg, LIMITS, what="a map")).reason == "layout"


def _manifest(frame: dict, tiles: list) -> dict:
    return {
        "scheme": SCHEME,
        "stamp_ns": 5,
        "revision": None,
        "layers": ["elevation"],
        "frame": frame,
        "tiles": tiles,
    }


FRAME_DOC = {"origin_x_m": 0.0, "origin_y_m": 0.0, "resolution_m": 0.5, "rows": 8, "cols": 10}


def test_a_manifest_whose_tiles_cover_its_frame_passes():
    manifest = _manifest(FRAME_DOC, [[0, 0, 4, 10], [4, 0, 4, 10]])
    assert check_manifest(manifest, LIMITS, what="m") == MapFrame(0.0, 0.0, 0.5, 8, 10)


def test_a_manifest_of_50000_tiles_is_refused_on_its_count_and_on_its_bytes():
    blocks = [[0, 0, 1, 1]] * 50_000
    refused = _reason(lambda: check_manifest(_manifest(FRAME_DOC, blocks), LIMITS, what="m"))
    assert refused.reason == "manifest" and "50,000 tiles, over the limit of 1,024" in str(refused)
    text = json.dumps(_manifest(FRAME_DOC, blocks))
    refused = _reason(lambda: check_manifest_bytes({"data": text}, LIMITS, what="m"))
    assert refused.reason == "manifest" and "65,536 bytes" in str(refused)


def test_a_manifest_frame_of_20000_by_20000_is_refused_on_its_cells():
    doc = {**FRAME_DOC, "rows": 20_000, "cols": 20_000}
    big = MachineLimits(frame_id="map", max_cells=16_000_000)
    refused = _reason(lambda: check_manifest(_manifest(doc, [[0, 0, 1, 1]]), big, what="m"))
    assert refused.reason == "size" and "400,000,000 cells" in str(refused)


@pytest.mark.parametrize(
    ("tiles", "says"),
    [
        ([[0, 0, 1, 1]], "hold 1 cells, the frame 80"),
        ([[0, 0, 8, 11]], "not inside"),
        ([[-1, 0, 9, 10]], "not inside"),
        ([[0, 0, 8, 10.0]], "not inside"),
    ],
)
def test_a_manifest_whose_tiles_do_not_cover_its_frame_is_refused(tiles, says):
    refused = _reason(lambda: check_manifest(_manifest(FRAME_DOC, tiles), LIMITS, what="m"))
    assert refused.reason == "manifest" and says in str(refused)


def test_a_manifest_off_the_site_or_at_another_resolution_is_refused():
    off = {**FRAME_DOC, "origin_x_m": 50.0}
    assert (
        _reason(lambda: check_manifest(_manifest(off, []), LIMITS, what="m")).reason == "off_site"
    )
    coarse = {**FRAME_DOC, "resolution_m": 1.0, "rows": 4, "cols": 5}
    refused = _reason(lambda: check_manifest(_manifest(coarse, []), LIMITS, what="m"))
    assert refused.reason == "resolution"


def test_a_tile_of_another_size_or_layers_than_its_block_is_refused():
    msg = _msg()
    assert check_tile_block(msg, [0, 0, 4, 6], ["elevation"], LIMITS, what="t") is None
    assert (
        _reason(lambda: check_tile_block(msg, [0, 0, 4, 5], ["elevation"], LIMITS, what="t")).reason
        == "tile"
    )
    assert (
        _reason(lambda: check_tile_block(msg, [0, 0, 4, 6], ["z"], LIMITS, what="t")).reason
        == "tile"
    )


def test_a_pose_off_the_site_and_its_margin_is_refused():
    LIMITS.check_pose(Pose2(-9.5, 13.5, 0.0), "a pose")  # within 10 m of the site
    refused = _reason(lambda: LIMITS.check_pose(Pose2(2683118.0, 1247215.0, 0.0), "a pose"))
    assert refused.reason == "off_site" and "2.68312e+06" in str(refused)


def test_the_assembler_refuses_a_huge_manifest_frame_without_allocating_it():
    assembler = TileAssembler(limits=lambda: MachineLimits(frame_id="map"))
    manifest = _manifest({**FRAME_DOC, "rows": 20_000, "cols": 20_000}, [[0, 0, 1, 1]])
    tracemalloc.start()
    try:
        with pytest.raises(InputRefused):
            assembler.add_manifest(manifest)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000 and assembler._manifests == {}


def test_the_assembler_takes_tiles_that_fit_and_refuses_those_that_do_not():
    frame = MapFrame(0.0, 0.0, 0.5, rows=8, cols=10)
    z = np.random.default_rng(0).normal(450.0, 1.0, frame.shape).astype(np.float32)
    layers = {"elevation": ElevationMap(frame, z)}
    msgs = map_messages(layers, stamp_ns=9, max_message_bytes=1300, topic="/t")
    assert msgs.manifest["tiles"] == [[0, 0, 2, 10], [2, 0, 2, 10], [4, 0, 2, 10], [6, 0, 2, 10]]
    assembler = TileAssembler(limits=lambda: LIMITS)
    assert assembler.add_manifest(msgs.manifest) is None
    wrong_layers = copy.deepcopy(msgs.tiles[0])
    wrong_layers["layers"] = ["other"]
    assert _reason(lambda: assembler.add_tile(0, wrong_layers)).reason == "tile"
    assert _reason(lambda: assembler.add_tile(7, msgs.tiles[0])).reason == "tile"
    received = None
    for k, tile in enumerate(msgs.tiles):
        received = assembler.add_tile(k, tile)
    assert received is not None and np.array_equal(received.maps.layers["elevation"], z)


def test_a_tally_counts_by_reason_keeps_the_last_and_tells_its_listeners():
    heard: list[str] = []
    tally = RefusalTally((heard.append,))
    tally.add(InputRefused("frame", "a map: header.frame_id must be 'map', got 'odom'"))
    tally.add(InputRefused("size", "too big"))
    tally.add(InputRefused("frame", "again"))
    snap = tally.snapshot()
    assert dict(snap.counts) == {"frame": 2, "size": 1} and heard == ["frame", "size", "frame"]
    assert (snap.last.reason, snap.last.detail) == ("frame", "again")
    assert snap.as_dict()["last_refusal"]["reason"] == "frame"
