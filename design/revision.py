"""compute_revision: the design (first survey) or the re-balanced design (later surveys) on a map.

The same function serves both cases: the design is always built on the original terrain,
with z0 from it, so the swale and the front face cells below the crest come out bit for bit
the same whatever the free parameter; the balance counts the soil of the current map
(design.balance). Lowering the crest truncates the front face, and the back face moves in
behind it (paper Sect. 4.1, Fig. 17).

Pure: no module state. A caller revising one design repeatedly passes a
design.revision_cache.RevisionCache it owns, so later surveys reuse the section model.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from embank.design.balance import SoilState, cell_budget_m3, solve_balance
from embank.design.band_terrain import BandTerrain, band_terrain
from embank.design.errors import SpecError
from embank.design.line import station_band
from embank.design.result import PartVolumes, RevisionResult, Volumes
from embank.design.revision_cache import RevisionCache
from embank.design.section import SWALE_FIELDS, build_section_model, swale_cells
from embank.design.spec import EmbankmentSpec, MeshPlanSpec, parse_spec
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.parts import Part
from embank.terrain.volumes import cut_fill_by_label_m3


def compute_revision(
    spec_doc: dict,
    original: ElevationMap,
    current: ElevationMap,
    *,
    base_dir: str | Path | None = None,
    cache: RevisionCache | None = None,
) -> RevisionResult:
    """Design on original, balanced against the soil of current (current may be original).

    cache: reuse section models across calls (the result is the same with or without it).
    Raises design.errors.SpecError (a ValueError) naming the field of an invalid spec.
    """
    spec = parse_spec(spec_doc, base_dir=base_dir)
    if not current.frame.same_grid(original.frame):
        current = current.resampled_to(original.frame)
    if isinstance(spec, MeshPlanSpec):
        from embank.design.mesh_plan import plan_revision

        return plan_revision(spec, original, current)
    key = _spec_key(spec_doc, base_dir) if cache is not None else None
    return embankment_revision(spec, original, current, spec_key=key, cache=cache)


def embankment_revision(
    spec: EmbankmentSpec,
    original: ElevationMap,
    current: ElevationMap,
    *,
    spec_key: str | None = None,
    cache: RevisionCache | None = None,
) -> RevisionResult:
    """The balanced design of an embankment spec; a cache and spec_key (the spec's canonical
    JSON) let later calls reuse the section model."""
    _check_line_on_map(spec, original)
    terrain = spec_band_terrain(spec, original, cache=cache)
    swale = spec_swale(spec, original, terrain, cache=cache)
    narrowings = None
    if cache is None or spec_key is None:
        model = build_section_model(spec, terrain, swale=(swale.z, swale.part))
    else:
        model = cache.model(
            spec_key,
            original,
            lambda: build_section_model(spec, terrain, swale=(swale.z, swale.part)),
        )
        narrowings = cache.narrowings(spec_key, original)
    static_volumes = swale.cut_m3, swale.fill_m3
    now = spec_band_soil(spec, original, current, terrain, cache=cache)
    moved = now.moved
    swell = spec.soil.swell_factor
    fixed = spec_swale_budget(spec, original, current, terrain, swale, now, cache=cache)
    soil = soil_state(model, now, fixed, swell, cell_area_m2=original.frame.cell_area_m2)
    free = spec.balance.free_parameter
    solution = solve_balance(
        model,
        soil,
        bounds=spec.balance.bounds,
        initial=spec.parameter(free).base,
        enabled=spec.balance.enabled,
        narrowings=narrowings,
    )
    desired, part = _compose(original, terrain, swale, solution)
    # model.cells.terrain_z: the original's float32 heights of the var cells, as float64
    cut, fill = _volumes_by_part(original, model.cells.terrain_z, solution.z, solution.part)
    volumes = volumes_report(
        moved, cut + static_volumes[0], fill + static_volumes[1], spec.soil.swell_factor
    )
    volumes = replace(
        volumes,
        imbalance_m3=solution.imbalance_m3,
        needed_m3=solution.needed_m3,
        available_m3=solution.available_m3,
        free_parameter=free,
        free_value=solution.free_value,
        balanced=solution.balanced,
        message=solution.message,
    )
    line = np.array(spec.line_xy)
    return RevisionResult(
        desired,
        part,
        line,
        volumes,
        free,
        solution.free_value,
        solution.balanced,
        solution.imbalance_m3,
        solution.message,
    )


def _compose(
    original: ElevationMap, terrain: BandTerrain, swale: SwaleSide, solution
) -> tuple[ElevationMap, np.ndarray]:
    """The desired map and the part array: the band cells of the design over the terrain
    (the swale side's cells, and the var cells: the embankment side's)."""
    z = np.array(original.z_m)
    z.ravel()[terrain.left.flat] = swale.z_f32
    z.ravel()[terrain.right.flat] = solution.z.astype(np.float32)
    part = np.zeros(original.frame.shape, dtype=np.uint8)
    part.ravel()[terrain.left.flat] = swale.part
    part.ravel()[terrain.right.flat] = solution.part
    z.flags.writeable = False  # handed over: ElevationMap keeps it without a copy
    return ElevationMap(original.frame, z), part


def _volumes_by_part(original: ElevationMap, t0_m, z_m, part):
    """Cut and fill per Part label of cells: original t0_m, design z_m stored as float32.

    Summed over the footprint's cells only: a label's sum has terms of its own cells only,
    and OUTSIDE's are zeros (the terrain kept), so the sums are those of all the cells.
    """
    inside = np.flatnonzero(part)
    return cut_fill_by_label_m3(
        t0_m[inside],
        np.asarray(z_m[inside], dtype=np.float32),
        part[inside],
        cell_area_m2=original.frame.cell_area_m2,
        n_labels=len(Part),
    )


def _check_line_on_map(spec: EmbankmentSpec, original: ElevationMap) -> None:
    inside = original.frame.contains(spec.line_xy[:, 0], spec.line_xy[:, 1])
    if not inside.all():
        i = int(np.flatnonzero(~inside)[0])
        x, y = spec.line_xy[i]
        raise SpecError("design_line", f"point {i} ({x:g}, {y:g}) lies outside the map")


def _spec_key(spec_doc: dict, base_dir) -> str | None:
    try:
        return json.dumps([spec_doc, str(base_dir)], sort_keys=True)
    except (TypeError, ValueError):
        return None


def spec_band(spec: EmbankmentSpec, frame, *, cache: RevisionCache | None = None):
    """The station band of the spec's line on frame (design.line.station_band), from the cache
    when one is given: revisions and their checks of one design share it."""
    if cache is None:
        return station_band(frame, spec.line_xy, max_offset_m=spec.max_offset_m)
    key = (frame, np.asarray(spec.line_xy).tobytes(), spec.max_offset_m)
    return cache.band(
        key, lambda: station_band(frame, spec.line_xy, max_offset_m=spec.max_offset_m)
    )


def spec_band_terrain(
    spec: EmbankmentSpec, original: ElevationMap, *, cache: RevisionCache | None = None
) -> BandTerrain:
    """The band of the spec's line with z0 and the terrain (design.band_terrain), from the
    cache when one is given, keyed by the line and the extent fields only: every value of the
    section parameters shares it."""
    band = spec_band(spec, original.frame, cache=cache)

    def make() -> BandTerrain:
        return band_terrain(band, original, spec.line_xy, smoothing_m=spec.terrain_smoothing_m)

    if cache is None:
        return make()
    return cache.band_terrain(_line_key(spec), original, make)


def _line_key(spec: EmbankmentSpec) -> tuple:
    """What a band terrain depends on besides the map: the line and the extent fields."""
    return np.asarray(spec.line_xy).tobytes(), spec.max_offset_m, spec.terrain_smoothing_m


def spec_band_soil(
    spec: EmbankmentSpec,
    original: ElevationMap,
    current: ElevationMap,
    terrain: BandTerrain,
    *,
    cache: RevisionCache | None = None,
) -> BandSoil:
    """band_soil of the current map on the spec's band, from the cache when one is given
    (keyed like the band terrain, and by both maps)."""
    if cache is None:
        return band_soil(original, current, terrain)
    make = lambda: band_soil(original, current, terrain)  # noqa: E731
    return cache.band_soil(_line_key(spec), original, current, make)


@dataclass(frozen=True, eq=False)
class SwaleSide:
    """The swale side of a spec on its band terrain (design.section.swale_cells), with the
    cut and fill per Part label of its cells as stored (float32)."""

    z: np.ndarray
    z_f32: np.ndarray  # as stored in the desired map
    part: np.ndarray
    cut_m3: np.ndarray
    fill_m3: np.ndarray


def swale_side_of(spec: EmbankmentSpec, original: ElevationMap, terrain: BandTerrain) -> SwaleSide:
    z, part = swale_cells(spec, terrain)
    z_f32 = z.astype(np.float32)
    cut, fill = _volumes_by_part(original, terrain.left.terrain_z, z_f32, part)
    return SwaleSide(z, z_f32, part, cut, fill)


def _swale_key(spec: EmbankmentSpec) -> tuple:
    """What the swale side depends on besides the map: the band terrain's key, the swale fields."""
    return _line_key(spec), tuple(spec.parameter(f) for f in SWALE_FIELDS)


