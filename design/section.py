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
    """Everything about the band cells that does not depend on the free parameter.

    flat : flat indices (into the whole frame) of the band cells; the other arrays are per band cell.
    """

    flat: np.ndarray
    terrain_z: np.ndarray  # original terrain, float64, NaN = unknown
    s_m: np.ndarray
    d_m: np.ndarray
    e_m: np.ndarray
    z0_m: np.ndarray
    params: dict  # spec field -> float64 array of its value per band cell
    free_parameter: str
    free_modulation: np.ndarray  # value(s) - base of the free parameter

    def surface(self, free_value: float) -> tuple[np.ndarray, np.ndarray]:
        """(design heights float64, part uint8) of the band cells for one value of the free parameter."""
        p = dict(self.params)
        p[self.free_parameter] = free_value + self.free_modulation
        return evaluate_section(self.terrain_z, self.d_m, self.e_m, self.z0_m, p)


def build_section_model(
    spec: EmbankmentSpec, terrain_z: np.ndarray, band_flat: np.ndarray, s_m, d_m, e_m, z0_m
) -> SectionModel:
    """Precompute the per-cell parameter values of a spec on the band cells."""
    free = spec.balance.free_parameter
    params = {field: spec.parameter(field).at(s_m) for field in SECTION_FIELDS}
    modulation = params[free] - spec.parameter(free).base
    return SectionModel(band_flat, terrain_z, s_m, d_m, e_m, z0_m, params, free, modulation)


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
