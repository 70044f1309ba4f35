"""The design spec: a JSON document parsed into frozen values (schema: schemas/design_spec.schema.json).

Two kinds of spec:

* ``"embankment"`` (default): a design line with the cross-section of paper Fig. 5
  (swale, front face, crest, back face), balanced by one free parameter (Sect. 2.2).
* ``"mesh_plans"``: a sequence of CAD triangle meshes (Sect. 4.2), the next plan active
  once the previous one is complete.

Every parameter of the cross-section is a number, or varies along the station s as
``{"value": v, "sine": {"amplitude": a, "wavelength_m": l, "phase_rad": p}}`` (Fig. 6a)
or ``{"table": [[s_m, v], ...]}`` (linear interpolation, held constant past the ends).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from embank.design.errors import SpecError
from embank.design.plan_spec import MeshPlan, parse_plans
from embank.terrain.parts import Part
from embank.terrain.soils import DEFAULT_SOIL, SOILS, infinite_slope_factor

FREE_PARAMETERS = ("crest.height_m", "crest.width_m", "back_face.slope_deg")
DEFAULT_BOUNDS = {
    "crest.height_m": (0.0, 3.0),
    "crest.width_m": (0.0, 10.0),
    "back_face.slope_deg": (5.0, 60.0),
}


# Physical upper bounds (schemas/design_spec.schema.json holds the same numbers): an
# embankment a walking excavator builds, not 1e6 m of smoothing that costs seconds a revision.
PARAMETER_MAX = {  # lengths [m]; slopes stay in (0, 90) deg
    "swale.depth_m": 10.0,
    "swale.bottom_width_m": 50.0,
    "crest.height_m": 10.0,
    "crest.width_m": 50.0,
}
MAX_WAVELENGTH_M = 10_000.0
MAX_PHASE_RAD = 100.0
MAX_TABLE_ROWS = 10_000
MAX_STATION_M = 1_000_000.0
MAX_SWELL_FACTOR = 3.0
MAX_OFFSET_M = 200.0
MAX_SMOOTHING_M = 50.0
MAX_COMPLETION_TOLERANCE_M = 1.0
MAX_NAME_CHARS = 200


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


# field name in the spec -> attribute of CrossSection
SECTION_FIELDS = {
    "swale.depth_m": "swale_depth_m",
    "swale.bottom_width_m": "swale_bottom_width_m",
    "swale.side_slope_deg": "swale_side_slope_deg",
    "front_face.slope_deg": "front_slope_deg",
    "crest.height_m": "crest_height_m",
    "crest.width_m": "crest_width_m",
    "back_face.slope_deg": "back_slope_deg",
}
SECTION_DEFAULTS = {
    "swale.depth_m": 0.5,
    "swale.bottom_width_m": 1.0,
    "swale.side_slope_deg": 20.0,
    "front_face.slope_deg": 33.7,
    "crest.height_m": 0.6,
    "crest.width_m": 0.5,
    "back_face.slope_deg": 25.0,
}


@dataclass(frozen=True)
class Soil:
    """swell_factor: placed (fill) volume = swell_factor x bank (cut) volume.

    soil_type: a key of terrain.soils.SOILS (spec field ``soil.type``), for the stability check.
    """

    swell_factor: float = 1.05
    max_slope_deg: float = 45.0
    soil_type: str = DEFAULT_SOIL


@dataclass(frozen=True)
class Drainage:
    """Settings of the drainage checks (design.checks): the design storm and the swale's limits.

    runoff_coefficient C and rain_intensity_mm_h i of the rational method Q = C i A; manning_n
    of the swale lining; min_grade_percent below which a swale stretch counts as flat; ponds
    at least pond_min_depth_m deep and pond_min_volume_m3 large are reported.
    """

    runoff_coefficient: float = 0.3
    rain_intensity_mm_h: float = 100.0
    manning_n: float = 0.03
    min_grade_percent: float = 0.5
    pond_min_depth_m: float = 0.02
    pond_min_volume_m3: float = 0.01


@dataclass(frozen=True)
class Stability:
    """Infinite-slope check of the faces: slip plane depth, warning and refusal thresholds."""

    slip_depth_m: float = 1.0
    warn_below: float = 1.3
    refuse_below: float = 1.0  # 0 never refuses


@dataclass(frozen=True)
class Balance:
    free_parameter: str = "crest.height_m"
    bounds: tuple[float, float] = (0.0, 3.0)
    enabled: bool = True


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
    drainage: Drainage = Drainage()
    stability: Stability = Stability()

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
    drainage: Drainage = Drainage()

    @property
    def kind(self) -> str:
        return "mesh_plans"


def parse_spec(doc: dict, *, base_dir: str | Path | None = None) -> EmbankmentSpec | MeshPlanSpec:
    """Validate a spec document and return the frozen spec; raise SpecError naming the field.

    base_dir resolves relative mesh paths of a mesh-plan spec (default: the working directory).
    """
    if not isinstance(doc, dict):
        raise SpecError("spec", f"must be a JSON object, got {type(doc).__name__}")
    kind = doc.get("kind", "embankment")
    if kind not in KNOWN_FIELDS:
        raise SpecError("kind", f"must be 'embankment' or 'mesh_plans', got {kind!r}")
    _check_keys(doc, KNOWN_FIELDS[kind])
    soil = _parse_soil(doc.get("soil", {}))
    drainage = _parse_drainage(doc.get("drainage", {}))
    name = _parse_name(doc.get("name", "design"))
    if kind == "mesh_plans":
        plans = parse_plans(doc.get("plans"), base_dir=base_dir)
        tol = _number(doc.get("completion", {}), "completion", "mean_abs_error_m", 0.05)
        if not 0 < tol <= MAX_COMPLETION_TOLERANCE_M:
            raise SpecError(
                "completion.mean_abs_error_m",
                f"must be in (0, {MAX_COMPLETION_TOLERANCE_M:g}] m, got {tol}",
            )
        return MeshPlanSpec(name, plans, tol, soil, drainage)
    from embank.design.line import parse_line

    line_xy = parse_line(doc.get("design_line"))
    section = _parse_section(doc)
    _check_section(section, soil)
    balance = _parse_balance(doc.get("balance", {}), section, soil)
    stability = _parse_stability(doc.get("stability", {}))
    _check_stability(section, balance, soil, stability)
    locked = _parse_locked(doc.get("rebalance", {}), balance)
    extent = doc.get("extent", {})
    max_offset_m = _number(extent, "extent", "max_offset_m", 15.0)
    if not 0 < max_offset_m <= MAX_OFFSET_M:
        raise SpecError(
            "extent.max_offset_m", f"must be in (0, {MAX_OFFSET_M:g}] m, got {max_offset_m}"
        )
    smoothing_m = _number(extent, "extent", "terrain_smoothing_m", 1.0)
    if not 0 <= smoothing_m <= MAX_SMOOTHING_M:
        raise SpecError(
            "extent.terrain_smoothing_m",
            f"must be in [0, {MAX_SMOOTHING_M:g}] m, got {smoothing_m}",
        )
    return EmbankmentSpec(
        name,
        line_xy,
        section,
        soil,
        balance,
        locked,
        max_offset_m,
        smoothing_m,
        drainage,
        stability,
    )


# --- helpers ------------------------------------------------------------------------------
_COMMON = {"kind": None, "name": None, "description": None, "version": None}
_SOIL = {"swell_factor": None, "max_slope_deg": None, "type": None}
_DRAINAGE = {k: None for k in Drainage.__dataclass_fields__}
_STABILITY = {k: None for k in Stability.__dataclass_fields__}
KNOWN_FIELDS = {
    "embankment": {
        **_COMMON,
        "design_line": None,
        "swale": {"depth_m": None, "bottom_width_m": None, "side_slope_deg": None},
        "front_face": {"slope_deg": None},
        "crest": {"height_m": None, "width_m": None},
        "back_face": {"slope_deg": None},
        "soil": _SOIL,
        "balance": {"free_parameter": None, "bounds": None, "enabled": None},
        "rebalance": {"locked_parts": None},
        "extent": {"max_offset_m": None, "terrain_smoothing_m": None},
        "drainage": _DRAINAGE,
        "stability": _STABILITY,
    },
    "mesh_plans": {
        **_COMMON,
        "plans": None,
        "completion": {"mean_abs_error_m": None},
        "soil": _SOIL,
        "drainage": _DRAINAGE,
    },
}


def _check_keys(doc: dict, known: dict, prefix: str = "") -> None:
    """Refuse fields the spec does not define (a typo would otherwise fall back to a default)."""
    for key, value in doc.items():
        field = f"{prefix}{key}"
        if key not in known:
            raise SpecError(field, f"is not a field of this spec kind (known: {', '.join(known)})")
        if known[key] is not None and isinstance(value, dict):
            _check_keys(value, known[key], f"{field}.")


def _number(obj, path: str, key: str, default: float | None = None) -> float:
    if not isinstance(obj, dict):
        raise SpecError(path, f"must be an object, got {type(obj).__name__}")
    value = obj.get(key, default)
    field = f"{path}.{key}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecError(field, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise SpecError(field, f"must be finite, got {value!r}")
    return float(value)


def _parse_name(value) -> str:
    if not isinstance(value, str):
        raise SpecError("name", f"must be a string, got {type(value).__name__}")
    if len(value) > MAX_NAME_CHARS:
        raise SpecError("name", f"must be at most {MAX_NAME_CHARS} characters, got {len(value)}")
    return value


def _parse_soil(obj) -> Soil:
    swell = _number(obj, "soil", "swell_factor", 1.05)
    if not 0 < swell <= MAX_SWELL_FACTOR:
        raise SpecError("soil.swell_factor", f"must be in (0, {MAX_SWELL_FACTOR:g}], got {swell}")
    max_slope = _number(obj, "soil", "max_slope_deg", 45.0)
    if not 0 < max_slope < 90:
        raise SpecError("soil.max_slope_deg", f"must be in (0, 90), got {max_slope}")
    key = obj.get("type", DEFAULT_SOIL)
    if key not in SOILS:
        raise SpecError("soil.type", f"must be one of {', '.join(SOILS)}, got {key!r}")
    return Soil(swell, max_slope, key)


def _parse_drainage(obj) -> Drainage:
    values = {k: _number(obj, "drainage", k, v) for k, v in vars(Drainage()).items()}
    if not 0 < values["runoff_coefficient"] <= 1:
        raise SpecError(
            "drainage.runoff_coefficient", f"must lie in (0, 1], got {values['runoff_coefficient']}"
        )
    for key in ("rain_intensity_mm_h", "manning_n"):
        if not values[key] > 0:
            raise SpecError(f"drainage.{key}", f"must be > 0, got {values[key]}")
    for key in ("min_grade_percent", "pond_min_depth_m", "pond_min_volume_m3"):
        if not values[key] >= 0:
            raise SpecError(f"drainage.{key}", f"must be >= 0, got {values[key]}")
    return Drainage(**values)


def _parse_stability(obj) -> Stability:
    values = {k: _number(obj, "stability", k, v) for k, v in vars(Stability()).items()}
    if not values["slip_depth_m"] > 0:
        raise SpecError("stability.slip_depth_m", f"must be > 0, got {values['slip_depth_m']}")
    for key in ("warn_below", "refuse_below"):
        if not values[key] >= 0:
            raise SpecError(f"stability.{key}", f"must be >= 0, got {values[key]}")
    return Stability(**values)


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


def _check_stability(section: CrossSection, balance: Balance, soil: Soil, stability) -> None:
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


def _parse_modulated(value, field: str) -> Modulated:
    if isinstance(value, bool):
        raise SpecError(field, f"must be a number or an object, got {value!r}")
    if isinstance(value, int | float):
        if not math.isfinite(value):
            raise SpecError(field, f"must be finite, got {value!r}")
        return Modulated(float(value))
    if not isinstance(value, dict):
        raise SpecError(field, f"must be a number or an object, got {value!r}")
    if "table" in value:
        return _parse_table(value["table"], field)
    base = _number(value, field, "value")
    sine = value.get("sine")
    if sine is None:
        return Modulated(base)
    amplitude = _number(sine, f"{field}.sine", "amplitude")
    wavelength = _number(sine, f"{field}.sine", "wavelength_m")
    phase = _number(sine, f"{field}.sine", "phase_rad", 0.0)
    if not 0 < wavelength <= MAX_WAVELENGTH_M:
        raise SpecError(
            f"{field}.sine.wavelength_m",
            f"must be in (0, {MAX_WAVELENGTH_M:g}] m, got {wavelength}",
        )
    if not abs(phase) <= MAX_PHASE_RAD:
        raise SpecError(
            f"{field}.sine.phase_rad", f"must be within +-{MAX_PHASE_RAD:g} rad, got {phase}"
        )
    return Modulated(base, amplitude, wavelength, phase)


def _parse_table(table, field: str) -> Modulated:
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
    if np.abs(arr[:, 0]).max() > MAX_STATION_M:
        raise SpecError(f"{field}.table", f"stations must lie within +-{MAX_STATION_M:g} m")
    if np.any(np.diff(arr[:, 0]) <= 0):
        raise SpecError(f"{field}.table", "stations must be strictly increasing")
    return Modulated(float(arr[0, 1]), table_s_m=tuple(arr[:, 0]), table_value=tuple(arr[:, 1]))


def _parse_section(doc: dict) -> CrossSection:
    values = {}
    for field, attr in SECTION_FIELDS.items():
        group, key = field.split(".")
        obj = doc.get(group, {})
        if not isinstance(obj, dict):
            raise SpecError(group, f"must be an object, got {type(obj).__name__}")
        values[attr] = _parse_modulated(obj.get(key, SECTION_DEFAULTS[field]), field)
    return CrossSection(**values)


def _check_section(section: CrossSection, soil: Soil) -> None:
    for field, attr in SECTION_FIELDS.items():
        low, high = getattr(section, attr).bounds()
        if field.endswith("_deg"):
            if not (low > 0 and high < 90):
                raise SpecError(field, f"must stay in (0, 90) deg, got {low:g} .. {high:g}")
            if high > soil.max_slope_deg:
                face = field.split(".")[0]
                raise SpecError(
                    field,
                    f"{high:g} deg makes the {face} steeper than soil.max_slope_deg {soil.max_slope_deg:g}",
                )
            continue
        if high > PARAMETER_MAX[field]:
            raise SpecError(field, f"must be <= {PARAMETER_MAX[field]:g} m, got {high:g}")
        if field == "crest.height_m":
            if not low > 0:
                raise SpecError(field, f"must be > 0, got {low:g}")
        elif not low >= 0:
            raise SpecError(field, f"must be >= 0, got {low:g}")


def _parse_balance(obj, section: CrossSection, soil: Soil) -> Balance:
    if not isinstance(obj, dict):
        raise SpecError("balance", f"must be an object, got {type(obj).__name__}")
    free = obj.get("free_parameter", "crest.height_m")
    if free not in FREE_PARAMETERS:
        raise SpecError(
            "balance.free_parameter", f"must be one of {', '.join(FREE_PARAMETERS)}, got {free!r}"
        )
    if getattr(section, SECTION_FIELDS[free]).is_table:
        raise SpecError(
            "balance.free_parameter",
            f"{free} is a table; a free parameter must be a number or a sine",
        )
    default = DEFAULT_BOUNDS[free]
    amplitude = abs(getattr(section, SECTION_FIELDS[free]).amplitude)
    if free == "back_face.slope_deg":  # never steeper than the soil holds
        default = (default[0], soil.max_slope_deg - amplitude)
    if free == "crest.height_m":  # never below the terrain at the line
        default = (max(default[0], amplitude), default[1])
    bounds = obj.get("bounds", default)
    if not (isinstance(bounds, list | tuple) and len(bounds) == 2):
        raise SpecError("balance.bounds", f"must be [low, high], got {bounds!r}")
    low, high = (_number({"v": b}, "balance.bounds", "v") for b in bounds)
    if not low < high:
        raise SpecError("balance.bounds", f"low must be < high, got {low} .. {high}")
    if free.endswith("_deg") and not (low > 0 and high < 90):
        raise SpecError("balance.bounds", f"slopes must stay in (0, 90) deg, got {low} .. {high}")
    if free.endswith("_m") and low < 0:
        raise SpecError("balance.bounds", f"must be >= 0, got {low}")
    if free.endswith("_m") and high > PARAMETER_MAX[free]:
        raise SpecError(
            "balance.bounds", f"{free} must stay <= {PARAMETER_MAX[free]:g} m, got {high}"
        )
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
    enabled = obj.get("enabled", True)
    if not isinstance(enabled, bool):
        raise SpecError("balance.enabled", f"must be true or false, got {enabled!r}")
    return Balance(free, (low, high), enabled)


def _parse_locked(obj, balance: Balance) -> tuple[Part, ...]:
    if not isinstance(obj, dict):
        raise SpecError("rebalance", f"must be an object, got {type(obj).__name__}")
    keys = obj.get("locked_parts", ["swale", "front_face"])
    if not isinstance(keys, list):
        raise SpecError("rebalance.locked_parts", f"must be a list, got {keys!r}")
    parts = []
    for key in keys:
        if key not in ("swale", "front_face", "crest", "back_face"):
            raise SpecError("rebalance.locked_parts", f"unknown part {key!r}")
        parts.append(Part.from_key(key))
    free_part = {"crest.height_m": Part.CREST, "crest.width_m": Part.CREST}.get(
        balance.free_parameter, Part.BACK_FACE
    )
    if free_part in parts:
        raise SpecError(
            "rebalance.locked_parts",
            f"locks {free_part.key}, which the free parameter {balance.free_parameter} changes",
        )
    return tuple(parts)
