"""A stand-in design engine with analytic results, for service tests (not a design model).

Spec: ``{"pad": {"min_x_m", "min_y_m", "max_x_m", "max_y_m"}, "swell_factor": s}``. The
desired map levels the pad at the height h where fill = s * cut (bisection), leaving the
terrain outside it as surveyed; ``{"impossible": true}`` never balances.

For the crash and worker tests: in a process whose environment sets KILL_ENV (the crash
tests' `embank serve`), a current map holding a height of KILLER_HEIGHT_M or more SIGKILLs
the process computing it (a revision that always kills its worker), ``"sleep_s": t`` in the
spec makes each compute take t seconds longer, and ``"started_file": path`` has each compute
create that file as it begins (a test waits for it). For the worker tests (in-process
servers), on a later survey (original is not current): ``"meet": true`` waits until a second
compute meets this one at MEETING (or fails after WAIT_S, or ``"meet_s"``), ``"hold": true``
until HOLD is set.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np

from embank.design.errors import DesignError, SpecError
from embank.design.result import RevisionResult, Volumes
from embank.terrain.parts import Part

PAD_KEYS = ("min_x_m", "min_y_m", "max_x_m", "max_y_m")
KILLER_HEIGHT_M = 666.0
KILL_ENV = "EMBANK_STANDIN_KILLS"  # "1": the killer height kills (never in the test process)
MEETING = threading.Barrier(2)
HOLD = threading.Event()
WAIT_S = 5.0


class StandinEngine:
    def parse(self, spec_doc: dict) -> dict:
        pad = spec_doc.get("pad")
        if not isinstance(pad, dict):
            raise SpecError("pad must be an object with min_x_m, min_y_m, max_x_m, max_y_m")
        for key in PAD_KEYS:
            if not isinstance(pad.get(key), int | float):
                raise SpecError(f"pad.{key} must be a number")
        if pad["max_x_m"] <= pad["min_x_m"] or pad["max_y_m"] <= pad["min_y_m"]:
            raise SpecError("pad.max_x_m and pad.max_y_m must exceed the minimum corner")
        return {"kind": "pad"}

    def compute(self, spec_doc, original, current) -> RevisionResult:
        self.parse(spec_doc)
        if os.environ.get(KILL_ENV) == "1" and np.nanmax(current.z_m) >= KILLER_HEIGHT_M:
            os.kill(os.getpid(), signal.SIGKILL)
        if spec_doc.get("started_file"):
            Path(spec_doc["started_file"]).touch()
        time.sleep(float(spec_doc.get("sleep_s", 0.0)))
        if original is not current:
            _wait_for_others(spec_doc)
        pad = spec_doc["pad"]
        swell = float(spec_doc.get("swell_factor", 1.0))
        x, y = current.frame.cell_centers()
        inside = (
            (x >= pad["min_x_m"])
            & (x <= pad["max_x_m"])
            & (y >= pad["min_y_m"])
            & (y <= pad["max_y_m"])
        )
        inside &= ~np.isnan(current.z_m)
        if not inside.any():
            raise DesignError("pad covers no known cell of the survey")
        z = current.z_m.astype(np.float64)
        area = current.frame.cell_area_m2
        level = _balanced_level(z[inside], swell)
        desired = np.where(inside, level, z)
        cut = float(np.clip(z - desired, 0, None)[inside].sum() * area)
        fill = float(np.clip(desired - z, 0, None)[inside].sum() * area)
        imbalance = fill - swell * cut
        impossible = bool(spec_doc.get("impossible"))
        return RevisionResult(
            desired=current.with_z(desired),
            part=inside.astype(np.uint8) * Part.FRONT_FACE,  # the pad is worked
            design_line_xy=np.array(
                [[pad["min_x_m"], pad["min_y_m"]], [pad["max_x_m"], pad["max_y_m"]]]
            ),
            volumes=Volumes(cut_m3=cut, fill_m3=fill, swell_factor=swell),
            free_parameter="pad_height_m",
            free_value=float(level),
            balanced=not impossible and abs(imbalance) < 1e-3 * max(1.0, cut),
            imbalance_m3=5.0 if impossible else imbalance,
        )

    def export(self, kind, desired, part, design_line_xy, **how) -> bytes:
        raise NotImplementedError(f"the stand-in engine exports no {kind}")

    def picture(self, kind, **maps) -> bytes:
        raise NotImplementedError(f"the stand-in engine draws no {kind} picture")


def _wait_for_others(spec_doc: dict) -> None:
    if spec_doc.get("meet_dir"):
        _meet_across_processes(Path(spec_doc["meet_dir"]))
    if spec_doc.get("meet"):
        wait_s = float(spec_doc.get("meet_s", WAIT_S))
        try:
            MEETING.wait(timeout=wait_s)
        except threading.BrokenBarrierError:
            MEETING.reset()
            raise DesignError(f"no second compute met this one within {wait_s:g} s") from None
    if spec_doc.get("hold") and not HOLD.wait(timeout=30.0):
        raise DesignError("HOLD was not released within 30 s")


def _meet_across_processes(folder: Path) -> None:
    """Each compute leaves a file named by its pid and waits for a second pid's file: two
    computes meet only when two processes compute at once."""
    (folder / f"{os.getpid()}.pid").touch()
    deadline = time.monotonic() + WAIT_S
    while len(list(folder.glob("*.pid"))) < 2:
        if time.monotonic() > deadline:
            raise DesignError(f"no compute of another process met this one within {WAIT_S:g} s")
        time.sleep(0.01)


def _balanced_level(z: np.ndarray, swell: float) -> float:
    """h with sum(max(h - z, 0)) = swell * sum(max(z - h, 0)), by bisection."""
    lo, hi = float(z.min()), float(z.max())
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if np.clip(mid - z, 0, None).sum() > swell * np.clip(z - mid, 0, None).sum():
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


class ExportingStandinEngine(StandinEngine):
    """The stand-in with the real mesh and LandXML exports of design.exports (tests of the
    export limits and cache), counting the exports it made."""

    made = 0

    def export(self, kind, desired, part, design_line_xy, *, created_at=None, **how) -> bytes:
        from embank.design import exports

        type(self).made += 1
        return exports.export_bytes(
            desired, kind, part=part, design_line_xy=design_line_xy, created=created_at, **how
        )
