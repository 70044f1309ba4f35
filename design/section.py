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

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from embank.design.band_terrain import BandTerrain
from embank.design.spec import SECTION_FIELDS, EmbankmentSpec
from embank.terrain.parts import Part


def _tan(slope_deg):
    return np.tan(np.radians(slope_deg))


def _pick(value, index):
    """value[index] of a per-cell array; a scalar (a parameter constant along s) as it is."""
    return value if np.ndim(value) == 0 else value[index]


def _values_at(parameter, s_m):
    """A parameter at stations s_m: a float64 scalar where it is constant along s.

    Every use is elementwise (broadcast), so the scalar gives the same bits as the full
    array of it would, without building and reading that array.
    """
    if not parameter.is_table and parameter.amplitude == 0.0:
        return np.float64(parameter.base)
    return parameter.at(s_m)


def swale_side(terrain_z, d_m, e_m, z0_m, *, depth_m, bottom_m, tan_side):
    """(z, part) of cells with d < 0: swale bottom (exact), then the side slope (cut only)."""
    z_bottom = z0_m - depth_m
    on_bottom = -d_m <= bottom_m
    swale = z_bottom + np.maximum(-d_m - bottom_m, 0.0) * tan_side
    fill = np.where(on_bottom, swale - e_m * tan_side, -np.inf)
    cut = swale + e_m * tan_side
    return _combine(terrain_z, fill, cut, np.full(d_m.shape, Part.SWALE, dtype=np.uint8))


# the free parameter -> the EmbankmentCells field it leaves open (None)
_CELLS_FIELD = {
    "crest.height_m": "height_m",
    "crest.width_m": "width_m",
    "back_face.slope_deg": "tan_back",
}


@dataclass(frozen=True, eq=False)
class EmbankmentCells:
    """What the embankment side of the section needs per cell, the free parameter aside."""

    terrain_z: np.ndarray
    d_m: np.ndarray
    e_m: np.ndarray
    z0_m: np.ndarray
    depth_m: np.ndarray
    front_m: np.ndarray  # front face height: swale bottom + d tan(front)
    tan_front: np.ndarray
    tan_side: np.ndarray
    height_m: np.ndarray | None  # None where it is the free parameter
    width_m: np.ndarray | None
    tan_back: np.ndarray | None
    # precomputed per cell, the same in every evaluation: terrain known, e tan(side), e tan(back)
    known: np.ndarray | None = None
    e_tan_side: np.ndarray | None = None
    e_tan_back: np.ndarray | None = None  # of the spec's back slope

    @classmethod
    def of(cls, terrain_z, d_m, e_m, z0_m, p: dict, *, free: str | None = None) -> EmbankmentCells:
        tan_front = _tan(p["front_face.slope_deg"])
        depth = p["swale.depth_m"]
        tan_side = _tan(p["swale.side_slope_deg"])
        tan_back = None if free == "back_face.slope_deg" else _tan(p["back_face.slope_deg"])
        return cls(
            terrain_z,
            d_m,
            e_m,
            z0_m,
            depth,
            (z0_m - depth) + d_m * tan_front,
            tan_front,
            tan_side,
            None if free == "crest.height_m" else p["crest.height_m"],
            None if free == "crest.width_m" else p["crest.width_m"],
            tan_back,
            ~np.isnan(terrain_z),
            e_m * tan_side,
            None if tan_back is None else e_m * tan_back,
        )

    def subset(self, keep: np.ndarray | slice) -> EmbankmentCells:
        """The same for the cells where keep is True (or at indices, or in a slice: views)."""
        values: dict[str, Any] = {
            k: (None if v is None else _pick(v, keep)) for k, v in vars(self).items()
        }
        return EmbankmentCells(**values)

    def surface(self, *, height_m=None, width_m=None, tan_back=None, labels: bool = True):
        """(z, part or footprint mask): min of front face, crest and back face, then tie-in."""
        height = self.height_m if height_m is None else height_m
        width = self.width_m if width_m is None else width_m
        tb = self.tan_back if tan_back is None else tan_back
        z_crest = self.z0_m + height
        reach = (height + self.depth_m) / self.tan_front + width  # end of the crest
        # in place, operand for operand the expressions of the docstring (same bits)
        back = self.d_m - reach
        back *= tb
        np.subtract(z_crest, back, out=back)  # z_crest - (d - reach) tb
        emb = np.minimum(self.front_m, z_crest)
        np.minimum(emb, back, out=emb)
        if tan_back is None and self.e_tan_back is not None:
            fill = emb - self.e_tan_back
        else:
            fill = self.e_m * tb
            np.subtract(emb, fill, out=fill)  # emb - e tb
        if self.e_tan_side is not None:
            cut = emb + self.e_tan_side
        else:
            cut = self.e_m * self.tan_side
            cut += emb  # emb + e tan_side
        cut[~(self.d_m <= reach)] = np.inf
        if not labels:
            return _combine(self.terrain_z, fill, cut, None, known=self.known)
        part = np.full(emb.shape, Part.BACK_FACE, dtype=np.uint8)
        part[emb == z_crest] = Part.CREST
        part[emb == self.front_m] = Part.FRONT_FACE
        return _combine(self.terrain_z, fill, cut, part, known=self.known)


