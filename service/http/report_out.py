"""A revision's progress report as a PDF (matplotlib's PdfPages) or a self-contained HTML
page (its images as data: URIs). Both print the rows of report_rows and draw the maps of
map_layers from one ProgressReport (service.pipeline.progress_report), so they cannot
disagree; numbers are written here only, in the units the rows name.
"""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

from embank.service.http.maps_out import every_step
from embank.service.pipeline.progress_report import MAX_POSE_GAP_S, ProgressReport, StateVolumes
from embank.terrain.elevation_map import ElevationMap

Rows = tuple[tuple[str, str], ...]
MAX_MAP_CELLS_ALONG = 400  # a map is drawn from every step-th cell beyond this
A4_IN = (8.27, 11.69)
LINES_PER_PAGE = 52
CAUSES = {"survey": "after a new survey", "design": "the first", "spec": "after a spec change"}
PART_NAMES = {
    "swale": "swale",
    "front_face": "front face",
    "crest": "crest",
    "back_face": "back face",
}
CHECK_ROWS = (
    ("drains", "swale drains"),
    ("stops_draining", "stopped draining since the revision before"),
    ("carries_design_storm", "swale carries the design storm"),
    ("ponds", "ponds on the design"),
    ("flat_stretches", "flat swale stretches"),
    ("overflow_stations", "stations where the storm overflows"),
    ("faces_flagged", "faces flagged (factor of safety)"),
    ("built_ponds", "ponds on the built surface"),
    ("error", "why they failed"),
)


@dataclass(frozen=True)
class MapLayer:
    """One map of the report, ready to draw (every step-th cell of a large site)."""

    title: str
    label: str
    cmap: str
    layer: ElevationMap
    limits: tuple[float, float]


def when(moment: datetime | None) -> str:
    return "unknown" if moment is None else moment.astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def volumes_text(v: StateVolumes) -> str:
    return f"cut {v.cut_m3:.2f}, fill {v.fill_m3:.2f}, net {v.net_m3:.2f} ({v.cells} cells)"


def metres(value: float | None) -> str:
    return "no known cell" if value is None else f"{value:.3f}"


def _said(value: object) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return str(value)


def report_title(report: ProgressReport) -> str:
    f = report.facts
    return f"Progress report of site {f.site}, design {f.design_id} ({f.design_name}), revision {f.number}"


def report_rows(report: ProgressReport) -> tuple[tuple[str, Rows], ...]:
    """(heading, ((label, value), ...)) of every section, as both formats print them."""
    f = report.facts
    site: Rows = (
        ("site", f.site),
        ("CRS", f.crs or "none (local metres)"),
        ("design", f"{f.design_id} ({f.design_name})"),
        ("revision", f"{f.number}, {CAUSES.get(f.cause, f.cause)}"),
        ("revision made", when(f.made_at)),
        ("survey it was made on", f"{f.survey_id}, taken {when(f.survey_taken_at)}"),
        ("first survey", f"{f.original_survey_id}, taken {when(f.original_taken_at)}"),
    )
    share = "n/a" if report.moved_share is None else f"{100 * report.moved_share:.1f} %"
    volumes: Rows = (
        ("designed (desired vs first survey, footprint)", volumes_text(report.designed)),
        ("moved (current vs first survey)", volumes_text(report.moved)),
        ("still to move (desired vs current, footprint)", volumes_text(report.left)),
        ("share moved toward the design", share),
    )
    errors: Rows = (
        ("mean |error| (swale and front face)", metres(report.mean_error_m)),
        ("95 % of |error| within", metres(report.p95_abs_error_m)),
        *(
            (f"mean |error| {name}", metres(report.error_by_part_m.get(key)))
            for key, name in PART_NAMES.items()
        ),
    )
    return (
        ("Site and revision", site),
        ("Volumes [m3]", volumes),
        ("Error against the desired surface [m]", errors),
        ("Design checks", _check_rows(f.checks)),
        ("Machine hours (estimated)", _hour_rows(report)),
    )


def _check_rows(checks) -> Rows:
    if not checks:
        return (("state", "not made for this revision"),)
    rows = [("state", str(checks.get("state", "done")))]
    rows += [(label, _said(checks[key])) for key, label in CHECK_ROWS if key in checks]
    return tuple(rows)


def _hour_rows(report: ProgressReport) -> Rows:
    how = (
        "how",
        f"from the times of the machine's poses up to the revision: gaps over "
        f"{MAX_POSE_GAP_S:g} s count as pauses",
    )
    if not report.facts.machine_hours:
        return (("machines", "none builds this design"), how)
    rows = tuple(
        (
            f"machine {m.machine}",
            f"{m.hours:.2f} h ({3600 * m.hours:.0f} s) from {m.poses} poses, "
            f"{when(m.first_at)} to {when(m.last_at)}",
        )
        for m in report.facts.machine_hours
    )
    return (*rows, how)


