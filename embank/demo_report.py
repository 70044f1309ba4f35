"""What `embank demo` shows at the end: the metrics table beside the paper's, and the pictures.

The table compares revision 1 and the final revision with the paper's S-curve (Sect. 4.1):
volumes, the free parameter, the mean error per part of the embankment and per half of the
line, the machine's work. The pictures are the service's renderings of the revisions and a
shaded height picture of the survey and of the built surface.
"""

from __future__ import annotations

from pathlib import Path

# the paper's S-curve (Sect. 4.1, FACTS.md): cut, fill, mean error per cell overall and on the
# concave first part, machine hours
PAPER = {
    "cut_m3": 30.60,
    "fill_m3": 32.20,
    "error_m": 0.056,
    "first_half_error_m": 0.038,
    "hours": 6.0,
}


def pictures(client, site: str, design_id: int, first_number: int, out: Path) -> tuple[Path, ...]:
    """The service's pictures of the first and the final revision, and the built surface."""
    final = client.latest_revision(site, design_id).number
    wanted = {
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


def built_surface(client, site: str, design_id: int):
    """The latest survey, with the cells it does not know (the excavator sees only around
    itself) taken from the design's original survey: what stands on the site now."""
    import numpy as np

    design = client.design(site, design_id)
    original = client.survey_map(site, design.original_survey_id)
    latest = client.survey_map(site, client.surveys(site)[-1].id)
    return latest.with_z(np.where(np.isnan(latest.z_m), original.z_m, latest.z_m))


def _write(path: Path, data: bytes) -> Path:
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_bytes(data)
    tmp.replace(path)
    return path


def _part_errors(client, site: str, design_id: int, final) -> dict[str, float]:
    """Mean |normal error| of the latest survey per part of the final revision (and overall)."""
    import numpy as np

    from design.parts import Part
    from design.revision import compute_revision
    from terrain.metrics import mean_abs_error_m

    design = client.design(site, design_id)
    original = client.survey_map(site, design.original_survey_id)
    basis = client.survey_map(site, final.survey_id)
    # the service's revision, recomputed here for its part layer (same code, same inputs)
    result = compute_revision(design.spec, original, basis)
    current = built_surface(client, site, design_id)
    part = np.asarray(result.part)
    footprint = part != Part.OUTSIDE
    errors = {"overall": mean_abs_error_m(current, result.desired, mask=footprint)}
    for p in (Part.SWALE, Part.FRONT_FACE, Part.CREST, Part.BACK_FACE):
        errors[p.name.lower().replace("_", " ")] = mean_abs_error_m(
            current, result.desired, mask=part == p
        )
    # the paper reports the first (concave) part of the S apart from the whole (Sect. 4.1)
    first_half = footprint & (_station_share(result.desired.frame, result.design_line_xy) < 0.5)
    errors["first half of the line"] = mean_abs_error_m(current, result.desired, mask=first_half)
    errors["second half of the line"] = mean_abs_error_m(
        current, result.desired, mask=footprint & ~first_half
    )
    return errors


def _station_share(frame, line_xy):
    """Share 0..1 of the design line's length at the closest point to each cell centre."""
    import shapely

    x_m, y_m = frame.cell_centers()
    points = shapely.points(x_m.ravel(), y_m.ravel())
    line = shapely.LineString(line_xy)
    return shapely.line_locate_point(line, points, normalized=True).reshape(frame.shape)


def print_metrics(client, site: str, design_id: int, first, worker: dict, wall_s: float) -> None:
    final = client.latest_revision(site, design_id)
    errors = _part_errors(client, site, design_id, final)
    hours = worker.get("machine_hours") or {}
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
        ("mean |error| overall [m]", "", _f(errors.pop("overall"), 3), _f(PAPER["error_m"], 3)),
    ]
    paper_first = _f(PAPER["first_half_error_m"], 3)
    rows += [
        (f"  {name} [m]", "", _f(value, 3), paper_first if name.startswith("first") else "")
        for name, value in errors.items()
    ]
    rows += [
        ("moved, bank [m3]", "", _f(worker.get("volume_moved_m3")), ""),
        ("lost on the way [m3]", "", _f(worker.get("lost_m3")), ""),
        ("dig cycles", "", str(worker.get("cycles", "")), ""),
        ("machine hours", "", _f(hours.get("total")), _f(PAPER["hours"], 1)),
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


def _f(value, digits: int = 2) -> str:
    import math

    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{float(value):.{digits}f}"


def write_survey_png(
    elevation, path, *, title: str = "synthetic drone survey, lowest-cluster ground"
):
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
    fig.colorbar(image, ax=ax, label="height [m]", shrink=0.8).solids.set_alpha(1.0)
    ax.set_title(f"{title}\n{frame.rows} x {frame.cols} cells at {frame.resolution_m} m")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    fig.savefig(path)
    return Path(path)


def _cmap():
    from matplotlib import colormaps

    return colormaps["terrain"]
