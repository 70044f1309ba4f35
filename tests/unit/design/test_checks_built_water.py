"""The built surface's water is worked out once per survey: the design checks of every design
of a site read its ponds from one filling of the survey's map (RevisionCache.built_water),
each design the ponds touching its own footprint, as the checks without a cache find them."""

from __future__ import annotations

import numpy as np
import pytest

from embank.design import checks as checks_module
from embank.design.checks import design_checks
from embank.design.revision import compute_revision
from embank.design.revision_cache import BUILT_SURVEYS, RevisionCache
from embank.design.spec import parse_spec
from embank.service.pipeline.engine import DesignPackageEngine
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from tests.support.swale_specs import swale_spec

RES_M, ROWS, COLS = 0.2, 100, 120  # 24 m x 20 m, falling 2 % to the west
# two designs heading west, their swales south of their lines
SPECS = (swale_spec([[20.0, 5.0], [3.0, 5.0]]), swale_spec([[20.0, 15.0], [3.0, 15.0]]))
# a 10 cm dent in the swale of each design: (x, y) [m]
DENTS = ((10.0, 4.5), (12.0, 14.5))


def ground() -> ElevationMap:
    frame = MapFrame(0.0, 0.0, RES_M, ROWS, COLS)
    return ElevationMap.from_function(frame, lambda x, y: 100.0 + 0.02 * x + 0.0 * y)


def built(site: ElevationMap, lowered_m: float = 0.0) -> ElevationMap:
    """The ground with a dent 10 cm deep and 1.6 m wide at each of DENTS, lowered by lowered_m."""

    def dented(x, y):
        z = 100.0 + 0.02 * x - lowered_m
        for dx, dy in DENTS:
            r = np.hypot(x - dx, y - dy)
            z = z - np.where(r < 0.8, 0.1 * (1.0 - r / 0.8), 0.0)
        return z

    return ElevationMap.from_function(site.frame, dented)


@pytest.fixture(scope="module")
def revisions():
    site = ground()
    return site, [compute_revision(doc, site, site) for doc in SPECS]


@pytest.fixture
def fillings(monkeypatch):
    """The surfaces design.checks fills, in order."""
    filled: list[ElevationMap] = []
    fill = checks_module.filled_surface

    def counted(surface):
        filled.append(surface)
        return fill(surface)

    monkeypatch.setattr(checks_module, "filled_surface", counted)
    return filled


def test_two_designs_of_a_site_fill_its_survey_once(revisions, fillings):
    site, (first, second) = revisions
    survey = built(site)
    uncached = [
        design_checks(parse_spec(doc), rev, current=survey).report
        for doc, rev in zip(SPECS, (first, second), strict=True)
    ]
    assert len(fillings) == 2  # one filling per design without a cache
    cache = RevisionCache()
    reports = [
        design_checks(parse_spec(doc), rev, current=survey, cache=cache).report
        for doc, rev in zip(SPECS, (first, second), strict=True)
    ]
    assert len(fillings) == 3  # the second design read the first one's
    assert reports == uncached
    # each design reports the dent in its own swale only
    for report, (x, y) in zip(reports, DENTS, strict=True):
        (pond,) = report["built"]["ponds"]
        assert pond["part"] == "swale"
        assert pond["x_m"] == pytest.approx(x, abs=RES_M) and pond["y_m"] == pytest.approx(
            y, abs=RES_M
        )
    # the same heights in another map object are the same survey; new heights a new one
    design_checks(parse_spec(SPECS[0]), first, current=site.with_z(survey.z_m.copy()), cache=cache)
    assert len(fillings) == 3
    design_checks(parse_spec(SPECS[0]), first, current=built(site, 0.01), cache=cache)
    assert len(fillings) == 4


def test_the_cache_keeps_the_last_surveys_only(revisions, fillings):
    site, (first, _) = revisions
    cache = RevisionCache()
    spec = parse_spec(SPECS[0])
    surveys = [built(site, 0.01 * k) for k in range(BUILT_SURVEYS + 1)]
    for survey in surveys:
        design_checks(spec, first, current=survey, cache=cache)
    design_checks(spec, first, current=surveys[-1], cache=cache)
    assert len(fillings) == BUILT_SURVEYS + 1
    design_checks(spec, first, current=surveys[0], cache=cache)  # dropped: filled again
    assert len(fillings) == BUILT_SURVEYS + 2


def test_the_engine_fills_a_survey_once_for_every_design(revisions, fillings):
    site, designed = revisions
    engine = DesignPackageEngine()
    survey = built(site)
    for doc, rev in zip(SPECS, designed, strict=True):
        report = engine.check_report(
            doc,
            desired=rev.desired,
            part=rev.part,
            design_line_xy=rev.design_line_xy,
            original=site,
            current=survey,
            free_parameter=rev.free_parameter,
            free_value=rev.free_value,
        )
        assert len(report["built"]["ponds"]) == 1
    assert fillings == [survey]
