"""PNG figures of an experiment in the paper's style: the error map (Figs. 16 and 20:
missing soil yellow, excess dark blue, near zero light blue), an error histogram, and
snapshots of the ground over time (Fig. 15). matplotlib is imported lazily (Agg)."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from embank.fabrication.report import evaluation_parts, final_errors_m, measured_mask

ERROR_LIMIT_M = 0.15
# Paper colours: negative (missing soil) yellow, zero light blue, positive (excess) dark blue.
ERROR_COLOURS = (
    (0.0, "#f2c200"),
    (0.35, "#fbe98a"),
    (0.5, "#bfe3f5"),
    (0.65, "#6fa8dc"),
    (1.0, "#0b2a6f"),
)


def pyplot():
    """matplotlib.pyplot on the Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def error_colormap():
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("paper_error", list(ERROR_COLOURS))


def _extent(frame):
    return (frame.origin_x_m, frame.max_x_m, frame.origin_y_m, frame.max_y_m)


def _bounds(mask, frame, margin_m=2.0):
    x_m, y_m = frame.cell_centers()
    return (
        x_m[mask].min() - margin_m,
        x_m[mask].max() + margin_m,
        y_m[mask].min() - margin_m,
        y_m[mask].max() + margin_m,
    )


def _png_bytes(fig) -> bytes:
    plt = pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def save_png(fig, path) -> Path:
    """Write the figure as a PNG at path (atomically) and close it."""
    data = _png_bytes(fig)
    path = Path(path)
    tmp = path.with_suffix(".png.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
    return path


def _error_plan_figure(error_m, frame, *, mask, design_line_xy, title, path_xy_m=None):
    """The error on the mask's cells in the paper's colours (Figs. 16 and 20), zoomed to it.

    error_m : ndarray of shape (rows, cols), signed error along the surface normal [m].
    """
    plt = pyplot()
    err = np.where(mask, error_m, np.nan)
    fig, ax = plt.subplots(figsize=(7, 6))
    im = ax.imshow(
        err,
        origin="lower",
        extent=_extent(frame),
        cmap=error_colormap(),
        vmin=-ERROR_LIMIT_M,
        vmax=ERROR_LIMIT_M,
        interpolation="nearest",
    )
    ax.plot(*np.asarray(design_line_xy).T, ":", color="0.3", lw=1, label="design line")
    if path_xy_m is not None:
        ax.plot(*np.asarray(path_xy_m).T, "--", color="k", lw=1, label="driving path")
    if mask.any():
        x0, x1, y0, y1 = _bounds(mask, frame)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8)
    bar = fig.colorbar(im, ax=ax)
    bar.set_label("error along the surface normal [m] (yellow: missing, dark blue: excess)")
    return fig


def error_plan_png_bytes(error_m, frame, *, mask, design_line_xy, title) -> bytes:
    """PNG bytes of an error map in the paper's colours over the mask's cells."""
    mask = np.asarray(mask, dtype=bool)
    return _png_bytes(
        _error_plan_figure(error_m, frame, mask=mask, design_line_xy=design_line_xy, title=title)
    )


def error_map_png(result, path) -> Path:
    mission = result.mission
    worked = measured_mask(result)
    err = final_errors_m(result)
    mean = float(np.nanmean(np.abs(err[worked])))
    fig = _error_plan_figure(
        err,
        mission.site.frame,
        mask=worked,
        design_line_xy=mission.design_line_xy,
        path_xy_m=mission.path.xy_m,
        title=(
            f"{result.name} ({result.policy}, seed {result.seed}): "
            f"mean error {mean:.3f} m (true ground, reachable parts)"
        ),
    )
    return save_png(fig, path)


def histogram_png(result, path) -> Path:
    plt = pyplot()
    worked = measured_mask(result)
    err = final_errors_m(result)[worked]
    fig, ax = plt.subplots(figsize=(6, 4))
    bins = np.linspace(-0.3, 0.3, 61)
    ax.hist(np.clip(err, bins[0], bins[-1]), bins=bins, color="#6fa8dc", edgecolor="#0b2a6f")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("error along the surface normal [m] (< 0 missing soil, > 0 excess)")
    ax.set_ylabel("cells")
    ax.set_title(f"mean |e| {np.abs(err).mean():.3f} m, p95 {np.percentile(np.abs(err), 95):.3f} m")
    return save_png(fig, path)


def snapshots_png(result, path, *, count: int = 6) -> Path:
    """Six heights-above-original snapshots over the run, like the time-lapse of Fig. 15."""
    plt = pyplot()
    mission = result.mission
    frame = mission.site.frame
    snaps = result.snapshots
    picks = sorted({int(round(i)) for i in np.linspace(0, len(snaps) - 1, min(count, len(snaps)))})
    base = result.original.z_m.astype(np.float64)
    footprint = evaluation_parts(result) > 0
    x0, x1, y0, y1 = _bounds(footprint, frame, margin_m=3.0)
    fig, axes = plt.subplots(2, 3, figsize=(12, 7))
    for ax in axes.ravel():
        ax.axis("off")
    im = None
    for ax, k in zip(axes.ravel(), picks, strict=False):
        cycle, z = snaps[k]
        im = ax.imshow(
            z - base,
            origin="lower",
            extent=_extent(frame),
            cmap="terrain",
            vmin=-0.6,
            vmax=1.0,
            interpolation="nearest",
        )
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_title(f"cycle {cycle}")
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label="height above the survey [m]")
    fig.suptitle(f"{result.name}: the ground over the fabrication ({result.policy})")
    return save_png(fig, path)


def write_pictures(result, out_dir) -> list[Path]:
    out_dir = Path(out_dir)
    return [
        error_map_png(result, out_dir / "error_map.png"),
        histogram_png(result, out_dir / "error_histogram.png"),
        snapshots_png(result, out_dir / "snapshots.png"),
    ]
