"""What `embank demo` shows at the end: the metrics table beside the paper's, and the pictures.

The table compares revision 1 and the final revision with the paper's S-curve (Sect. 4.1):
volumes, the free parameter, the mean error, the machine's work. The error is the one
`embank simulate` reports (fabrication/report.py, whose functions it calls): along the
desired surface's normal, overall over the worked parts (swale and front face), and per
part for every part, the crest and back face marked as not finished by the machine
(placed by dumping, out of the arm's reach, Sect. 3 and Fig. 9). The pictures are the
service's renderings of the revisions and a shaded height picture of the survey and of
the built surface.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from embank.clients.design_client import DesignClient
    from embank.fabrication.mission import MissionProgress
    from embank.schemas.service import RevisionPublic
    from embank.terrain.elevation_map import ElevationMap
    from embank.terrain.parts import Part
    from embank.worker.sim import WorkerProgress

# the paper's S-curve (Sect. 4.1, FACTS.md): cut, fill, mean error per cell overall and on the
# concave first part, machine hours
PAPER = {
    "cut_m3": 30.60,
    "fill_m3": 32.20,
    "error_m": 0.056,
    "first_half_error_m": 0.038,
    "hours": 6.0,
}


def latest_revision(client: DesignClient, site: str, design_id: int) -> RevisionPublic:
    """The design's newest revision; RuntimeError when it has none."""
    revision = client.latest_revision(site, design_id)
    if revision is None:
        raise RuntimeError(f"design {design_id} of site {site!r} has no revision")
    return revision


def pictures(
    client: DesignClient, site: str, design_id: int, first_number: int, out: Path
) -> tuple[Path, ...]:
    """The service's pictures of the first and the final revision, and the built surface."""
    final = latest_revision(client, site, design_id).number
    wanted: dict[str, tuple[Literal["cutfill", "section"], int]] = {
        "design-cutfill.png": ("cutfill", first_number),
        "final-cutfill.png": ("cutfill", final),
        "final-section.png": ("section", final),
    }
    written = []
    for name, (kind, number) in wanted.items():
        written.append(_write(out / name, client.picture(site, design_id, kind, number)))
    written.append(_write(out / "final-error.png", client.error_map(site, design_id, format="png")))
    built = built_surface(client, site, design_id)
    title = "built: the excavator's map over the drone survey"
    written.append(write_survey_png(built, out / "built.png", title=title))
    return tuple(written)


def built_surface(client: DesignClient, site: str, design_id: int) -> ElevationMap:
    """The latest survey, with the cells it does not know (the excavator sees only around
    itself) taken from the design's original survey: what stands on the site now."""
    import numpy as np

    design = client.design(site, design_id)
    original = _survey_map(client, site, design.original_survey_id, of=f"design {design_id}")
    latest = client.survey_map(site, client.surveys(site)[-1].id)
    return latest.with_z(np.where(np.isnan(latest.z_m), original.z_m, latest.z_m))


def _survey_map(client: DesignClient, site: str, survey_id: int | None, *, of: str) -> ElevationMap:
    """The map of the survey ``of`` (a design, a revision) names; RuntimeError when none."""
    if survey_id is None:
        raise RuntimeError(f"site {site!r}: {of} names no survey")
    return client.survey_map(site, survey_id)


def _write(path: Path, data: bytes) -> Path:
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_bytes(data)
    tmp.replace(path)
    return path


@dataclass(frozen=True)
class _BuiltSite:
    """The built surface in the place of the simulator's true ground."""

    ground: object  # ElevationMap

    def ground_map(self):
        return self.ground


@dataclass(frozen=True)
class _BuiltMission:
    site: _BuiltSite
    desired: object  # ElevationMap
    part: object  # ndarray uint8


@dataclass(frozen=True)
class _BuiltResult:
    """The fields of fabrication's ExperimentResult that its report's error functions read
    (``evaluation_parts``, ``final_errors_m``), filled from the service's maps."""

    mission: _BuiltMission
    eval_part: object = None


@dataclass(frozen=True)
class PartErrors:
    """Mean |normal error| [m] as ``embank simulate`` reports it (fabrication/report.py):
    ``overall_m`` over the worked parts (swale and front face), ``by_part_m`` for every part
    with cells, the two halves of the line over the worked parts; ``worked_cells`` counted."""

    overall_m: float
    by_part_m: dict[Part, float]
    first_half_m: float
    second_half_m: float
    worked_cells: int
    resolution_m: float