def spec_swale(
    spec: EmbankmentSpec,
    original: ElevationMap,
    terrain: BandTerrain,
    *,
    cache: RevisionCache | None = None,
) -> SwaleSide:
    """swale_side_of the spec, from the cache when one is given: a moved embankment-side
    parameter or free parameter reuses it."""
    if cache is None:
        return swale_side_of(spec, original, terrain)
    return cache.swale(_swale_key(spec), original, lambda: swale_side_of(spec, original, terrain))


def spec_swale_budget(
    spec: EmbankmentSpec,
    original: ElevationMap,
    current: ElevationMap,
    terrain: BandTerrain,
    swale: SwaleSide,
    now: BandSoil,
    *,
    cache: RevisionCache | None = None,
) -> tuple[float, float]:
    """(needed_m3, available_m3) of the swale side's cells on the current map (the
    section model's static cells), from the cache when one is given."""
    left = terrain.left

    def make() -> tuple[float, float]:
        return cell_budget_m3(
            swale.z,
            swale.part,
            left.terrain_z,
            now.current_z[left.index],
            swell_factor=spec.soil.swell_factor,
            cell_area_m2=original.frame.cell_area_m2,
        )

    if cache is None:
        return make()
    key = ("swale budget", _swale_key(spec), spec.soil.swell_factor)
    return cache.band_soil(key, original, current, make)


