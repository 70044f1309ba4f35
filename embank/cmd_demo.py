"""`embank demo` (interim): a synthetic drone survey, gridded, written as a map and a picture.

Until the whole-loop demo lands this shows the survey side: a seedable synthetic survey
(rolling ground, 2 cm noise, 5 % vegetation) is written as LAZ, gridded with the
lowest-cluster statistic exactly as `embank grid` does, and drawn as a PNG.
"""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    demo = subparsers.add_parser(
        "demo",
        help="grid a synthetic drone survey and draw it (interim demo)",
        description=__doc__.splitlines()[0],
    )
    demo.add_argument("--out", default="demo-out", help="output folder (default demo-out)")
    demo.add_argument("--points", type=int, default=3_000_000, help="survey points (3 M)")
    demo.add_argument("--resolution", type=float, default=0.1, help="cell size in m (0.1)")
    demo.add_argument("--seed", type=int, default=0, help="seed of the synthetic survey")
    demo.set_defaults(func=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from embank.cli import UsageError
    from terrain.gridding import grid_points
    from terrain.holes import fill_holes
    from terrain.io import write_map
    from terrain.io.las import write_las
    from terrain.synthetic import synthetic_survey

    if args.points < 1000 or not args.resolution > 0:
        raise UsageError("--points must be >= 1000 and --resolution > 0")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    survey = synthetic_survey(n_points=args.points, seed=args.seed)
    laz = write_las(out / "survey.laz", survey.points_xyz)
    elevation = grid_points(survey.points_xyz, resolution_m=args.resolution)
    elevation, filled = fill_holes(elevation, max_hole_m=0.5)
    tif = write_map(elevation, out / "survey.tif")
    png = write_survey_png(elevation, out / "survey.png")
    xc, yc = elevation.frame.cell_centers()
    error_m = np.nanmean(np.abs(elevation.z_m - survey.ground_m(xc, yc)))
    print(f"survey points:   {laz}  ({args.points:,} points, 5 % vegetation)")
    print(
        f"elevation map:   {tif}  ({elevation.frame.rows} x {elevation.frame.cols} cells, {filled} filled)"
    )
    print(f"picture:         {png}")
    print(
        f"ground error:    {float(error_m[~(error_m != error_m)].mean()) * 1000:.1f} mm mean |dz|"
    )
    return 0


def write_survey_png(elevation, path):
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
    title = "synthetic drone survey, lowest-cluster ground"
    ax.set_title(f"{title}\n{frame.rows} x {frame.cols} cells at {frame.resolution_m} m")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    fig.savefig(path)
    return path


def _cmap():
    from matplotlib import colormaps

    return colormaps["terrain"]