def _mean_abs_m(err, cells) -> float:
    """Mean |err| over ``cells``, as build_report's; cells the excavator's map and the drone
    survey both leave unknown (NaN) are left out."""
    import numpy as np

    values = np.abs(err[cells])
    values = values[np.isfinite(values)]
    return float(values.mean()) if values.size else float("nan")


def _part_errors(
    client: DesignClient, site: str, design_id: int, final: RevisionPublic
) -> PartErrors:
    """The built surface's errors against the final revision, on fabrication's footprint."""
    import numpy as np

    from embank.design.revision import compute_revision
    from embank.fabrication.report import evaluation_parts, final_errors_m
    from embank.terrain.parts import WORKED_PARTS, Part

    design = client.design(site, design_id)
    original = _survey_map(client, site, design.original_survey_id, of=f"design {design_id}")
    basis = _survey_map(client, site, final.survey_id, of=f"revision {final.number}")
    # the service's revision, recomputed here for its part layer (same code, same inputs)
    result = compute_revision(design.spec, original, basis)
    built = built_surface(client, site, design_id)
    mission = _BuiltMission(_BuiltSite(built), result.desired, np.asarray(result.part))
    measured = _BuiltResult(mission)
    part = evaluation_parts(measured)
    err = final_errors_m(measured)  # along the desired surface's normal (Sect. 4)
    worked = np.isin(part, WORKED_PARTS)
    by_part: dict[Part, float] = {
        p: _mean_abs_m(err, part == p) for p in Part if p is not Part.OUTSIDE and (part == p).any()
    }
    # the paper reports the first (concave) part of the S apart from the whole (Sect. 4.1)
    first = _station_share(result.desired.frame, result.design_line_xy) < 0.5
    return PartErrors(
        overall_m=_mean_abs_m(err, worked),
        by_part_m=by_part,
        first_half_m=_mean_abs_m(err, worked & first),
        second_half_m=_mean_abs_m(err, worked & ~first),
        worked_cells=int(worked.sum()),
        resolution_m=result.desired.frame.resolution_m,
    )


def _station_share(frame, line_xy):
    """Share 0..1 of the design line's length at the closest point to each cell centre."""
    import shapely

    x_m, y_m = frame.cell_centers()
    points = shapely.points(x_m.ravel(), y_m.ravel())
    line = shapely.LineString(line_xy)
    return shapely.line_locate_point(line, points, normalized=True).reshape(frame.shape)


# the parts outside the overall figure: the back face is out of the arm's reach (Sect. 3,
# Fig. 9), so the machine never dumps there (fabrication/reach.py, the paper's work zone); the
# crest is placed by dumping and worked only where the arm reaches it from the driving path,
# which the demo, knowing no path, cannot tell apart
NOT_WORKED_NOTES = {
    "crest": "(dumped; worked where in reach)",
    "back_face": "(not built: out of reach)",
}


def _error_rows(
    errors: PartErrors, mission: MissionProgress | None
) -> list[tuple[str, str, str, str]]:
    """The error rows: overall over the worked parts, then every part, then the halves."""
    from embank.terrain.parts import WORKED_PARTS

    paper = _f(PAPER["error_m"], 3)
    rows = [
        ("mean |error| overall [m]", "", _f(errors.overall_m, 3), paper),
        (
            "  simulator's true ground, parts in reach incl. crest [m]",
            "",
            _f(None if mission is None else mission.mean_error_m, 3),
            "",
        ),
    ]
    for part, value in errors.by_part_m.items():
        label = f"  {part.key.replace('_', ' ')} [m]"
        if part not in WORKED_PARTS:
            label = f"{label} {NOT_WORKED_NOTES[part.key]}"
        rows.append((label, "", _f(value, 3), ""))
    rows += [
        (
            "  first half of the line [m]",
            "",
            _f(errors.first_half_m, 3),
            _f(PAPER["first_half_error_m"], 3),
        ),
        ("  second half of the line [m]", "", _f(errors.second_half_m, 3), ""),
    ]
    return rows


