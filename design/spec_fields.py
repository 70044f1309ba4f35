"""The spec's fields as values: every field's key, default, admitted range and meaning.

This is the one description of a design spec. design.spec parses a document against it
(a field it does not name is refused, a left-out field takes its default, a number outside
its range is refused naming the field), design.spec_schema writes it as the spec's JSON
Schema (schemas/design_spec.schema.json), and the service reads its defaults from it.

A spec is one of two KINDS: an embankment (paper Fig. 5, Sect. 2.2) or a sequence of CAD
mesh plans (Sect. 4.2). A kind holds top-level fields (name, the design line, ...) and
groups (objects such as ``soil``) of fields, addressed by dotted paths: ``soil.swell_factor``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import reduce
from typing import Any, TypeAlias

from embank.terrain.soils import DEFAULT_SOIL, SOILS

SpecDocument: TypeAlias = dict[str, Any]  # a design spec as JSON (schemas/design_spec.schema.json)


@dataclass(frozen=True)
class Range:
    """The numbers from low to high; an open end refuses the end itself, None leaves it free."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def __contains__(self, value: float) -> bool:
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or (value < self.high if self.high_open else value <= self.high)

    def text(self, unit: str = "") -> str:
        """'in (0, 3]', '> 0', '>= 0 m', ..., for messages."""
        unit = f" {unit}" if unit else ""
        if self.low is not None and self.high is not None:
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            return f"in {left}{self.low:g}, {self.high:g}{right}{unit}"
        if self.low is not None:
            return f"{'>' if self.low_open else '>='} {self.low:g}{unit}"
        if self.high is not None:
            return f"{'<' if self.high_open else '<='} {self.high:g}{unit}"
        return "finite"

    def ends(self) -> tuple[Range, Range]:
        """(the range above the low end, the range below the high end)."""
        return Range(self.low, low_open=self.low_open), Range(
            high=self.high, high_open=self.high_open
        )

    def hull(self, other: Range) -> Range:
        """The smallest range holding both (an end free in either is free)."""
        low: tuple[float | None, bool] = (None, False)
        high: tuple[float | None, bool] = (None, False)
        if self.low is not None and other.low is not None:  # the closed end wins a tie
            low = min((self.low, self.low_open), (other.low, other.low_open))
        if self.high is not None and other.high is not None:
            top = max((self.high, not self.high_open), (other.high, not other.high_open))
            high = (top[0], not top[1])
        return Range(low[0], high[0], low[1], high[1])


def unit_of(key: str) -> str:
    """The unit a field's name ends in: 'm' for ..._m, 'deg' for ..._deg, else ''."""
    return next((u for u in ("m", "deg") if key.endswith(f"_{u}")), "")


@dataclass(frozen=True)
class Number:
    """A number: its default (None: the field is required) and the range it must lie in."""

    key: str
    default: float | None
    range: Range
    description: str = ""


@dataclass(frozen=True)
class Parameter(Number):
    """A section parameter: a number, a sine on a base value (Fig. 6a, the fields of SINE) or
    an (s, value) table along the station s; every value it takes must lie in its range."""

    default: float


@dataclass(frozen=True)
class Choice:
    """One of a few names."""

    key: str
    default: str
    options: tuple[str, ...]
    description: str = ""


@dataclass(frozen=True)
class Choices:
    """A list of some of a few names."""

    key: str
    default: tuple[str, ...]
    options: tuple[str, ...]
    description: str = ""


@dataclass(frozen=True)
class Flag:
    key: str
    default: bool
    description: str = ""


@dataclass(frozen=True)
class Pair:
    """[low, high], both in range, low < high; its default depends on other fields."""

    key: str
    range: Range
    description: str = ""


@dataclass(frozen=True)
class Text:
    key: str
    default: str | None = None
    max_chars: int | None = None
    description: str = ""


@dataclass(frozen=True)
class Whole:
    """An integer the spec keeps and nothing reads (a version the designer counts)."""

    key: str
    description: str = ""


@dataclass(frozen=True)
class Line:
    """A design line: design.line.parse_line reads it (and design.spec_schema describes it)."""

    key: str
    description: str = ""


@dataclass(frozen=True)
class Plans:
    """The CAD plans: design.plan_spec.parse_plans reads them."""

    key: str
    description: str = ""


