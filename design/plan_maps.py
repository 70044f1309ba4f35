"""Plan maps on matplotlib axes with what a map sent to a client needs: site coordinates
on the axes, a colour legend, a scale bar and a north arrow (north is +y, up: the grid
convention of terrain/frame.py).

draw_plan draws one layer of values on the site's frame; the progress report
(service.http.report_out) puts four of them on a page or into a PNG each.
"""

from __future__ import annotations

import math

import numpy as np

from embank.design.errors import DesignError
from embank.terrain.frame import MapFrame

NICE_STEPS = (1.0, 2.0, 5.0)


def scale_bar_m(span_m: float) -> float:
    """A round length (1, 2 or 5 times a power of ten) of at most a fifth of span_m [m]."""
    if not (span_m > 0 and math.isfinite(span_m)):
        raise DesignError(f"span_m must be a finite length > 0, got {span_m}")
    target = span_m / 5.0
    power = 10.0 ** math.floor(math.log10(target))
    return max(step * power for step in NICE_STEPS if step * power <= target * (1 + 1e-12))


def draw_plan(
    ax,
    frame: MapFrame,
    values: np.ndarray,
    *,
    title: str,
    label: str,
    cmap: str,
    limits: tuple[float, float],
) -> None:
    """values (rows, cols, row 0 south, NaN unknown) on frame's extent, with a colour bar
    named label, a scale bar (lower left) and a north arrow (upper right)."""
    extent = (frame.origin_x_m, frame.max_x_m, frame.origin_y_m, frame.max_y_m)
    shown = np.ma.masked_invalid(np.asarray(values, dtype=np.float64))
    image = ax.imshow(
        shown, cmap=cmap, vmin=limits[0], vmax=limits[1], extent=extent, origin="lower"
    )
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    bar = make_axes_locatable(ax).append_axes("right", size="3%", pad=0.08)  # as tall as the map
    ax.figure.colorbar(image, cax=bar, label=label)
    bar.tick_params(labelsize=7)
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_title(title, fontsize=10)
    ax.set_aspect("equal")
    ax.ticklabel_format(useOffset=False, style="plain")  # whole CRS coordinates
    ax.tick_params(labelsize=7)
    ax.tick_params(axis="x", labelrotation=30)
    _scale_bar(ax, frame)
    _north_arrow(ax)


def _scale_bar(ax, frame: MapFrame) -> None:
    length = scale_bar_m(frame.length_x_m)
    x0 = frame.origin_x_m + 0.05 * frame.length_x_m
    y0 = frame.origin_y_m + 0.06 * frame.length_y_m
    ax.plot([x0, x0 + length], [y0, y0], color="black", lw=3, solid_capstyle="butt")
    ax.plot([x0, x0 + length], [y0, y0], color="white", lw=1, solid_capstyle="butt")
    ax.text(
        x0 + 0.5 * length,
        y0 + 0.03 * frame.length_y_m,
        f"{length:g} m",
        ha="center",
        va="bottom",
        fontsize=7,
    )


def _north_arrow(ax) -> None:
    ax.annotate(
        "N",
        xy=(0.93, 0.95),
        xytext=(0.93, 0.78),
        xycoords="axes fraction",
        ha="center",
        va="center",
        fontsize=9,
        fontweight="bold",
        arrowprops={"arrowstyle": "-|>", "color": "black", "lw": 1.5},
    )


def symmetric_limits(values: np.ndarray) -> tuple[float, float]:
    """(-m, m) with m the largest |value| known (1 when none is, or all are 0)."""
    known = np.abs(np.asarray(values, dtype=np.float64))
    known = known[np.isfinite(known)]
    top = float(known.max()) if known.size and known.max() > 0 else 1.0
    return -top, top


def value_limits(*layers: np.ndarray) -> tuple[float, float]:
    """(lowest, highest) known value of all layers (a 1 m range when they are flat or unknown)."""
    known = np.concatenate([np.asarray(a, dtype=np.float64).ravel() for a in layers])
    known = known[np.isfinite(known)]
    if not known.size:
        return 0.0, 1.0
    low, high = float(known.min()), float(known.max())
    return (low, high) if high > low else (low - 0.5, low + 0.5)