def map_layers(report: ProgressReport) -> tuple[MapLayer, ...]:
    """current, desired, cut/fill still to move, error."""
    frame = report.desired.frame
    step = max(1, -(-max(frame.rows, frame.cols) // MAX_MAP_CELLS_ALONG))

    def coarse(z: np.ndarray) -> ElevationMap:
        return every_step(ElevationMap(frame, z), None, step)[0]

    from embank.design.plan_maps import symmetric_limits, value_limits

    current, desired = report.current.z_m, report.desired.z_m
    heights = value_limits(current, desired)
    to_move = np.subtract(desired, current, dtype=np.float64)
    error = report.error.z_m
    return (
        MapLayer("current (the revision's survey)", "height [m]", "terrain", coarse(current), heights),
        MapLayer("desired surface", "height [m]", "terrain", coarse(desired), heights),
        MapLayer(
            "still to move: cut (red), fill (blue)", "desired - current [m]", "RdBu",
            coarse(to_move), symmetric_limits(to_move),
        ),
        MapLayer(
            "error along the normal (current - desired)", "error [m]", "PuOr_r",
            coarse(error), symmetric_limits(error),
        ),
    )  # fmt: skip


def _draw(ax, layer: MapLayer) -> None:
    from embank.design.plan_maps import draw_plan

    draw_plan(
        ax,
        layer.layer.frame,
        layer.layer.z_m,
        title=layer.title,
        label=layer.label,
        cmap=layer.cmap,
        limits=layer.limits,
    )


def _figure(size_in: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size_in, dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _lines(report: ProgressReport) -> list[tuple[str, bool]]:
    """(text, is heading) of the PDF's text pages."""
    out: list[tuple[str, bool]] = [(report_title(report), True)]
    for heading, rows in report_rows(report):
        out.append((heading, True))
        out += [(f"{label}: {value}", False) for label, value in rows]
    return out


def report_pdf(report: ProgressReport, section_png: bytes | None) -> bytes:
    """The report as PDF: its text (text a reader can extract: matplotlib's Type 3 fonts
    carry their characters' names),
    the four maps on one page, the section on the next."""
    from matplotlib.backends.backend_pdf import PdfPages

    out = io.BytesIO()
    with PdfPages(out, metadata={"Title": report_title(report), "CreationDate": None}) as pdf:
        for page in (*text_pages(report), maps_page(report), section_page(section_png)):
            pdf.savefig(page)
    return out.getvalue()


def text_pages(report: ProgressReport) -> list:
    """A4 figures of the title and the rows, LINES_PER_PAGE lines each."""
    lines = _lines(report)
    pages = []
    for start in range(0, len(lines), LINES_PER_PAGE):
        fig = _figure(A4_IN)
        for i, (text, heading) in enumerate(lines[start : start + LINES_PER_PAGE]):
            size, weight = (11, "bold") if heading else (8.5, "normal")
            fig.text(0.07, 0.95 - i * 0.017, text, fontsize=size, fontweight=weight)
        pages.append(fig)
    return pages


def maps_page(report: ProgressReport):
    """An A4 figure of the four maps."""
    fig = _figure(A4_IN)
    frame = report.desired.frame
    rows, cols = (4, 1) if frame.length_x_m >= 1.5 * frame.length_y_m else (2, 2)  # wide: stacked
    for i, layer in enumerate(map_layers(report)):
        _draw(fig.add_subplot(rows, cols, i + 1), layer)
    fig.suptitle(report_title(report), fontsize=10)
    fig.subplots_adjust(left=0.12, right=0.88, bottom=0.08, top=0.93, hspace=0.55, wspace=0.6)
    return fig


def section_page(section_png: bytes | None):
    """An A4 figure of the section picture (or a line saying there is none)."""
    fig = _figure(A4_IN)
    ax = fig.add_axes((0.05, 0.5, 0.9, 0.43))
    ax.set_axis_off()
    if section_png is None:
        ax.text(0.5, 0.5, "the section is not available in this installation", ha="center")
    else:
        from matplotlib.image import imread

        ax.imshow(imread(io.BytesIO(section_png), format="png"))
    fig.text(0.07, 0.95, "Section across the design line", fontsize=11, fontweight="bold")
    return fig


def _map_png(layer: MapLayer) -> bytes:
    frame = layer.layer.frame
    fig = _figure((6.4, 1.6 + 4.4 * min(frame.length_y_m / frame.length_x_m, 1.5)))
    _draw(fig.add_subplot(1, 1, 1), layer)
    fig.subplots_adjust(left=0.16, right=0.86, bottom=0.2, top=0.9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")  # no bbox_inches="tight": it draws the figure twice
    return buf.getvalue()


def _img(png: bytes, alt: str) -> str:
    data = base64.b64encode(png).decode()
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


STYLE = (
    "body{font-family:sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;color:#222}"
    "table{border-collapse:collapse;margin-bottom:1rem}th,td{text-align:left;padding:.2rem .8rem;"
    "border-bottom:1px solid #ddd;vertical-align:top}th{font-weight:normal;color:#555}"
    "figure{display:inline-block;margin:0 1rem 1rem 0}img{max-width:100%}"
)


def report_html(report: ProgressReport, section_png: bytes | None) -> bytes:
    """The report as one HTML page needing nothing else: the same rows as tables, the maps
    and the section as PNG data: URIs."""
    title = html.escape(report_title(report))
    parts = [
        f'<!doctype html>\n<html lang="en"><head><meta charset="utf-8"><title>{title}</title>'
        f"<style>{STYLE}</style></head><body><h1>{title}</h1>"
    ]
    for heading, rows in report_rows(report):
        cells = "".join(
            f'<tr><th scope="row">{html.escape(label)}</th><td>{html.escape(value)}</td></tr>'
            for label, value in rows
        )
        parts.append(f"<h2>{html.escape(heading)}</h2><table><tbody>{cells}</tbody></table>")
    parts.append("<h2>Maps</h2>")
    for layer in map_layers(report):
        caption = html.escape(layer.title)
        parts.append(
            f"<figure>{_img(_map_png(layer), layer.title)}<figcaption>{caption}</figcaption></figure>"
        )
    parts.append("<h2>Section across the design line</h2>")
    if section_png is None:
        parts.append("<p>The section is not available in this installation.</p>")
    else:
        parts.append(f"<figure>{_img(section_png, 'section across the design line')}</figure>")
    parts.append("</body></html>\n")
    return "".join(parts).encode()
