"""Cut/fill balance: solve one free parameter so the soil on site matches what the design needs.

Swell convention (everywhere in this project): placed (fill) volume = swell_factor x bank
(cut) volume. Per cell, with original terrain T0, current map Tc and design D:

* needed    = max(D - Tc, 0)                         placed volume still to dump (footprint cells)
* available = max(Tc - max(D, T0), 0)                loose soil above the design (placed earlier)
            + swell * max(min(Tc, T0) - D, 0)        bank soil still to dig, swollen

plus, outside the footprint (where the design is the terrain, D = T0), the net Tc - T0: loose
soil lying there counts, and so does (negatively) a hole there. imbalance = needed - available
(> 0: soil missing). On a first survey (Tc = T0) this is fill - swell x cut; soil lost during
the build (cut, but on the map nowhere) raises it, which the free parameter absorbs (Sect. 4.1).
Balanced when |imbalance| <= max(0.1 % of the needed volume, 0.01 m3).

Survey noise: the current map is a LiDAR map with a few cm of zero-mean noise n on every
cell. Summing only the positive part max(Tc - T0, 0) off the footprint would count
E[max(n, 0)] = sigma / sqrt(2 pi) of phantom loose soil per cell (1.2 cm at sigma = 3 cm, some
m3 on a site), so off the footprint the sum is net: E[n] = 0. On the footprint the budget is
linear in Tc except at the kinks Tc = T0 of cut cells not yet dug (slope 1 above, swell below)
and Tc = D of cut cells dug to the design (swell above, 1 below); each leaves a bias of
+-(swell - 1) sigma / sqrt(2 pi) per cell (0.6 mm at swell 1.05, sigma 3 cm), of opposite signs
for the two, which is the physics of the swell factor and is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from embank.design.errors import DesignError
from embank.design.section import SectionModel, chunks

REL_TOL = 1e-3
ABS_TOL_M3 = 0.01


@dataclass(frozen=True, eq=False)
class SoilState:
    """Heights of the var cells before the build and now; the budget of every other cell."""

    original_z: np.ndarray  # float64 per var cell, 0 where unknown
    current_z: (
        np.ndarray
    )  # float64 per var cell, unknown replaced by original, 0 where that is unknown
    known: np.ndarray  # bool per var cell: the original height is known
    fixed_needed_m3: float  # static band cells
    fixed_available_m3: float  # static band cells and loose soil outside the band
    swell_factor: float
    cell_area_m2: float


@dataclass(frozen=True, eq=False)
class BalanceSolution:
    free_value: float
    balanced: bool
    imbalance_m3: float
    needed_m3: float
    available_m3: float
    z: np.ndarray  # design heights of the var cells
    part: np.ndarray  # parts of the var cells
    evaluations: int
    message: str


def cell_budget_m3(
    design_z, part, original_z, current_z, *, swell_factor: float, cell_area_m2: float
):
    """(needed_m3, available_m3) of cells, as in the module docstring; NaN cells count zero."""
    needed = available = 0.0
    for sl in chunks(design_z.size):  # in cache-sized pieces (design.section.chunks)
        dz, zo = design_z[sl], original_z[sl]
        known = ~np.isnan(dz) & ~np.isnan(zo)
        t0 = np.where(known, zo, 0.0)
        tc = np.where(known, current_z[sl], 0.0)
        more = _budget(
            dz, part[sl], t0, tc, known, swell_factor=swell_factor, cell_area_m2=cell_area_m2
        )
        needed, available = needed + more[0], available + more[1]
    return needed, available


def _budget(design_z, in_design, t0, tc, known, *, swell_factor, cell_area_m2):
    """The budget of cells whose unknown heights are zeroed in t0 and tc (known marks the rest).

    Off the footprint dz = t0, so loose - holes there is the net sum of tc - t0 (module docstring).
    """
    # unknown terrain: the cell counts zero (in place where it can: same values, fewer passes)
    dz = design_z if known.all() else np.where(known, design_z, 0.0)
    short = np.subtract(dz, tc)
    np.maximum(short, 0.0, out=short)  # soil to place; off the footprint: a hole below the terrain
    total_short = float(short.sum())
    inside = in_design if in_design.dtype == bool else in_design != 0
    needed = total_short if inside.all() else float(short[inside].sum())
    holes = total_short - needed
    rest = np.maximum(dz, t0, out=short)
    np.subtract(tc, rest, out=rest)
    loose = float(np.maximum(rest, 0.0, out=rest).sum())
    np.minimum(tc, t0, out=rest)
    rest -= dz
    bank = float(np.maximum(rest, 0.0, out=rest).sum())
    return needed * cell_area_m2, (loose - holes + swell_factor * bank) * cell_area_m2


def soil_budget_m3(
    design_z: np.ndarray, in_design: np.ndarray, soil: SoilState
) -> tuple[float, float]:
    """(needed_m3, available_m3) of the whole map for a design of the var cells.

    in_design : bool footprint (or parts, non-zero inside) of the var cells.
    """
    needed, available = soil.fixed_needed_m3, soil.fixed_available_m3
    for sl in chunks(design_z.size):  # in cache-sized pieces (design.section.chunks)
        more = _budget(
            design_z[sl],
            in_design[sl],
            soil.original_z[sl],
            soil.current_z[sl],
            soil.known[sl],
            swell_factor=soil.swell_factor,
            cell_area_m2=soil.cell_area_m2,
        )
        needed, available = needed + more[0], available + more[1]
    return needed, available


@dataclass(frozen=True, eq=False)
class Narrowing:
    """What narrowed finds of a model at one value whatever the soil: the heights and the
    footprint of every var cell at value, the cells that differ from the narrowest value
    (keep, and their indices) and the model of those cells. Held in a Narrowings of the
    model, a later survey of the design reuses it (its first evaluation is at the same value).
    """

    value: float
    z: np.ndarray
    in_design: np.ndarray
    keep: np.ndarray
    index: np.ndarray
    model: SectionModel


Narrowings = dict[float, Narrowing]  # of one model, by value (the caller's, kept with the model)


def narrowing(model: SectionModel, value: float) -> Narrowing:
    """The model's Narrowing at value (in cache-sized pieces, design.section.chunks)."""
    n = model.var.size
    z, in_design, keep = np.empty(n), np.empty(n, dtype=bool), np.empty(n, dtype=bool)
    for sl in chunks(n):
        piece = model.subset(sl)
        z[sl], in_design[sl] = piece.surface_var(value, labels=False)
        kept = keep[sl]
        np.not_equal(piece.narrow_z, z[sl], out=kept)
        kept |= (piece.narrow_part != 0) != in_design[sl]
    index = np.flatnonzero(keep)
    return Narrowing(value, z, in_design, keep, index, model.subset(index))