def _combine(terrain_z, fill, cut, part, *, known=None):
    """Fill is a max, cut a min with the terrain; where fill == cut the design replaces it.

    Returns (z, part) with OUTSIDE where the terrain stays, or (z, changed) when part is None.
    fill, cut and part are consumed (overwritten); known: ~isnan(terrain_z) if at hand.
    """
    core = fill == cut
    z = np.maximum(terrain_z, fill)
    np.minimum(z, cut, out=z)
    np.copyto(z, fill, where=core)
    changed = z != terrain_z
    changed &= ~np.isnan(terrain_z) if known is None else known
    changed |= core
    np.copyto(z, terrain_z, where=~changed)
    if part is None:
        return z, changed
    part[~changed] = Part.OUTSIDE
    return z, part


def evaluate_section(terrain_z, d_m, e_m, z0_m, p: dict) -> tuple[np.ndarray, np.ndarray]:
    """Design heights and parts of cells from the Fig. 5 profile.

    Parameters
    ----------
    terrain_z : (n,) terrain heights [m], NaN = unknown.
    d_m, e_m : (n,) signed offset and overshoot past the line ends [m].
    z0_m : (n,) terrain height at the design line at each cell's station [m].
    p : spec field name -> (n,) value (or a scalar for all cells), for every field of
        design.spec.SECTION_FIELDS.

    Returns
    -------
    z : (n,) float64 design heights, terrain where the cell is outside the footprint.
    part : (n,) uint8 terrain.parts.Part labels.
    """
    z = np.empty(d_m.shape)
    part = np.empty(d_m.shape, dtype=np.uint8)
    left = d_m < 0
    for mask, is_left in ((left, True), (~left, False)):
        q = {k: _pick(v, mask) for k, v in p.items()}
        args = (terrain_z[mask], d_m[mask], e_m[mask], z0_m[mask])
        if is_left:
            z_side, part_side = swale_side(
                *args,
                depth_m=q["swale.depth_m"],
                bottom_m=q["swale.bottom_width_m"],
                tan_side=_tan(q["swale.side_slope_deg"]),
            )
        else:
            z_side, part_side = EmbankmentCells.of(*args, q).surface()
        z[mask], part[mask] = z_side, part_side
    return z, part


SWALE_FIELDS = ("swale.depth_m", "swale.bottom_width_m", "swale.side_slope_deg")
CHUNK_CELLS = 16384  # 128 KiB of float64: a dozen temporaries fit a core's L2 cache


def chunks(n: int, size: int = CHUNK_CELLS) -> list[slice]:
    """Slices of at most size covering range(n) in order."""
    return [slice(start, min(start + size, n)) for start in range(0, n, size)]