Field: TypeAlias = Number | Choice | Choices | Flag | Pair | Text | Whole | Line | Plans


@dataclass(frozen=True)
class Group:
    """An object of the spec (``soil``, ``crest``, ...) and its fields, in order."""

    key: str
    fields: tuple[Field, ...]
    description: str = ""

    def get(self, key: str) -> Field | None:
        return next((f for f in self.fields if f.key == key), None)


@dataclass(frozen=True)
class Kind:
    """A kind of spec: its members (fields and groups) and which of them it requires."""

    name: str
    members: tuple[Field | Group, ...]
    required: tuple[str, ...]
    description: str = ""

    def member(self, key: str) -> Field | Group | None:
        return next((m for m in self.members if m.key == key), None)


SLOPE = Range(0.0, 90.0, low_open=True, high_open=True)  # deg
SECTION = (
    Group(
        "swale",
        (
            Parameter("depth_m", 0.5, Range(0.0, 10.0), "depth below the terrain [m]"),
            Parameter("bottom_width_m", 1.0, Range(0.0, 50.0), "dxB of paper Fig. 5 [m]"),
            Parameter("side_slope_deg", 20.0, SLOPE, "slope of the swale's sides [deg]"),
        ),
    ),
    Group("front_face", (Parameter("slope_deg", 33.7, SLOPE, "slope of the front face [deg]"),)),
    Group(
        "crest",
        (
            Parameter(
                "height_m",
                0.6,
                Range(0.0, 10.0, low_open=True),
                "above the terrain at the design line [m]",
            ),
            Parameter(
                "width_m", 0.5, Range(0.0, 50.0), "dxC of paper Fig. 5 (back-face offset) [m]"
            ),
        ),
    ),
    Group("back_face", (Parameter("slope_deg", 25.0, SLOPE, "slope of the back face [deg]"),)),
)
# dotted path -> its section parameter, in the order of Fig. 5
PARAMETERS: dict[str, Parameter] = {
    f"{group.key}.{p.key}": p for group in SECTION for p in group.fields if isinstance(p, Parameter)
}

# How a section parameter may vary along the station (paper Fig. 6a), within bounds that keep
# a revision's cost to what a walking excavator builds.
SINE = Group(
    "sine",
    (
        Number("amplitude", None, Range(), "the swing about the base value"),
        Number("wavelength_m", None, Range(0.0, 10_000.0, low_open=True), "along the station"),
        Number("phase_rad", 0.0, Range(-100.0, 100.0)),
    ),
    "value + amplitude sin(2 pi s / wavelength_m + phase_rad) at the station s",
)
STATION_M = Range(-1_000_000.0, 1_000_000.0)  # of a table's rows
MAX_TABLE_ROWS = 10_000

FREE_PARAMETERS = ("crest.height_m", "crest.width_m", "back_face.slope_deg")
# balance.bounds when the spec gives none, by free parameter (narrowed by design.spec to
# keep the crest above the terrain and the back face within the soil)
DEFAULT_BOUNDS = {
    "crest.height_m": (0.0, 3.0),
    "crest.width_m": (0.0, 10.0),
    "back_face.slope_deg": (5.0, 60.0),
}
PART_KEYS = ("swale", "front_face", "crest", "back_face")  # terrain.parts.Part keys, Fig. 5

