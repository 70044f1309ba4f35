"""The Fig. 5 cross-section as distance functions on the height field (Docofossor, Sect. 2.2).

Along the signed offset d (d < 0 swale side, d > 0 embankment side, see design.line)::

                                   crest (height h above z0, width dxC)
                                 ______
      side slope       front   /      \\  back face
    \\________________/face   /        \\______ daylight into the terrain
       swale bottom   |     /
     (depth, width dxB) d = 0: the design line, toe of the front face at the swale bottom

z0(s) is the terrain height at the design line (smoothed along s). Each cell gets a fill
surface F and a cut surface C (F <= C) and the design is ``min(max(T, F), C)``: fill is a
max, cut a min with the terrain T. On the swale bottom, the front face and the crest
F = C, so the design replaces the terrain there; the side slope only cuts (F = -inf) and
the back face only fills (C = +inf), which makes both daylight into the terrain. Past the
ends of the line (overshoot e > 0) the surfaces close down at the side and back slopes.
Cells outside the footprint keep the terrain bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from design.parts import Part
from design.spec import SECTION_FIELDS, EmbankmentSpec


@dataclass(frozen=True, eq=False)
class SectionModel:
    """The band cells of a design, split into those the free parameter can change and the rest.

    Every free parameter acts on the embankment side only, and monotonically (a higher or
    wider crest, a gentler back face only grow the fill), so the cells on the swale side and
    those outside the footprint at the largest value are computed once (``static_*``); the
    root finder re-evaluates only the ``var`` cells.

    flat : flat indices (into the whole frame) of the band cells.
    static_z, static_part : heights and parts of all band cells at the spec's value.
    var : indices into the band arrays of the cells that depend on the free parameter.
    """

    flat: np.ndarray
    static_z: np.ndarray
    static_part: np.ndarray
    var: np.ndarray
    var_terrain_z: np.ndarray
    var_d_m: np.ndarray
    var_e_m: np.ndarray
    var_z0_m: np.ndarray
    var_params: dict  # spec field -> float64 value per var cell
    free_parameter: str
    var_modulation: np.ndarray  # value(s) - base of the free parameter, per var cell

    def surface_var(self, free_value: float) -> tuple[np.ndarray, np.ndarray]:
        """(heights float64, parts uint8) of the var cells for one value of the free parameter."""
        p = dict(self.var_params)
        p[self.free_parameter] = free_value + self.var_modulation
        return evaluate_section(self.var_terrain_z, self.var_d_m, self.var_e_m, self.var_z0_m, p)

    def assemble(self, z_var: np.ndarray, part_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Heights and parts of all band cells given those of the var cells."""
        z, part = self.static_z.copy(), self.static_part.copy()
        z[self.var], part[self.var] = z_var, part_var
        return z, part

    def surface(self, free_value: float) -> tuple[np.ndarray, np.ndarray]:
        """(heights, parts) of all band cells for one value of the free parameter."""
        return self.assemble(*self.surface_var(free_value))


def build_section_model(
    spec: EmbankmentSpec, terrain_z: np.ndarray, band_flat: np.ndarray, s_m, d_m, e_m, z0_m
) -> SectionModel:
    """Precompute the per-cell parameters of a spec on the band cells and the static cells."""
    free = spec.balance.free_parameter
    params = {field: spec.parameter(field).at(s_m) for field in SECTION_FIELDS}
    base = spec.parameter(free).base
    modulation = params[free] - base
    low, high = spec.balance.bounds
    # the largest footprint: the gentlest back face, or the highest / widest crest
    widest = min(low, base) if free == "back_face.slope_deg" else max(high, base)
    p_widest = dict(params)
    p_widest[free] = widest + modulation
    _, part_widest = evaluate_section(terrain_z, d_m, e_m, z0_m, p_widest)
    static_z, static_part = evaluate_section(terrain_z, d_m, e_m, z0_m, params)
    var = np.flatnonzero((d_m >= 0) & (part_widest != Part.OUTSIDE))
    var_params = {k: v[var] for k, v in params.items()}
    return SectionModel(
        band_flat,
        static_z,
        static_part,
        var,
        terrain_z[var],
        d_m[var],
        e_m[var],
        z0_m[var],
        var_params,
        free,
        modulation[var],
    )


def evaluate_section(terrain_z, d_m, e_m, z0_m, p: dict) -> tuple[np.ndarray, np.ndarray]:
    """Design heights and parts of cells from the Fig. 5 profile.

    Parameters
    ----------
    terrain_z : (n,) terrain heights [m], NaN = unknown.
    d_m, e_m : (n,) signed offset and overshoot past the line ends [m].
    z0_m : (n,) terrain height at the design line at each cell's station [m].
    p : spec field name -> (n,) value, for every field of design.spec.SECTION_FIELDS.

    Returns
    -------
    z : (n,) float64 design heights, terrain where the cell is outside the footprint.
    part : (n,) uint8 design.parts.Part labels.
    """
    tan_side = np.tan(np.radians(p["swale.side_slope_deg"]))
    tan_front = np.tan(np.radians(p["front_face.slope_deg"]))
    tan_back = np.tan(np.radians(p["back_face.slope_deg"]))
    depth, bottom = p["swale.depth_m"], p["swale.bottom_width_m"]
    height, crest_w = p["crest.height_m"], p["crest.width_m"]
    z_bottom = z0_m - depth
    z_crest = z0_m + height
    left = d_m < 0
    # swale side: bottom, then the side slope rising away from the line
    on_bottom = left & (-d_m <= bottom)
    swale = z_bottom + np.maximum(-d_m - bottom, 0.0) * tan_side
    # embankment side: min of front face, crest and back face (distance-function intersection)
    front = z_bottom + d_m * tan_front
    d_top = (height + depth) / tan_front
    back = z_crest - (d_m - d_top - crest_w) * tan_back
    emb = np.minimum(np.minimum(front, z_crest), back)
    on_emb_core = ~left & (d_m <= d_top + crest_w)
    profile = np.where(left, swale, emb)
    fill = np.where(left & ~on_bottom, -np.inf, profile - e_m * np.where(left, tan_side, tan_back))
    cut = np.where(~left & ~on_emb_core, np.inf, profile + e_m * tan_side)
    core = fill == cut
    z = np.where(core, fill, np.minimum(np.maximum(terrain_z, fill), cut))
    changed = core | (z != terrain_z)
    changed &= ~np.isnan(terrain_z) | core
    part = np.where(
        left,
        Part.SWALE,
        np.where(
            emb == front, Part.FRONT_FACE, np.where(emb == z_crest, Part.CREST, Part.BACK_FACE)
        ),
    )
    part = np.where(changed, part, Part.OUTSIDE).astype(np.uint8)
    z = np.where(changed, z, terrain_z)
    return z, part
