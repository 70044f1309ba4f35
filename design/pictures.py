"""Pictures of a design (PNG via matplotlib's Agg canvas, no pyplot state).

* plan_png: plan view with hillshade, cut in red and fill in blue, and the design line (paper Fig. 7).
* height_png: plan view of the heights themselves: hillshade under a height colour scale with its legend.
* section_png: a section across the line at a station: terrain, design, cut and fill (Fig. 6b,
  17), and the parts under it in their colours.
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path

import numpy as np

from embank.design.errors import GeometryError
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.part_colours import part_hex
from embank.terrain.parts import Part

VERTICAL_EXAGGERATION = 2.0


def _figure(width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    return buf.getvalue()


def _hillshade(surface: ElevationMap, *, step: int = 1, rows=None, cols=None) -> np.ndarray:
    """Hillshade in [0, 1] of every step-th cell (of the first rows x cols), north up (row 0
    at the top), unknown cells at the mean."""
    from matplotlib.colors import LightSource

    z = surface.z_m[:rows:step, :cols:step].astype(np.float64)
    z_filled = np.where(np.isnan(z), np.nanmean(z) if np.isfinite(z).any() else 0.0, z)
    res = surface.frame.resolution_m * step
    return LightSource(azdeg=315, altdeg=45).hillshade(
        z_filled[::-1], vert_exag=2.0, dx=res, dy=res
    )


def _block_max(a: np.ndarray, k: int, rows: int, cols: int) -> np.ndarray:
    """(rows / k, cols / k) maxima of k x k blocks of a[:rows, :cols]."""
    if k == 1:
        return a[:rows, :cols]
    return a[:rows, :cols].reshape(rows // k, k, cols // k, k).max(axis=(1, 3))


def plan_png(
    original: ElevationMap,
    desired: ElevationMap,
    *,
    design_line_xy: np.ndarray | None = None,
    title: str = "cut (red) and fill (blue)",
) -> bytes:
    """Plan view of the desired surface: hillshade, dz = desired - original in red (cut) / blue (fill)."""
    frame = desired.frame
    extent = (frame.origin_x_m, frame.max_x_m, frame.origin_y_m, frame.max_y_m)
    shade = _hillshade(desired)
    dz = desired.z_m.astype(np.float64) - original.z_m.astype(np.float64)
    dz = np.ma.masked_where(~(np.abs(dz) > 1e-3), dz)
    limit = float(np.abs(dz).max()) if dz.count() else 1.0
    fig = _figure(7.0, 7.0 * frame.length_y_m / max(frame.length_x_m, 1e-9) + 0.5)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(shade, cmap="gray", extent=extent, origin="upper", vmin=0, vmax=1)
    image = ax.imshow(
        dz, cmap="RdBu", vmin=-limit, vmax=limit, extent=extent, origin="lower", alpha=0.75
    )
    if design_line_xy is not None and len(design_line_xy):
        line = np.asarray(design_line_xy)
        ax.plot(line[:, 0], line[:, 1], "k--", lw=1.2, label="design line")
        ax.plot(*line[0], "ko", ms=4)
        ax.legend(loc="upper left", fontsize=8)
    fig.colorbar(image, ax=ax, shrink=0.8, label="dz [m]  (red: cut, blue: fill)")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_title(title)
    ax.set_aspect("equal")
    return _png(fig)


def height_png(
    surface: ElevationMap,
    *,
    design_line_xy: np.ndarray | None = None,
    title: str = "desired surface: height [m]",
) -> bytes:
    """Plan view of the heights: hillshade blended with a terrain colour scale, and its legend."""
    from matplotlib.colors import LightSource

    frame = surface.frame
    extent = (frame.origin_x_m, frame.max_x_m, frame.origin_y_m, frame.max_y_m)
    z = surface.z_m.astype(np.float64)
    known = np.isfinite(z)
    low, high = (float(z[known].min()), float(z[known].max())) if known.any() else (0.0, 1.0)
    high = high if high > low else low + 1.0
    res = frame.resolution_m
    shade = LightSource(azdeg=315, altdeg=45).hillshade(  # row 0 at the top: north up
        np.where(known, z, low)[::-1], vert_exag=2.0, dx=res, dy=res
    )
    fig = _figure(7.0, 7.0 * frame.length_y_m / max(frame.length_x_m, 1e-9) + 0.5)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(
        np.ma.masked_where(~known[::-1], shade),
        cmap="gray",
        extent=extent,
        origin="upper",
        vmin=0,
        vmax=1,
    )
    image = ax.imshow(
        np.ma.masked_where(~known, z),
        cmap="terrain",
        vmin=low,
        vmax=high,
        extent=extent,
        origin="lower",
        alpha=0.6,
    )
    if design_line_xy is not None and len(design_line_xy):
        line = np.asarray(design_line_xy)
        ax.plot(line[:, 0], line[:, 1], "k--", lw=1.0, label="design line")
        ax.legend(loc="upper left", fontsize=8)
    fig.colorbar(image, ax=ax, shrink=0.8, label="height [m]")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_title(title)
    ax.set_aspect("equal")
    return _png(fig)


def section_points(line_xy: np.ndarray, station_m: float, offsets_m: np.ndarray) -> np.ndarray:
    """(n, 2) points across the line at station_m, d > 0 on the embankment (right) side."""
    seg = np.diff(line_xy, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.r_[0.0, np.cumsum(seg_len)]
    if not 0.0 <= station_m <= cum[-1]:
        raise GeometryError(f"station_m must lie in [0, {cum[-1]:.3f}], got {station_m}")
    j = min(int(np.searchsorted(cum, station_m, side="right")) - 1, len(seg) - 1)
    t = seg[j] / seg_len[j]
    q = line_xy[j] + (station_m - cum[j]) * t
    normal = np.array([t[1], -t[0]])  # right of the direction of travel
    return q + offsets_m[:, None] * normal


def section_png(
    original: ElevationMap,
    desired: ElevationMap,
    line_xy: np.ndarray,
    *,
    station_m: float,
    half_width_m: float = 6.0,
    current: ElevationMap | None = None,
    previous: ElevationMap | None = None,
    part: np.ndarray | None = None,
) -> bytes:
    """Section across the design line at station_m: terrain, design, cut (red) and fill (blue).

    current adds the surveyed surface; previous adds an earlier design (the Fig. 17 comparison);
    part (rows, cols of Part labels) adds a band under the section in the parts' colours
    (terrain.part_colours), with a legend of the parts it crosses.
    """
    res = desired.frame.resolution_m
    d = np.arange(-half_width_m, half_width_m + 0.5 * res, 0.5 * res)
    pts = section_points(np.asarray(line_xy, dtype=np.float64), station_m, d)
    terrain = original.sample_bilinear(pts[:, 0], pts[:, 1]).astype(np.float64)
    design = desired.sample_bilinear(pts[:, 0], pts[:, 1]).astype(np.float64)
    fig = _figure(8.0, 3.6)
    ax = fig.add_subplot(1, 1, 1)
    ax.fill_between(
        d, terrain, design, where=design < terrain, color="tab:red", alpha=0.45, label="cut"
    )
    ax.fill_between(
        d, terrain, design, where=design > terrain, color="tab:blue", alpha=0.45, label="fill"
    )
    ax.plot(d, terrain, color="saddlebrown", lw=1.2, label="terrain (before)")
    if previous is not None:
        ax.plot(
            d, previous.sample_bilinear(pts[:, 0], pts[:, 1]), "k:", lw=1.2, label="previous design"
        )
    if current is not None:
        ax.plot(
            d,
            current.sample_bilinear(pts[:, 0], pts[:, 1]),
            color="gray",
            ls="--",
            lw=1.0,
            label="current survey",
        )
    ax.plot(d, design, color="tab:blue", lw=1.8, label="design")
    ax.axvline(0.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("offset d [m]  (swale side < 0 < embankment side)")
    ax.set_ylabel("height [m]")
    ax.set_title(
        f"section at station {station_m:.2f} m (vertical exaggeration {VERTICAL_EXAGGERATION:g}x)"
    )
    known = np.concatenate([terrain[np.isfinite(terrain)], design[np.isfinite(design)]])
    if known.size:
        ax.set_ylim(known.min() - 0.6, known.max() + 0.4)
    ax.set_aspect(VERTICAL_EXAGGERATION, adjustable="box")
    if part is not None:
        _part_band(ax, d, _parts_at(part, desired.frame, pts))
    ax.legend(loc="lower left", fontsize=7, ncol=3)
    return _png(fig)


def _parts_at(part: np.ndarray, frame, pts: np.ndarray) -> np.ndarray:
    """The Part label of the cell under each point; OUTSIDE off the frame."""
    row, col = frame.index_of(pts[:, 0], pts[:, 1])
    inside = row >= 0
    labels = np.full(len(pts), int(Part.OUTSIDE), dtype=np.int64)
    labels[inside] = np.asarray(part)[row[inside], col[inside]]
    return labels


def _part_band(ax, d: np.ndarray, labels: np.ndarray) -> None:
    """A strip along the foot of the section axes, one solid rectangle per run of samples of
    one part, and a second legend naming the parts in it."""
    from matplotlib.patches import Patch

    half = 0.5 * (d[1] - d[0]) if len(d) > 1 else 0.5
    cut = np.flatnonzero(np.diff(labels)) + 1
    for start, stop in zip(np.r_[0, cut], np.r_[cut, len(d)], strict=True):
        colour = part_hex(Part(int(labels[start])))
        x0, x1 = d[start] - half, d[stop - 1] + half
        ax.axvspan(x0, x1, ymin=0.0, ymax=0.05, color=colour, lw=0, antialiased=False)
    shown = [Part(v) for v in sorted(set(labels.tolist()))]
    handles = [Patch(color=part_hex(p), label=p.key.replace("_", " ")) for p in shown]
    ax.add_artist(ax.legend(handles=handles, loc="upper right", fontsize=7, title="parts"))


def write_png(data: bytes, path: str | os.PathLike) -> Path:
    from embank.design.exports import _write_atomic

    return _write_atomic(Path(path), data)


# Okabe & Ito's colour-blind-safe palette: the three statuses stay apart in every
# common colour-vision deficiency, and none is the blue of the flow
_STATUS_COLOURS = {"ok": "#009E73", "flat": "#CC79A7", "overflow": "#000000"}
_POND_COLOUR = "#E69F00"


def checks_png(desired: ElevationMap, checks, *, title: str = "design checks") -> bytes:
    """Plan of the checks (design.checks.DesignChecks): hillshade, flow accumulation (blues,
    log scale), ponds (orange) and the swale stations coloured by grade status."""
    from matplotlib.colors import ListedColormap, LogNorm
    from matplotlib.lines import Line2D

    frame = desired.frame
    # about one picture pixel per block of cells: block maxima keep the thin flow lines
    k = max(1, math.ceil(max(frame.shape) / 700))
    rows, cols = (frame.rows // k) * k, (frame.cols // k) * k
    extent = (
        frame.origin_x_m,
        frame.origin_x_m + cols * frame.resolution_m,
        frame.origin_y_m,
        frame.origin_y_m + rows * frame.resolution_m,
    )
    shade = _hillshade(desired, step=k, rows=rows, cols=cols)
    area = _block_max(checks.flow.accumulation_m2(), k, rows, cols)
    floor_m2 = max(1.0, 0.01 * float(area.max()))  # the flow lines, not the sheet flow
    area = np.ma.masked_where(~(area >= floor_m2), area)
    fig = _figure(7.0, 7.0 * frame.length_y_m / max(frame.length_x_m, 1e-9) + 0.5)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(shade, cmap="gray", extent=extent, origin="upper", vmin=0, vmax=1)
    if area.count():
        image = ax.imshow(
            area,
            cmap="Blues",
            norm=LogNorm(vmin=floor_m2, vmax=max(float(area.max()), 2 * floor_m2)),
            extent=extent,
            origin="lower",
            alpha=0.8,
            interpolation="nearest",
        )
        fig.colorbar(image, ax=ax, shrink=0.8, label="catchment draining through [m2]")
    wet = _block_max(checks.pond_labels, k, rows, cols)
    wet = np.ma.masked_where(wet == 0, np.ones(wet.shape))
    ax.imshow(
        wet,
        cmap=ListedColormap([_POND_COLOUR]),
        extent=extent,
        origin="lower",
        alpha=0.85,
        interpolation="nearest",
    )
    handles = [Line2D([], [], color=_POND_COLOUR, lw=6, label="pond")]
    profile = checks.profile
    if profile is not None:
        stations = checks.report["swale"]["stations"]
        mid_xy = 0.5 * (profile.xy_m[1:] + profile.xy_m[:-1])
        for status, colour in _STATUS_COLOURS.items():
            pick = [k for k, s in enumerate(stations) if s["status"] == status]
            if pick:
                ax.scatter(mid_xy[pick, 0], mid_xy[pick, 1], s=14, color=colour, zorder=3)
            handles.append(Line2D([], [], color=colour, marker="o", ls="", label=f"swale {status}"))
    ax.legend(handles=handles, loc="upper left", fontsize=8)
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_title(title)
    ax.set_aspect("equal")
    return _png(fig)