def _notes(errors: PartErrors) -> tuple[str, ...]:
    """The notes under the table, one wrapped paragraph each."""
    import textwrap

    paragraphs = (
        "mean |error|: along the desired surface's normal, of the built surface (the"
        " excavator's map over the drone survey) against the final revision, over the worked"
        f" parts (swale and front face: {errors.worked_cells:,} cells at"
        f" {errors.resolution_m} m), as `embank simulate` measures it (fabrication/report.py);"
        " the halves of the line are over the worked parts too (the paper's 0.038 m is its"
        " concave first part). The true-ground row is the simulated worker's own figure on the"
        " simulator's true ground, over the parts its arm reaches from its driving path (swale,"
        " front face and the crest where in reach: fabrication/reach.py), as `embank simulate`"
        " reports it beside the error on the machine's own map.",
        "crest: placed by dumping from the driving path and worked only where the arm reaches"
        " it, so it is in the true-ground row, not in the overall error on the map. back face:"
        " out of the arm's reach (paper Sect. 3, Fig. 9), so the machine neither dumps nor"
        " works there; it counts in the design's volumes only.",
        "paper: the S-curve of Sect. 4.1 (cut, fill, mean error per cell, 6 h of machine time).",
    )
    return tuple(textwrap.fill(text, width=90, subsequent_indent="  ") for text in paragraphs)


def print_metrics(
    client: DesignClient,
    site: str,
    design_id: int,
    first: RevisionPublic,
    worker: WorkerProgress | None,
    wall_s: float,
) -> None:
    final = latest_revision(client, site, design_id)
    errors = _part_errors(client, site, design_id, final)
    mission = None if worker is None else worker.mission
    hours = None if mission is None else mission.machine_hours.get("total")
    excavator_surveys = sum(s.source == "excavator" for s in client.surveys(site))
    rows = [
        ("", "revision 1", f"final ({final.number})", "paper"),
        (
            "cut (bank) [m3]",
            _f(first.volumes.get("cut_m3")),
            _f(final.volumes.get("cut_m3")),
            _f(PAPER["cut_m3"]),
        ),
        (
            "fill (placed) [m3]",
            _f(first.volumes.get("fill_m3")),
            _f(final.volumes.get("fill_m3")),
            _f(PAPER["fill_m3"]),
        ),
        (first.free_parameter + " [m]", _f(first.free_value, 3), _f(final.free_value, 3), ""),
        *_error_rows(errors, mission),
        ("moved, bank [m3]", "", _f(None if mission is None else mission.volume_moved_m3), ""),
        ("lost on the way [m3]", "", _f(None if mission is None else mission.lost_m3), ""),
        ("dig cycles", "", "" if mission is None else str(mission.cycles), ""),
        ("machine hours", "", _f(hours), _f(PAPER["hours"], 1)),
        ("revisions / excavator surveys", "", f"{final.number} / {excavator_surveys}", ""),
        ("wall time [s]", "", _f(wall_s, 0), ""),
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    print()
    for row in rows:
        print(
            "  ".join(
                cell.ljust(w) if i == 0 else cell.rjust(w)
                for i, (cell, w) in enumerate(zip(row, widths, strict=True))
            )
        )
    print()
    print("\n".join(_notes(errors)))
    print()


def _f(value: float | None, digits: int = 2) -> str:
    import math

    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{float(value):.{digits}f}"


def write_survey_png(
    elevation: ElevationMap,
    path: Path | str,
    *,
    title: str = "synthetic drone survey, lowest-cluster ground",
) -> Path:
    """A shaded height picture of the map (matplotlib, no pyplot state); returns the path."""
    import numpy as np
    from matplotlib.colors import LightSource
    from matplotlib.figure import Figure

    frame = elevation.frame
    z = np.ma.masked_invalid(elevation.z_m)
    fig = Figure(figsize=(6.0, 7.5), dpi=110)
    ax = fig.add_subplot()
    extent = (frame.origin_x_m, frame.max_x_m, frame.origin_y_m, frame.max_y_m)
    shade = LightSource(azdeg=315, altdeg=45).shade(
        np.where(z.mask, np.nanmean(elevation.z_m), z.filled(0.0)),
        cmap=_cmap(),
        vert_exag=4.0,
        dx=frame.resolution_m,
        dy=frame.resolution_m,
        blend_mode="soft",
    )
    ax.imshow(shade, origin="lower", extent=extent)
    image = ax.imshow(z, origin="lower", extent=extent, cmap=_cmap(), alpha=0.0)
    bar = fig.colorbar(image, ax=ax, label="height [m]", shrink=0.8)
    if bar.solids is not None:  # the bar opaque, though the image it scales is not
        bar.solids.set_alpha(1.0)
    ax.set_title(f"{title}\n{frame.rows} x {frame.cols} cells at {frame.resolution_m} m")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    fig.savefig(path)
    return Path(path)


def _cmap():
    from matplotlib import colormaps

    return colormaps["terrain"]