SOIL_TYPE = Choice(
    "type",
    DEFAULT_SOIL,
    tuple(SOILS),
    "soil of the faces, a key of terrain/soils.py (unit weights, friction angle, cohesion, repose)",
)
SOIL = Group(
    "soil",
    (
        Number(
            "swell_factor",
            1.05,
            Range(0.0, 3.0, low_open=True),
            "placed (fill) volume = swell_factor x bank (cut) volume",
        ),
        Number("max_slope_deg", 45.0, SLOPE, "faces steeper than this are refused"),
        SOIL_TYPE,
    ),
)
FREE_PARAMETER = Choice(
    "free_parameter", FREE_PARAMETERS[0], FREE_PARAMETERS, "the balanced parameter"
)
BALANCE_BOUNDS = Pair(
    "bounds",
    reduce(Range.hull, (PARAMETERS[p].range for p in FREE_PARAMETERS)),
    "[low, high] of the free parameter's search; default by free parameter: "
    + ", ".join(f"{p} {list(b)}" for p, b in DEFAULT_BOUNDS.items()),
)
BALANCE_ENABLED = Flag("enabled", True, "false keeps the free parameter at its value")
BALANCE = Group("balance", (FREE_PARAMETER, BALANCE_BOUNDS, BALANCE_ENABLED))
LOCKED_PARTS = Choices(
    "locked_parts",
    PART_KEYS[:2],
    PART_KEYS,
    "parts a later survey leaves as they are (Sect. 2.3)",
)
REBALANCE = Group("rebalance", (LOCKED_PARTS,))
EXTENT = Group(
    "extent",
    (
        Number(
            "max_offset_m",
            15.0,
            Range(0.0, 200.0, low_open=True),
            "cells farther from the line are outside",
        ),
        Number(
            "terrain_smoothing_m",
            1.0,
            Range(0.0, 50.0),
            "the terrain the section stands on is smoothed over this length",
        ),
    ),
)
AT_LEAST_0 = Range(0.0)
ABOVE_0 = Range(0.0, low_open=True)
DRAINAGE = Group(
    "drainage",
    (
        Number(
            "runoff_coefficient",
            0.3,
            Range(0.0, 1.0, low_open=True),
            "C of the rational method Q = C i A",
        ),
        Number(
            "rain_intensity_mm_h", 100.0, ABOVE_0, "i, the design storm's rain intensity [mm/h]"
        ),
        Number("manning_n", 0.03, ABOVE_0, "Manning roughness of the swale lining [s/m^(1/3)]"),
        Number(
            "min_grade_percent", 0.5, AT_LEAST_0, "swale stretches with a lower grade count as flat"
        ),
        Number("pond_min_depth_m", 0.02, AT_LEAST_0, "ponds at least this deep are reported"),
        Number("pond_min_volume_m3", 0.01, AT_LEAST_0, "ponds at least this large are reported"),
    ),
    "settings of the drainage checks (design/checks.py)",
)
STABILITY = Group(
    "stability",
    (
        Number("slip_depth_m", 1.0, ABOVE_0, "vertical depth of the slip plane"),
        Number("warn_below", 1.3, AT_LEAST_0, "factor of safety below which a face is flagged"),
        Number(
            "refuse_below",
            1.0,
            AT_LEAST_0,
            "factor of safety (saturated) below which the spec is refused; 0 never refuses",
        ),
    ),
    "infinite-slope check of the faces",
)
COMPLETION = Group(
    "completion",
    (
        Number(
            "mean_abs_error_m",
            0.05,
            Range(0.0, 1.0, low_open=True),
            "a plan is complete when the mean |dz| over its cells is below this",
        ),
    ),
)

_COMMON: tuple[Field, ...] = (
    Text("name", "design", 200),
    Text("description"),
    Whole("version"),
)
EMBANKMENT = Kind(
    "embankment",
    (
        *_COMMON,
        Line(
            "design_line",
            "Polyline in site coordinates: [[x, y], ...], {points, smoothing} or COMPAS Polyline "
            "JSON. Swale on the left (d < 0), embankment on the right (d > 0) of the direction "
            "of travel.",
        ),
        *SECTION,
        SOIL,
        BALANCE,
        REBALANCE,
        EXTENT,
        DRAINAGE,
        STABILITY,
    ),
    required=("design_line",),
    description="a design line with the cross-section of paper Fig. 5, balanced by one free "
    "parameter (Sect. 2.2)",
)
MESH_PLANS = Kind(
    "mesh_plans",
    (*_COMMON, Plans("plans", "the CAD plans, built in turn"), COMPLETION, SOIL, DRAINAGE),
    required=("kind", "plans"),
    description="a sequence of CAD triangle meshes, the next active once the previous one is "
    "complete (Sect. 4.2)",
)
KINDS = {kind.name: kind for kind in (EMBANKMENT, MESH_PLANS)}
DEFAULT_KIND = EMBANKMENT.name


def default_of(kind: str, path: str) -> Any:
    """The default of the field at the dotted path in a spec of that kind; None when that
    kind has no such field or the field has no default."""
    group_key, _, key = path.rpartition(".")
    spec_kind = KINDS.get(kind)
    holder = spec_kind.member(group_key) if spec_kind is not None and group_key else None
    field = holder.get(key) if isinstance(holder, Group) else None
    return getattr(field, "default", None)


def is_number(value: object) -> bool:
    """A JSON number (not a bool), finite."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