@dataclass(frozen=True, eq=False)
class BandSoil:
    """The current map on a band: what the soil state takes besides the section model.

    moved : (cut_m3, fill_m3) of current against original so far (moved_so_far_m3).
    current_z : (n,) float64 current heights of the band cells, unknown ones the original's.
    off_band_m3 : net soil lying off the band (heaps minus holes) [m3].
    """

    moved: tuple[float, float]
    current_z: np.ndarray
    off_band_m3: float


def band_soil(original: ElevationMap, current: ElevationMap, terrain: BandTerrain) -> BandSoil:
    """The current map on the band of terrain; the same for every section of the line."""
    t0_band = terrain.t0_m
    tc_band = current.z_m.ravel()[terrain.flat].astype(np.float64)
    tc_band = np.where(np.isnan(tc_band), t0_band, tc_band)
    # off the band the design is the terrain: the net change there (heaps minus holes) is
    # soil on site; a net sum, since the positive part alone would count sigma / sqrt(2 pi)
    # of phantom soil per cell of zero-mean survey noise (design.balance docstring)
    cut_all, fill_all = moved_so_far_m3(original, current)
    net_band = float(np.nansum(tc_band - t0_band))
    off_band_m3 = fill_all - cut_all - net_band * original.frame.cell_area_m2
    return BandSoil((cut_all, fill_all), tc_band, off_band_m3)


def soil_state(
    model, now: BandSoil, fixed: tuple[float, float], swell: float, *, cell_area_m2: float
) -> SoilState:
    """The soil of the current map: per var cell, and summed for the static band cells and the rest.

    now : the current map on the model's band (band_soil).
    fixed : (needed_m3, available_m3) of the static band cells (spec_swale_budget).
    """
    t0_var, tc_var = model.cells.terrain_z, now.current_z[model.var]
    known = ~np.isnan(t0_var) if model.cells.known is None else model.cells.known
    return SoilState(
        np.where(known, t0_var, 0.0),
        np.where(known, tc_var, 0.0),
        known,
        fixed[0],
        fixed[1] + now.off_band_m3,
        swell,
        cell_area_m2,
    )


def moved_so_far_m3(original: ElevationMap, current: ElevationMap) -> tuple[float, float]:
    """(cut_m3, fill_m3) of current against original over the cells known in both.

    float32 differences of nearby heights are exact (Sterbenz), so this equals the float64
    terrain.volumes result while reading each map once.
    """
    dz = current.z_m - original.z_m
    area = original.frame.cell_area_m2
    fill = float(np.fmax(dz, np.float32(0)).sum(dtype=np.float64)) * area
    cut = -float(np.fmin(dz, np.float32(0)).sum(dtype=np.float64)) * area
    return cut, fill


def volumes_report(
    moved: tuple[float, float],
    cut_by_part: np.ndarray,
    fill_by_part: np.ndarray,
    swell: float,
) -> Volumes:
    """The volumes of a design (cut and fill per Part label) and of the soil moved so far.

    moved : (cut_m3, fill_m3) so far, moved_so_far_m3(original, current).
    cut_by_part, fill_by_part : ndarray of shape (len(Part),), [m3] indexed by Part value.
    unplaced_m3 = swell x cut so far - fill so far: dug and not on the map (in transit or lost).
    """
    cut_done, fill_done = moved
    parts = {
        p.key: PartVolumes(float(cut_by_part[p]), float(fill_by_part[p]))
        for p in Part
        if p is not Part.OUTSIDE
    }
    return Volumes(
        cut_m3=float(cut_by_part.sum()),
        fill_m3=float(fill_by_part.sum()),
        swell_factor=swell,
        cut_so_far_m3=cut_done,
        fill_so_far_m3=fill_done,
        unplaced_m3=swell * cut_done - fill_done,
        parts=parts,
    )
