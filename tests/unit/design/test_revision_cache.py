"""RevisionCache: an explicit cache the caller owns; compute_revision is the same with or without it."""

import numpy as np
import pytest

from embank.design.overrides import spec_with_overrides
from embank.design.revision import compute_revision, spec_band_terrain
from embank.design.revision_cache import RevisionCache
from embank.design.spec import parse_spec
from embank.design.synthetic import partially_built_map, s_curve_line, s_curve_spec_doc


def _same(a, b) -> None:
    assert np.array_equal(a.desired.z_m.view(np.uint32), b.desired.z_m.view(np.uint32))
    assert np.array_equal(a.part, b.part)
    assert a.volumes == b.volumes
    assert a.free_value == b.free_value


def test_a_cached_revision_equals_the_uncached_one_bit_for_bit(site, first_revision):
    current, _ = partially_built_map(site, first_revision)
    cache = RevisionCache()
    cold = compute_revision(s_curve_spec_doc(), site, current, cache=cache)
    warm = compute_revision(s_curve_spec_doc(), site, current, cache=cache)
    _same(cold, compute_revision(s_curve_spec_doc(), site, current))
    _same(warm, cold)


SLIDER = (  # section parameters a slider moves, free parameters and bounds
    {"crest.width_m": {"value": 1.1}},
    {"swale.depth_m": 0.3, "swale.bottom_width_m": 1.0},
    {"front_face.slope_deg": 30.0, "back_face.slope_deg": 24.0},
    {
        "balance.free_parameter": "crest.width_m",
        "balance.bounds": [0.1, 3.0],
        "crest.height_m": 0.5,
    },
    {
        "balance.free_parameter": "back_face.slope_deg",
        "balance.bounds": [10.0, 38.0],
        "crest.height_m": 0.5,
    },
)


@pytest.mark.parametrize("overrides", SLIDER)
def test_a_moved_section_parameter_reuses_the_band_terrain_bit_for_bit(
    site, first_revision, overrides
):
    current, _ = partially_built_map(site, first_revision)
    cache = RevisionCache()
    before = compute_revision(s_curve_spec_doc(), site, current, cache=cache)
    moved_doc = spec_with_overrides(s_curve_spec_doc(), overrides)
    moved = compute_revision(moved_doc, site, current, cache=cache)
    _same(moved, compute_revision(moved_doc, site, current))
    assert moved.balanced and moved.free_value != before.free_value
    kept = spec_band_terrain(parse_spec(s_curve_spec_doc()), site, cache=cache)
    assert spec_band_terrain(parse_spec(moved_doc), site, cache=cache) is kept


@pytest.mark.parametrize(
    "change",
    (
        {"design_line": {"points": (s_curve_line() + [0.3, -0.2]).round(4).tolist()}},
        {"extent.terrain_smoothing_m": 3.0},
        {"extent.max_offset_m": 9.0},
    ),
)
def test_a_moved_line_or_extent_makes_a_new_band_terrain_bit_for_bit(site, change):
    cache = RevisionCache()
    compute_revision(s_curve_spec_doc(), site, site, cache=cache)
    kept = spec_band_terrain(parse_spec(s_curve_spec_doc()), site, cache=cache)
    moved_doc = spec_with_overrides(s_curve_spec_doc(), change)
    moved = compute_revision(moved_doc, site, site, cache=cache)
    _same(moved, compute_revision(moved_doc, site, site))
    assert spec_band_terrain(parse_spec(moved_doc), site, cache=cache) is not kept


def test_another_original_makes_a_new_band_terrain_bit_for_bit(site, first_revision):
    """The same line on other heights: z0 and the terrain of the band are made again."""
    cache = RevisionCache()
    compute_revision(s_curve_spec_doc(), site, site, cache=cache)
    other, _ = partially_built_map(site, first_revision)
    moved_doc = spec_with_overrides(s_curve_spec_doc(), {"crest.width_m": {"value": 1.1}})
    again = compute_revision(moved_doc, other, other, cache=cache)
    _same(again, compute_revision(moved_doc, other, other))


def test_a_later_survey_makes_a_new_band_soil_bit_for_bit(site, first_revision):
    """The current map on the band is kept per (original, current): a new survey misses."""
    cache = RevisionCache()
    early, _ = partially_built_map(site, first_revision, built_share=1 / 3)
    late, _ = partially_built_map(site, first_revision)
    for current in (site, early, late, site.with_z(late.z_m.copy())):
        cached = compute_revision(s_curve_spec_doc(), site, current, cache=cache)
        _same(cached, compute_revision(s_curve_spec_doc(), site, current))


def test_a_model_is_built_once_per_spec_and_original():
    cache = RevisionCache()
    original = np.zeros(4, dtype=np.float32)
    from embank.terrain.elevation_map import ElevationMap
    from embank.terrain.frame import MapFrame

    site = ElevationMap(MapFrame(0.0, 0.0, 1.0, 2, 2), original.reshape(2, 2))
    built = []
    for _ in range(3):
        cache.model("spec", site, lambda: built.append(1) or "model")
    assert built == [1]


def test_an_original_with_the_same_sample_but_other_heights_is_rebuilt():
    """The key samples the heights; a hit is confirmed bit for bit against the kept map."""
    from embank.terrain.elevation_map import ElevationMap
    from embank.terrain.frame import MapFrame

    frame = MapFrame(0.0, 0.0, 1.0, 100, 100)  # 10 000 cells: the key samples every 2nd
    a = ElevationMap(frame, np.zeros((100, 100), dtype=np.float32))
    z = np.zeros((100, 100), dtype=np.float32)
    z.ravel()[1] = 1.0  # not in the sample
    b = ElevationMap(frame, z)
    cache = RevisionCache()
    assert cache.model("spec", a, lambda: "model of a") == "model of a"
    assert cache.model("spec", b, lambda: "model of b") == "model of b"


def test_the_cache_keeps_at_most_its_capacity():
    cache = RevisionCache(capacity=2)
    made = []
    for key in ("a", "b", "c", "a"):
        cache.band(key, lambda key=key: made.append(key) or key)
    assert made == ["a", "b", "c", "a"]  # "a" fell out when "c" came in


def test_capacity_below_one_is_refused():
    with pytest.raises(ValueError, match="capacity must be >= 1, got 0"):
        RevisionCache(capacity=0)


def test_a_later_survey_reuses_the_models_narrowing_and_balances_bit_for_bit(
    site, first_revision, monkeypatch
):
    """The balance's first evaluation narrows the model at a value that depends on the spec
    only: the cache keeps that narrowing with the model, a later survey (another current map)
    reuses it, and its revision is the uncached one bit for bit."""
    from embank.design import balance

    made = []
    narrowing = balance.narrowing
    monkeypatch.setattr(
        balance, "narrowing", lambda model, value: made.append(value) or narrowing(model, value)
    )
    current, _ = partially_built_map(site, first_revision)
    cache = RevisionCache()
    first = compute_revision(s_curve_spec_doc(), site, site, cache=cache)
    later = compute_revision(s_curve_spec_doc(), site, current, cache=cache)
    assert len(made) == 1
    assert later.free_value != first.free_value  # the later survey balances elsewhere
    _same(later, compute_revision(s_curve_spec_doc(), site, current))
    _same(first, first_revision)
    assert len(made) == 2  # the uncached revision narrows for itself