def narrowed(
    model: SectionModel, soil: SoilState, value: float, narrowings: Narrowings | None = None
) -> tuple[tuple[float, float], SectionModel, SoilState, np.ndarray]:
    """The budget at value on all var cells, and the model, soil and indices of the cells
    that differ between value and the model's narrowest value.

    z is monotone in the free parameter, so a cell equal at both values is constant in
    between: its budget moves into the fixed sums. Summed in cache-sized pieces
    (design.section.chunks); the model's Narrowing at value comes from narrowings when it
    holds it (the same sums, bit for bit), else it is made and kept there.
    """
    found = None if narrowings is None else narrowings.get(value)
    if found is None:
        found = narrowing(model, value)
        if narrowings is not None:
            narrowings.clear()  # one value per model: its arrays are as large as the model's
            narrowings[value] = found
    needed = available = gone_needed = gone_available = 0.0
    for sl in chunks(model.var.size):
        original_z, current_z, known = soil.original_z[sl], soil.current_z[sl], soil.known[sl]
        more = _budget(
            found.z[sl], found.in_design[sl], original_z, current_z, known, **_soil_constants(soil)
        )
        needed, available = needed + more[0], available + more[1]
        gone = ~found.keep[sl]
        more = _budget(
            model.narrow_z[sl][gone],
            model.narrow_part[sl][gone],
            original_z[gone],
            current_z[gone],
            known[gone],
            **_soil_constants(soil),
        )
        gone_needed, gone_available = gone_needed + more[0], gone_available + more[1]
    index = found.index
    soil_k = SoilState(
        soil.original_z[index],
        soil.current_z[index],
        soil.known[index],
        soil.fixed_needed_m3 + gone_needed,
        soil.fixed_available_m3 + gone_available,
        soil.swell_factor,
        soil.cell_area_m2,
    )
    budget = soil.fixed_needed_m3 + needed, soil.fixed_available_m3 + available
    return budget, found.model, soil_k, index


def _soil_constants(soil: SoilState) -> dict:
    return {"swell_factor": soil.swell_factor, "cell_area_m2": soil.cell_area_m2}


