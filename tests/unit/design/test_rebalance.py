"""Re-balance mid-build (paper Sect. 4.1, Fig. 17) on the synthetic S-curve site.

The northern two thirds of the S-curve (built first) are built; the soil dug and not yet
placed lies on a heap, except 5 % of the design's cut soil, which was lost (pushed under
the machine). The re-balance lowers the crest along the front face, so that the design
holds 5 % less fill; swale and front-face cells stay unchanged to the bit.
"""

import numpy as np
import pytest

from design.line import station_offset
from design.parts import Part
from design.revision import compute_revision
from design.synthetic import partially_built_map


@pytest.fixture(scope="module")
def build(site, first_revision):
    current, lost_m3 = partially_built_map(site, first_revision)
    return first_revision, current, compute_revision(_doc(), site, current), lost_m3


def _doc():
    from design.synthetic import s_curve_spec_doc

    return s_curve_spec_doc()


def test_lost_soil_lowers_the_crest_and_rebalances(build):
    r0, _, r1, lost_m3 = build
    assert r1.balanced
    assert r1.volumes["unplaced_m3"] == pytest.approx(lost_m3, abs=1e-3)  # the heap holds the rest
    # the new design places 5 % of the cut soil less than the swollen cut it digs
    v = r1.volumes
    assert v["swell_factor"] * v["cut_m3"] - v["fill_m3"] == pytest.approx(lost_m3, abs=0.03)
    assert r1.free_value < r0.free_value - 0.01
    assert abs(r1.imbalance_m3) <= max(1e-3 * r1.volumes["needed_m3"], 0.01)
    # the design now holds less fill: the loss is absorbed behind the front face
    assert r1.volumes["parts"]["back_face"]["fill_m3"] < r0.volumes["parts"]["back_face"]["fill_m3"]
    assert r1.volumes["fill_m3"] < r0.volumes["fill_m3"]


@pytest.mark.parametrize("part", [Part.SWALE, Part.FRONT_FACE])
def test_swale_and_front_face_cells_are_unchanged_to_the_bit(build, part):
    r0, _, r1, _ = build
    cells = r1.part == part
    assert cells.sum() > 1000
    assert np.all(r0.part[cells] == part)
    assert np.array_equal(r1.desired.z_m[cells], r0.desired.z_m[cells])
    if part is Part.SWALE:
        assert np.array_equal(cells, r0.part == part)


def test_front_face_is_truncated_at_the_lower_crest(build):
    r0, _, r1, _ = build
    between_ends = station_offset(r0.desired.frame, r0.design_line_xy).e_m == 0
    lost_face = (r0.part == Part.FRONT_FACE) & (r1.part != Part.FRONT_FACE) & between_ends
    assert lost_face.any()
    assert np.all(
        r1.desired.z_m[lost_face] < r0.desired.z_m[lost_face]
    )  # cut down to the new crest
    assert set(np.unique(r1.part[lost_face])) <= {Part.CREST, Part.BACK_FACE}


def test_current_equal_to_original_gives_the_first_design(site, first_revision):
    r = compute_revision(_doc(), site, site.with_z(site.z_m.copy()))
    assert r.desired.equals(first_revision.desired)
    assert r.free_value == first_revision.free_value


def test_with_the_crest_width_free_the_whole_front_face_stays(site, build):
    from design.synthetic import s_curve_spec_doc

    _, current, _, _ = build
    doc = s_curve_spec_doc()
    doc["crest"]["height_m"]["value"] = 0.45
    doc["balance"] = {"free_parameter": "crest.width_m", "bounds": [0.0, 6.0]}
    first = compute_revision(doc, site, site)
    again = compute_revision(doc, site, current)
    assert first.balanced and again.balanced
    assert again.free_value < first.free_value  # a narrower crest (dxC) absorbs the loss
    for part in (Part.SWALE, Part.FRONT_FACE):
        cells = first.part == part
        assert np.array_equal(cells, again.part == part)
        assert np.array_equal(first.desired.z_m[cells], again.desired.z_m[cells])