@dataclass(frozen=True, eq=False)
class SectionModel:
    """The band cells of a design, split into those the free parameter can change and the rest.

    Every free parameter acts on the embankment side only and monotonically (a higher or
    wider crest, a gentler back face only raise it), so the swale side is computed once
    (``static_*``) and the root finder re-evaluates only the embankment side's ``var``
    cells; the ``narrow_*`` heights and parts at the narrowest value let it drop the cells
    that stay the same up to the widest value it has evaluated (design.balance).

    flat : flat indices (into the whole frame) of the band cells.
    static_index, static_z, static_part : indices into the band arrays, heights and parts
        of the cells the free parameter never changes (the swale side's).
    var : indices into the band arrays of the cells that depend on the free parameter (the
        embankment side's, terrain.right).
    narrow_value : the narrowest value of the free parameter (bounds and the spec's value).
    narrow_z, narrow_part : heights and parts of the var cells at narrow_value.
    """

    flat: np.ndarray
    static_index: np.ndarray
    static_z: np.ndarray
    static_part: np.ndarray
    t0_band: np.ndarray  # original terrain of the band cells, float64
    var: np.ndarray
    cells: EmbankmentCells  # of the var cells, without the free parameter
    free_parameter: str
    var_modulation: np.ndarray  # value(s) - base of the free parameter, per var cell
    narrow_value: float
    narrow_z: np.ndarray
    narrow_part: np.ndarray

    def surface_var(self, free_value: float, *, labels: bool = True):
        """(heights, parts) of the var cells for one value; (heights, footprint) without labels.

        Evaluated CHUNK_CELLS cells at a time, so that the temporaries of the dozen
        elementwise steps stay in the processor's cache (the same bits as in one go).
        """
        n = self.var.size
        if n <= CHUNK_CELLS:
            return self._surface_var(free_value, labels)
        z = np.empty(n)
        second = np.empty(n, dtype=np.uint8 if labels else bool)
        for sl in chunks(n):
            z[sl], second[sl] = self.subset(sl)._surface_var(free_value, labels)
        return z, second

    def _surface_var(self, free_value: float, labels: bool):
        value = free_value + self.var_modulation
        if self.free_parameter == "crest.height_m":
            return self.cells.surface(height_m=value, labels=labels)
        if self.free_parameter == "crest.width_m":
            return self.cells.surface(width_m=value, labels=labels)
        return self.cells.surface(tan_back=_tan(value), labels=labels)

    def wider(self, value: float, than: float) -> bool:
        """Whether value makes a larger embankment than than (farther from the narrowest)."""
        return abs(value - self.narrow_value) > abs(than - self.narrow_value)

    def subset(self, keep: np.ndarray | slice) -> SectionModel:
        """The model restricted to the var cells where keep is True, or to indices or a slice
        of them (views) (for the root finder only)."""
        return replace(
            self,
            var=self.var[keep],
            cells=self.cells.subset(keep),
            var_modulation=_pick(self.var_modulation, keep),
            narrow_z=self.narrow_z[keep],
            narrow_part=self.narrow_part[keep],
        )

    def assemble(self, z_var: np.ndarray, part_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Heights and parts of all band cells given those of the var cells."""
        z, part = np.empty(self.flat.size), np.empty(self.flat.size, dtype=np.uint8)
        z[self.static_index], part[self.static_index] = self.static_z, self.static_part
        z[self.var], part[self.var] = z_var, part_var
        return z, part

    def surface(self, free_value: float) -> tuple[np.ndarray, np.ndarray]:
        """(heights, parts) of all band cells for one value of the free parameter."""
        return self.assemble(*self.surface_var(free_value))


def swale_cells(spec: EmbankmentSpec, terrain: BandTerrain) -> tuple[np.ndarray, np.ndarray]:
    """(z, part) of the swale side's cells (terrain.left order): the same for every value of
    the free parameter and of the embankment side's parameters (SWALE_FIELDS only)."""
    left = terrain.left

    def swale(field):  # each side evaluates the parameters it uses, at its own cells
        return _values_at(spec.parameter(field), left.s_m)

    depth, bottom = swale("swale.depth_m"), swale("swale.bottom_width_m")
    tan_side = _tan(swale("swale.side_slope_deg"))
    z = np.empty(left.index.size)
    part = np.empty(left.index.size, dtype=np.uint8)
    for sl in chunks(z.size):  # in cache-sized pieces, as surface_var
        z[sl], part[sl] = swale_side(
            left.terrain_z[sl],
            left.d_m[sl],
            left.e_m[sl],
            left.z0_m[sl],
            depth_m=_pick(depth, sl),
            bottom_m=_pick(bottom, sl),
            tan_side=_pick(tan_side, sl),
        )
    return z, part


def build_section_model(
    spec: EmbankmentSpec,
    terrain: BandTerrain,
    *,
    swale: tuple[np.ndarray, np.ndarray] | None = None,
) -> SectionModel:
    """Precompute the per-cell parameters of a spec on the band cells and the static cells.

    terrain : the band of the spec's line on the original map (design.band_terrain).
    swale : swale_cells(spec, terrain) when the caller has it (a cache), else made here.
    """
    free = spec.balance.free_parameter
    base = spec.parameter(free).base
    left, right = terrain.left, terrain.right  # the sides as evaluate_section splits them
    swale_z, swale_part = swale_cells(spec, terrain) if swale is None else swale
    q = {
        field: _values_at(spec.parameter(field), right.s_m)
        for field in SECTION_FIELDS
        if field != "swale.bottom_width_m"
    }
    full = EmbankmentCells.of(right.terrain_z, right.d_m, right.e_m, right.z0_m, q)
    left_open: dict[str, Any] = {_CELLS_FIELD[free]: None}  # one of the optional fields
    cells = replace(full, **left_open)
    low, high = spec.balance.bounds
    gentle = free == "back_face.slope_deg"  # a lower slope means a larger embankment
    narrowest = max(high, base) if gentle else min(low, base)
    model = SectionModel(
        terrain.flat,
        left.index,
        swale_z,
        swale_part,
        terrain.t0_m,
        right.index,
        cells,
        free,
        q[free] - base,
        float(narrowest),
        np.empty(0),  # narrow_z, narrow_part: made with the model just below
        np.empty(0, dtype=np.uint8),
    )
    # every embankment-side cell is var; those the free parameter never changes (outside the
    # widest footprint, the front face below the lowest crest) are equal at the narrowest
    # and the widest value the root finder evaluates, which drops them (design.balance)
    narrow_z, narrow_part = model.surface_var(narrowest)
    return replace(model, narrow_z=narrow_z, narrow_part=narrow_part)