class _Imbalance:
    """imbalance(value) on the fewest cells it can: a value wider than any before runs on all
    var cells and keeps the cells that differ between it and the model's narrowest value
    (narrowed); a narrower value runs on those only. Counts its evaluations."""

    def __init__(self, model: SectionModel, soil: SoilState, narrowings: Narrowings | None):
        self.model, self.soil, self.narrowings = model, soil, narrowings
        self.count = 0
        self._cover: tuple[float, SectionModel, SoilState, np.ndarray] | None = None

    def _on(self, value: float) -> tuple[SectionModel, SoilState, np.ndarray | None]:
        cover = self._cover
        if cover is None or self.model.wider(value, cover[0]):
            return self.model, self.soil, None
        return cover[1], cover[2], cover[3]

    def __call__(self, value: float) -> tuple[float, float]:
        """(imbalance_m3, needed_m3) at value."""
        self.count += 1
        model, soil, keep = self._on(value)
        if keep is None:
            (needed, available), small, small_soil, index = narrowed(
                model, soil, value, self.narrowings
            )
            self._cover = (value, small, small_soil, index)
        else:
            z, in_design = model.surface_var(value, labels=False)
            needed, available = soil_budget_m3(z, in_design, soil)
        return needed - available, needed

    def labelled(self, value: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(z, part, needed_m3, available_m3) of all var cells at value."""
        model, soil, keep = self._on(value)
        z, part = model.surface_var(value)
        needed, available = soil_budget_m3(z, part, soil)
        if keep is not None:  # the dropped cells are constant: their narrowest values
            z_all, part_all = np.array(self.model.narrow_z), np.array(self.model.narrow_part)
            z_all[keep], part_all[keep] = z, part
            z, part = z_all, part_all
        return z, part, needed, available


class _Balanced(DesignError):
    """Raised by the root finder's function at a value within half the tolerance (a signal
    that never leaves solve_balance; in the package's error tree as every raise here)."""

    def __init__(self, value: float):
        super().__init__(value)
        self.value = value


def within_tolerance(imbalance_m3: float, needed_m3: float) -> bool:
    return abs(imbalance_m3) <= max(REL_TOL * abs(needed_m3), ABS_TOL_M3)


def solve_balance(
    model: SectionModel,
    soil: SoilState,
    *,
    bounds: tuple[float, float],
    initial: float,
    enabled: bool = True,
    narrowings: Narrowings | None = None,
) -> BalanceSolution:
    """Solve imbalance = 0 for the free parameter within bounds (bracket, then Brent's method).

    The bracket grows from a tenth of the bounds around the spec's value; the root finder then
    runs on the cells that change below the widest value evaluated (_Imbalance) and stops at a
    value within half the tolerance. Without a sign change in the bounds, the bound with the
    smaller |imbalance| is returned with balanced=False and a message saying so.
    narrowings: the model's, kept by the caller with it (narrowed): the same solution.
    """
    imbalance = _Imbalance(model, soil, narrowings)

    def finish(value: float, message: str) -> BalanceSolution:
        z, part, needed, available = imbalance.labelled(value)
        imb = needed - available
        ok = within_tolerance(imb, needed)
        return BalanceSolution(
            float(value),
            ok,
            imb,
            needed,
            available,
            z,
            part,
            imbalance.count,
            "balanced" if ok else message,
        )

    if not enabled:
        return finish(initial, "balance disabled; the spec's value is used as given")
    low, high = bounds
    bracket = _bracket(lambda v: imbalance(v)[0], low, high, initial, model.wider)
    if bracket is None:
        # the wider bound first: the narrower one then runs on the cells it changes
        wide, narrow = (low, high) if model.wider(low, high) else (high, low)
        f = {wide: imbalance(wide)[0], narrow: imbalance(narrow)[0]}
        closest = low if abs(f[low]) <= abs(f[high]) else high
        return finish(
            closest,
            f"no value of {model.free_parameter} in [{low:g}, {high:g}] balances cut and fill; "
            f"the closest ({closest:g}) leaves {abs(f[closest]):.3f} m3 "
            f"{'missing' if f[closest] > 0 else 'in excess'}",
        )
    (a, f_a), (b, f_b) = bracket
    if f_a == 0.0 or f_b == 0.0:
        return finish(a if f_a == 0.0 else b, "no value in the bounds meets the tolerance")

    known = {a: f_a, b: f_b}  # brentq asks for both ends again

    def close(value: float) -> float:
        if value in known:
            return known[value]
        f, needed = imbalance(value)
        if within_tolerance(2.0 * f, needed):
            raise _Balanced(value)
        return f

    # stop once a step changes the imbalance by less than a tenth of the tolerance
    xtol = 0.1 * ABS_TOL_M3 / max(abs(f_b - f_a) / (b - a), 1e-12)
    for _ in range(3):
        try:
            root = brentq(close, a, b, xtol=xtol, rtol=4 * np.finfo(float).eps, maxiter=200)
        except _Balanced as found:
            root = found.value
        solution = finish(root, "no value in the bounds meets the tolerance")
        if solution.balanced:
            return solution
        xtol *= 1e-3
    return solution


def _bracket(imbalance, low: float, high: float, initial: float, wider):
    """Two values around a sign change of the imbalance, grown from the initial value; None if
    none. The wider of the first two is evaluated first (wider(a, b): a is the wider)."""
    step = 0.1 * (high - low)
    a = min(max(initial - step, low), high - step)
    b = a + step
    if wider(a, b):
        f_a = imbalance(a)
        f_b = imbalance(b)
    else:
        f_b = imbalance(b)
        f_a = imbalance(a)
    while np.sign(f_a) == np.sign(f_b) and f_a != 0.0:
        rising = f_b > f_a
        step *= 2.0
        if (f_a > 0) == rising:  # the root lies below a
            if a <= low:
                return None
            b, f_b = a, f_a
            a = max(low, a - step)
            f_a = imbalance(a)
        else:  # above b
            if b >= high:
                return None
            a, f_a = b, f_b
            b = min(high, b + step)
            f_b = imbalance(b)
    return (a, f_a), (b, f_b)
