"""RevisionResult: what one design revision hands to the service and the fabrication simulator."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from functools import partial
from types import MappingProxyType
from typing import Any

import numpy as np

from embank.terrain.elevation_map import ElevationMap


@dataclass(frozen=True)
class PartVolumes:
    """Cut and fill [m3] of the cells of one terrain.parts.Part."""

    cut_m3: float
    fill_m3: float


@dataclass(frozen=True)
class PlanStatus:
    """One mesh plan against the survey: its surveyed cells, their mean |error| [m] (NaN when
    none is surveyed) and whether that error is within the plan's tolerance."""

    name: str
    cells: int
    mean_abs_error_m: float
    complete: bool


# Fields of Volumes that a kind of revision leaves out (None) and as_dict() omits.
_OPTIONAL = (
    "cut_so_far_m3",
    "fill_so_far_m3",
    "unplaced_m3",
    "imbalance_m3",
    "needed_m3",
    "available_m3",
    "free_parameter",
    "free_value",
    "balanced",
    "message",
    "active_plan",
)


@dataclass(frozen=True)
class Volumes:
    """The volumes of one revision [m3]; placed (fill) volume = swell_factor x bank (cut) volume.

    cut_m3, fill_m3 : of the whole design against the original terrain.
    swell_factor : placed / bank volume of the soil (1.05 in the paper).
    parts : cut and fill per Part key ("swale", "front_face", ...), OUTSIDE left out.
    cut_so_far_m3, fill_so_far_m3 : of the current survey against the original terrain;
        unplaced_m3 = swell x cut so far - fill so far (dug and not on the map).
    imbalance_m3 : needed - available placed volume (> 0: soil missing), see design.balance;
        needed_m3 and available_m3 only for an embankment.
    free_parameter, free_value, balanced, message : the balance, as on RevisionResult.
    active_plan, plans : only for mesh plans.
    A field left at None is a quantity this kind of revision does not have.
    """

    cut_m3: float
    fill_m3: float
    swell_factor: float
    cut_so_far_m3: float | None = None
    fill_so_far_m3: float | None = None
    unplaced_m3: float | None = None
    parts: Mapping[str, PartVolumes] = field(default_factory=lambda: MappingProxyType({}))
    imbalance_m3: float | None = None
    needed_m3: float | None = None
    available_m3: float | None = None
    free_parameter: str | None = None
    free_value: float | None = None
    balanced: bool | None = None
    message: str | None = None
    active_plan: int | None = None
    plans: tuple[PlanStatus, ...] = ()

    def __post_init__(self) -> None:
        # a value all the way down: parts read-only, plans a tuple
        object.__setattr__(self, "parts", MappingProxyType(dict(self.parts)))
        object.__setattr__(self, "plans", tuple(self.plans))

    def __reduce__(self):
        # pickled to and from a compute process (service.compute.processes): a mappingproxy
        # does not pickle; __post_init__ makes the plain dict read-only again
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        return (partial(type(self), **{**values, "parts": dict(self.parts)}), ())

    @property
    def net_m3(self) -> float:
        """fill - cut of the design [m3]."""
        return self.fill_m3 - self.cut_m3

    def as_dict(self) -> dict[str, Any]:
        """The JSON-ready document the service stores and the CLI writes (volumes.json).

        None fields, no parts and no plans are left out; a plan's unknown error stays NaN.
        """
        doc: dict[str, Any] = {
            "cut_m3": self.cut_m3,
            "fill_m3": self.fill_m3,
            "net_m3": self.net_m3,
            "swell_factor": self.swell_factor,
        }
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _OPTIONAL and value is not None:
                doc[f.name] = value
        if self.parts:
            doc["parts"] = {
                key: {"cut_m3": p.cut_m3, "fill_m3": p.fill_m3} for key, p in self.parts.items()
            }
        if self.plans:
            doc["plans"] = [
                {
                    "name": s.name,
                    "cells": s.cells,
                    "mean_abs_error_m": s.mean_abs_error_m,
                    "complete": s.complete,
                }
                for s in self.plans
            ]
        return doc


@dataclass(frozen=True, eq=False)
class RevisionResult:
    """The desired map and its parts, the design line and the volumes of one revision.

    part : (rows, cols) uint8 terrain.parts.Part labels (the excavator works SWALE and FRONT_FACE).
    design_line_xy : (N, 2) site coordinates of the design line.
    volumes : the revision's Volumes; ``volumes.as_dict()`` is the JSON document of them.
    imbalance_m3 : needed - available placed volume (> 0: soil missing), see design.balance.
    checks : the counts of design.checks (ponds, flat stretches, drains, ...) when computed.
    Holds arrays, so ``==`` is identity.
    """

    desired: ElevationMap
    part: np.ndarray
    design_line_xy: np.ndarray
    volumes: Volumes
    free_parameter: str
    free_value: float
    balanced: bool
    imbalance_m3: float
    message: str = ""
    active_plan: int | None = None
    checks: Mapping[str, Any] | None = None  # design.checks counts, when the caller ran them
