"""The design spec: a JSON document parsed into frozen values.

Two kinds of spec:

* ``"embankment"`` (default): a design line with the cross-section of paper Fig. 5
  (swale, front face, crest, back face), balanced by one free parameter (Sect. 2.2).
* ``"mesh_plans"``: a sequence of CAD triangle meshes (Sect. 4.2), the next plan active
  once the previous one is complete.

Every parameter of the cross-section is a number, or varies along the station s as
``{"value": v, "sine": {"amplitude": a, "wavelength_m": l, "phase_rad": p}}`` (Fig. 6a)
or ``{"table": [[s_m, v], ...]}`` (linear interpolation, held constant past the ends).

The fields, their defaults and their ranges are design.spec_fields' (the spec's one
description; its JSON Schema, schemas/design_spec.schema.json, is written from it). Here
they are read into values, with the checks that relate one field to another (a face no
steeper than the soil holds, balance bounds that keep the crest above the terrain).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from embank.design.errors import SpecError
from embank.design.plan_spec import MeshPlan, parse_plans
from embank.design.spec_fields import (
    BALANCE,
    BALANCE_BOUNDS,
    BALANCE_ENABLED,
    COMPLETION,
    DEFAULT_BOUNDS,
    DEFAULT_KIND,
    DRAINAGE,
    EXTENT,
    FREE_PARAMETER,
    KINDS,
    LOCKED_PARTS,
    MAX_TABLE_ROWS,
    PARAMETERS,
    REBALANCE,
    SINE,
    SOIL,
    SOIL_TYPE,
    STABILITY,
    STATION_M,
    Choice,
    Flag,
    Group,
    Kind,
    Number,
    Pair,
    SpecDocument,
    Text,
    Whole,
    unit_of,
)
from embank.terrain.parts import Part
from embank.terrain.soils import SOILS, infinite_slope_factor


@dataclass(frozen=True)
class Modulated:
    """A parameter along the station: base + amplitude sin(2 pi s / wavelength + phase), or a table."""

    base: float
    amplitude: float = 0.0
    wavelength_m: float = math.inf
    phase_rad: float = 0.0
    table_s_m: tuple[float, ...] = ()
    table_value: tuple[float, ...] = ()

    def at(self, s_m: np.ndarray) -> np.ndarray:
        """Value at stations s_m (any shape), float64."""
        s_m = np.asarray(s_m, dtype=np.float64)
        if self.table_s_m:
            return np.interp(s_m, self.table_s_m, self.table_value)
        if self.amplitude == 0.0:
            return np.full(s_m.shape, self.base)
        return self.base + self.amplitude * np.sin(
            2 * np.pi * s_m / self.wavelength_m + self.phase_rad
        )

    @property
    def is_table(self) -> bool:
        return bool(self.table_s_m)

    def bounds(self) -> tuple[float, float]:
        """(min, max) over all stations."""
        if self.is_table:
            return min(self.table_value), max(self.table_value)
        return self.base - abs(self.amplitude), self.base + abs(self.amplitude)

    def with_base(self, base: float) -> Modulated:
        return replace(self, base=float(base))


@dataclass(frozen=True)
class CrossSection:
    """The Fig. 5 cross-section. Paper mapping: dxB = swale_bottom_width_m, dxC = crest_width_m."""

    swale_depth_m: Modulated
    swale_bottom_width_m: Modulated
    swale_side_slope_deg: Modulated
    front_slope_deg: Modulated
    crest_height_m: Modulated
    crest_width_m: Modulated
    back_slope_deg: Modulated


# field name in the spec -> attribute of CrossSection (the fields: spec_fields.PARAMETERS)
SECTION_FIELDS = {
    "swale.depth_m": "swale_depth_m",
    "swale.bottom_width_m": "swale_bottom_width_m",
    "swale.side_slope_deg": "swale_side_slope_deg",
    "front_face.slope_deg": "front_slope_deg",
    "crest.height_m": "crest_height_m",
    "crest.width_m": "crest_width_m",
    "back_face.slope_deg": "back_slope_deg",
}


@dataclass(frozen=True)
class Soil:
    """swell_factor: placed (fill) volume = swell_factor x bank (cut) volume.

    soil_type: a key of terrain.soils.SOILS (spec field ``soil.type``), for the stability check.
    """

    swell_factor: float
    max_slope_deg: float
    soil_type: str


@dataclass(frozen=True)
class Drainage:
    """Settings of the drainage checks (design.checks): the design storm and the swale's limits.

    runoff_coefficient C and rain_intensity_mm_h i of the rational method Q = C i A; manning_n
    of the swale lining; min_grade_percent below which a swale stretch counts as flat; ponds
    at least pond_min_depth_m deep and pond_min_volume_m3 large are reported.
    """

    runoff_coefficient: float
    rain_intensity_mm_h: float
    manning_n: float
    min_grade_percent: float
    pond_min_depth_m: float
    pond_min_volume_m3: float


@dataclass(frozen=True)
class Stability:
    """Infinite-slope check of the faces: slip plane depth, warning and refusal thresholds."""

    slip_depth_m: float
    warn_below: float
    refuse_below: float  # 0 never refuses


@dataclass(frozen=True)
class Balance:
    free_parameter: str
    bounds: tuple[float, float]
    enabled: bool


@dataclass(frozen=True, eq=False)
class EmbankmentSpec:
    """A parametric embankment along a design line (site coordinates, metres).

    Compared by identity: it holds an array (line_xy).
    """

    name: str
    line_xy: np.ndarray  # (N, 2) float64, read-only
    section: CrossSection
    soil: Soil
    balance: Balance
    locked_parts: tuple[Part, ...]
    max_offset_m: float
    terrain_smoothing_m: float
    drainage: Drainage
    stability: Stability

    @property
    def kind(self) -> str:
        return "embankment"

    def with_parameter(self, field: str, base: float) -> EmbankmentSpec:
        """The same spec with the base value of one section parameter replaced."""
        attr = SECTION_FIELDS[field]
        section = replace(self.section, **{attr: getattr(self.section, attr).with_base(base)})
        return replace(self, section=section)

    def parameter(self, field: str) -> Modulated:
        return getattr(self.section, SECTION_FIELDS[field])


@dataclass(frozen=True)
class MeshPlanSpec:
    """A sequence of CAD plans; a plan is complete when the mean |dz| over its cells < tolerance."""

    name: str
    plans: tuple[MeshPlan, ...]
    completion_tolerance_m: float
    soil: Soil
    drainage: Drainage

    @property
    def kind(self) -> str:
        return "mesh_plans"


def parse_spec(
    doc: SpecDocument, *, base_dir: str | Path | None = None
) -> EmbankmentSpec | MeshPlanSpec:
    """Validate a spec document and return the frozen spec; raise SpecError naming the field.

    base_dir resolves relative mesh paths of a mesh-plan spec (default: the working directory).
    """
    if not isinstance(doc, dict):
        raise SpecError("spec", f"must be a JSON object, got {type(doc).__name__}")
    kind = _kind(doc.get("kind", DEFAULT_KIND))
    _check_keys(doc, kind)
    name = _texts(doc, kind)["name"]
    soil = _parse_soil(_group(doc, SOIL))
    drainage = Drainage(**_numbers(_group(doc, DRAINAGE), DRAINAGE))
    if kind.name == "mesh_plans":
        plans = parse_plans(doc.get("plans"), base_dir=base_dir)
        tolerance_m = _numbers(_group(doc, COMPLETION), COMPLETION)["mean_abs_error_m"]
        return MeshPlanSpec(name, plans, tolerance_m, soil, drainage)
    from embank.design.line import parse_line

    line_xy = parse_line(doc.get("design_line"))
    section = _parse_section(doc)
    _check_section(section, soil)
    balance = _parse_balance(_group(doc, BALANCE), section, soil)
    stability = Stability(**_numbers(_group(doc, STABILITY), STABILITY))
    _check_stability(section, balance, soil, stability)
    locked = _parse_locked(_group(doc, REBALANCE), balance)
    extent = _numbers(_group(doc, EXTENT), EXTENT)
    return EmbankmentSpec(
        name,
        line_xy,
        section,
        soil,
        balance,
        locked,
        extent["max_offset_m"],
        extent["terrain_smoothing_m"],
        drainage,
        stability,
    )


# --- the fields ---------------------------------------------------------------------------
def _kind(value: object) -> Kind:
    kind = KINDS.get(value) if isinstance(value, str) else None
    if kind is None:
        raise SpecError("kind", f"must be {' or '.join(map(repr, KINDS))}, got {value!r}")
    return kind


def _refuse_unknown(obj: dict, known: Iterable[str], path: str = "") -> None:
    """Refuse fields the spec does not define (a typo would otherwise fall back to a default)."""
    known = tuple(known)
    for key in obj:
        if key not in known:
            raise SpecError(
                f"{path}{key}", f"is not a field of this spec kind (known: {', '.join(known)})"
            )


def _check_keys(doc: SpecDocument, kind: Kind) -> None:
    _refuse_unknown(doc, ("kind", *(m.key for m in kind.members)))
    for member in kind.members:
        if isinstance(member, Group) and isinstance(doc.get(member.key), dict):
            _refuse_unknown(doc[member.key], (f.key for f in member.fields), f"{member.key}.")


def _texts(doc: SpecDocument, kind: Kind) -> dict[str, str]:
    """The top-level texts by key, each its default when left out (if it has one), checked;
    the top-level integers checked too."""
    texts = {}
    for member in kind.members:
        value = doc.get(member.key)
        if isinstance(member, Whole) and value is not None and type(value) is not int:
            raise SpecError(member.key, f"must be an integer, got {value!r}")
        if not isinstance(member, Text) or (value := doc.get(member.key, member.default)) is None:
            continue
        if not isinstance(value, str):
            raise SpecError(member.key, f"must be a string, got {type(value).__name__}")
        if member.max_chars is not None and len(value) > member.max_chars:
            raise SpecError(
                member.key, f"must be at most {member.max_chars} characters, got {len(value)}"
            )
        texts[member.key] = value
    return texts


def _group(doc: SpecDocument, group: Group) -> dict:
    obj = doc.get(group.key, {})
    if not isinstance(obj, dict):
        raise SpecError(group.key, f"must be an object, got {type(obj).__name__}")
    return obj


def _number(obj: dict, path: str, key: str, default: float | None = None) -> float:
    if not isinstance(obj, dict):
        raise SpecError(path, f"must be an object, got {type(obj).__name__}")
    value = obj.get(key, default)
    field = f"{path}.{key}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecError(field, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise SpecError(field, f"must be finite, got {value!r}")
    return float(value)


def _numbers(obj: dict, group: Group, path: str | None = None) -> dict[str, float]:
    """The numbers of a group by key, each its default when left out, each in its range.

    path: where the group is (default: its key at the top)."""
    path = group.key if path is None else path
    values = {}
    for field in group.fields:
        if isinstance(field, Number):
            value = _number(obj, path, field.key, field.default)
            if value not in field.range:
                raise SpecError(
                    f"{path}.{field.key}",
                    f"must be {field.range.text(unit_of(field.key))}, got {value}",
                )
            values[field.key] = value
    return values


def _choice(obj: dict, group: Group, field: Choice) -> str:
    value = obj.get(field.key, field.default)
    if value not in field.options:
        raise SpecError(
            f"{group.key}.{field.key}", f"must be one of {', '.join(field.options)}, got {value!r}"
        )
    return value


def _parse_soil(obj: dict) -> Soil:
    numbers = _numbers(obj, SOIL)
    return Soil(numbers["swell_factor"], numbers["max_slope_deg"], _choice(obj, SOIL, SOIL_TYPE))


def face_slopes_deg(section: CrossSection, balance: Balance) -> dict[str, float]:
    """The steepest slope of each face over the stations and over the balance bounds."""
    slopes = {
        "swale.side_slope_deg": section.swale_side_slope_deg.bounds()[1],
        "front_face.slope_deg": section.front_slope_deg.bounds()[1],
        "back_face.slope_deg": section.back_slope_deg.bounds()[1],
    }
    if balance.free_parameter == "back_face.slope_deg":
        slopes["back_face.slope_deg"] = balance.bounds[1] + abs(section.back_slope_deg.amplitude)
    return slopes


def _check_stability(
    section: CrossSection, balance: Balance, soil: Soil, stability: Stability
) -> None:
    """Refuse a face whose infinite-slope factor (saturated, the lower) is below stability.refuse_below."""
    table = SOILS[soil.soil_type]
    for field, slope in face_slopes_deg(section, balance).items():
        factor = infinite_slope_factor(table, slope, depth_m=stability.slip_depth_m, saturated=True)
        if factor < stability.refuse_below:
            raise SpecError(
                field,
                f"{slope:g} deg gives a saturated factor of safety of {factor:.2f} in "
                f"{soil.soil_type}, below stability.refuse_below {stability.refuse_below:g}",
            )


# --- the section ----------------------------------------------------------------------------
MODULATED_KEYS = ("value", "sine")


def _parse_modulated(value: object, field: str) -> Modulated:
    if isinstance(value, bool):
        raise SpecError(field, f"must be a number or an object, got {value!r}")
    if isinstance(value, int | float):
        if not math.isfinite(value):
            raise SpecError(field, f"must be finite, got {value!r}")
        return Modulated(float(value))
    if not isinstance(value, dict):
        raise SpecError(field, f"must be a number or an object, got {value!r}")
    if "table" in value:
        _refuse_unknown(value, ("table",), f"{field}.")
        return _parse_table(value["table"], field)
    _refuse_unknown(value, MODULATED_KEYS, f"{field}.")
    base = _number(value, field, "value")
    sine = value.get("sine")
    if sine is None:
        return Modulated(base)
    if not isinstance(sine, dict):
        raise SpecError(f"{field}.sine", f"must be an object, got {type(sine).__name__}")
    _refuse_unknown(sine, (f.key for f in SINE.fields), f"{field}.sine.")
    wave = _numbers(sine, SINE, f"{field}.sine")
    return Modulated(base, wave["amplitude"], wave["wavelength_m"], wave["phase_rad"])


def _parse_table(table: object, field: str) -> Modulated:
    try:
        arr = np.asarray(table, dtype=np.float64)
    except (TypeError, ValueError):
        raise SpecError(f"{field}.table", "must be a list of [s_m, value] pairs") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1 or not np.isfinite(arr).all():
        raise SpecError(f"{field}.table", "must be a non-empty list of finite [s_m, value] pairs")
    if arr.shape[0] > MAX_TABLE_ROWS:
        raise SpecError(
            f"{field}.table", f"must have at most {MAX_TABLE_ROWS:,} rows, got {arr.shape[0]:,}"
        )
    if not (arr[:, 0].min() in STATION_M and arr[:, 0].max() in STATION_M):
        raise SpecError(f"{field}.table", f"stations must lie {STATION_M.text('m')}")
    if np.any(np.diff(arr[:, 0]) <= 0):
        raise SpecError(f"{field}.table", "stations must be strictly increasing")
    return Modulated(float(arr[0, 1]), table_s_m=tuple(arr[:, 0]), table_value=tuple(arr[:, 1]))


def _parse_section(doc: SpecDocument) -> CrossSection:
    values = {}
    for field, parameter in PARAMETERS.items():
        group, key = field.split(".")
        obj = doc.get(group, {})
        if not isinstance(obj, dict):
            raise SpecError(group, f"must be an object, got {type(obj).__name__}")
        values[SECTION_FIELDS[field]] = _parse_modulated(obj.get(key, parameter.default), field)
    return CrossSection(**values)


def _check_section(section: CrossSection, soil: Soil) -> None:
    """Every value a parameter takes along the stations lies in its range; no face is
    steeper than the soil holds."""
    for field, parameter in PARAMETERS.items():
        low, high = getattr(section, SECTION_FIELDS[field]).bounds()
        for end, value in zip(parameter.range.ends(), (low, high), strict=True):
            if value not in end:
                raise SpecError(field, f"must be {end.text(unit_of(field))}, got {value:g}")
        if field.endswith("_deg") and high > soil.max_slope_deg:
            face = field.split(".")[0]
            raise SpecError(
                field,
                f"{high:g} deg makes the {face} steeper than soil.max_slope_deg {soil.max_slope_deg:g}",
            )


# --- balance and re-balance -------------------------------------------------------------------
def _pair(
    obj: dict, group: Group, field: Pair, default: tuple[float, float]
) -> tuple[float, float]:
    path = f"{group.key}.{field.key}"
    pair = obj.get(field.key, default)
    if not (isinstance(pair, list | tuple) and len(pair) == 2):
        raise SpecError(path, f"must be [low, high], got {pair!r}")
    low, high = (_number({"v": b}, path, "v") for b in pair)
    if not (low in field.range and high in field.range):
        raise SpecError(path, f"must be {field.range.text()}, got {low:g} .. {high:g}")
    if not low < high:
        raise SpecError(path, f"low must be < high, got {low} .. {high}")
    return low, high


def _parse_balance(obj: dict, section: CrossSection, soil: Soil) -> Balance:
    free = _choice(obj, BALANCE, FREE_PARAMETER)
    modulated = getattr(section, SECTION_FIELDS[free])
    if modulated.is_table:
        raise SpecError(
            "balance.free_parameter",
            f"{free} is a table; a free parameter must be a number or a sine",
        )
    default = DEFAULT_BOUNDS[free]
    amplitude = abs(modulated.amplitude)
    if free == "back_face.slope_deg":  # never steeper than the soil holds
        default = (default[0], soil.max_slope_deg - amplitude)
    if free == "crest.height_m":  # never below the terrain at the line
        default = (max(default[0], amplitude), default[1])
    low, high = _pair(obj, BALANCE, BALANCE_BOUNDS, default)
    own = PARAMETERS[free].range
    if free.endswith("_deg") and not (low in own and high in own):
        raise SpecError(
            "balance.bounds", f"slopes must stay {own.text('deg')}, got {low} .. {high}"
        )
    if free.endswith("_m") and own.high is not None and high > own.high:
        raise SpecError("balance.bounds", f"{free} must stay <= {own.high:g} m, got {high}")
    if free == "back_face.slope_deg" and high + amplitude > soil.max_slope_deg:
        raise SpecError(
            "balance.bounds",
            f"let the back_face reach {high + amplitude:g} deg, steeper than "
            f"soil.max_slope_deg {soil.max_slope_deg:g}",
        )
    if free == "crest.height_m" and low - amplitude < 0:
        raise SpecError(
            "balance.bounds", f"let the crest height reach {low - amplitude:g} m; it must stay >= 0"
        )
    enabled = _flag(obj, BALANCE, BALANCE_ENABLED)
    return Balance(free, (low, high), enabled)


def _flag(obj: dict, group: Group, field: Flag) -> bool:
    value = obj.get(field.key, field.default)
    if not isinstance(value, bool):
        raise SpecError(f"{group.key}.{field.key}", f"must be true or false, got {value!r}")
    return value


def _parse_locked(obj: dict, balance: Balance) -> tuple[Part, ...]:
    keys = obj.get(LOCKED_PARTS.key, list(LOCKED_PARTS.default))
    if not isinstance(keys, list):
        raise SpecError("rebalance.locked_parts", f"must be a list, got {keys!r}")
    for key in keys:
        if key not in LOCKED_PARTS.options:
            raise SpecError("rebalance.locked_parts", f"unknown part {key!r}")
    parts = [Part.from_key(key) for key in keys]
    free_part = {"crest.height_m": Part.CREST, "crest.width_m": Part.CREST}.get(
        balance.free_parameter, Part.BACK_FACE
    )
    if free_part in parts:
        raise SpecError(
            "rebalance.locked_parts",
            f"locks {free_part.key}, which the free parameter {balance.free_parameter} changes",
        )
    return tuple(parts)
