"""`embank grid` (a point cloud becomes an elevation map) and `embank info` (what a file holds)."""

from __future__ import annotations

import argparse
import contextlib
import math
import sys


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    grid = subparsers.add_parser(
        "grid",
        help="grid a point cloud (LAS/LAZ/PLY/XYZ/CSV/NPY) into an elevation map",
        description="Grid a survey point cloud into a 2.5D elevation map (grid_map_pcl style).",
    )
    grid.add_argument(
        "input",
        nargs="+",
        help="point cloud: .las .laz .ply .xyz .csv .txt .npy; several files are the tiles of "
        "one survey (one CRS), gridded as one cloud in the order given",
    )
    grid.add_argument("-o", "--output", required=True, help="elevation map: .tif .npz .asc")
    grid.add_argument("--resolution", type=float, required=True, help="cell size in metres")
    grid.add_argument(
        "--stat",
        default="lowest-cluster",
        choices=("lowest-cluster", "mean", "min", "max", "median"),
        help="per-cell statistic (default lowest-cluster: ground under vegetation)",
    )
    grid.add_argument("--min-points", type=int, default=4, help="points a cell needs (default 4)")
    grid.add_argument(
        "--cluster-tolerance-m", type=float, default=0.05, help="height gap between clusters (0.05)"
    )
    grid.add_argument("--fill-holes", action="store_true", help="fill small NaN holes (Laplace)")
    grid.add_argument("--max-hole-m", type=float, default=1.0, help="largest hole filled (1.0 m)")
    grid.add_argument("--crs", help="CRS of the map (default: the cloud's); reprojects the points")
    grid.add_argument(
        "--max-cells", type=int, default=50_000_000, help="refuse larger grids (default 50 M)"
    )
    grid.add_argument(
        "--dask",
        nargs="?",
        const="local",
        metavar="SCHEDULER",
        help="grid on a dask.distributed cluster into a Cloud-Optimized GeoTIFF (.tif), tile by "
        "tile and chunk by chunk: the scheduler's address, or a LocalCluster when none is given "
        "(the same bits as in one process; needs the extra embank[dask])",
    )
    grid.add_argument(
        "--dask-workers", type=int, help="worker processes of the LocalCluster (default: cores)"
    )
    grid.add_argument(
        "--chunk-cells", type=int, default=512, help="map chunk side, a power of two (--dask; 512)"
    )
    grid.add_argument("--chunk-points", type=int, default=2_000_000, help=argparse.SUPPRESS)
    grid.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    grid.set_defaults(func=run_grid)

    info = subparsers.add_parser(
        "info",
        help="print an elevation map's frame, CRS, valid share and height range",
        description="Describe an elevation map (.tif .npz .asc) or a point cloud.",
    )
    info.add_argument("path", help="elevation map or point cloud")
    info.set_defaults(func=run_info)


def run_grid(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from embank.cli import UsageError
    from embank.terrain.io import raster_format, write_map

    started = time.perf_counter()
    _check_grid_args(args)
    if raster_format(args.output) == "npy":
        raise UsageError("the output must be .tif, .npz or .asc (an .npy map would lose its frame)")
    if not Path(args.output).resolve().parent.is_dir():
        raise UsageError(f"the output folder of {args.output} does not exist")
    if args.dask is not None:
        return _run_grid_on_dask(args, started)
    with _usage_errors(_inputs_name(args)):
        elevation, summary = _grid_in_process(args)
    filled = 0
    if args.fill_holes:
        from embank.terrain.holes import fill_holes

        elevation, filled = fill_holes(elevation, max_hole_m=args.max_hole_m)
    with _usage_errors(args.output):
        write_map(elevation, args.output)
    _print_summary(args, summary, elevation.frame, filled, time.perf_counter() - started)
    return 0


def _inputs_name(args: argparse.Namespace) -> str:
    return args.input[0] if len(args.input) == 1 else f"the {len(args.input)} tiles"


def _grid_in_process(args: argparse.Namespace):
    from embank.terrain.io.tiles import grid_tiles, open_tiles

    survey = open_tiles(args.input)
    frame = survey.frame(resolution_m=args.resolution, crs=args.crs, max_cells=args.max_cells)
    with _progress_bar(args, survey.point_count) as bar:
        return grid_tiles(
            survey, frame, _grid_options(args), chunk_points=args.chunk_points, progress=bar.update
        )


def _run_grid_on_dask(args: argparse.Namespace, started: float) -> int:
    import time

    from embank.cli import UsageError
    from embank.terrain.io import raster_format
    from embank.terrain.io.gridding_dask import dask_client, grid_tiles_on_dask
    from embank.terrain.io.tiles import open_tiles

    if raster_format(args.output) != "tif":
        raise UsageError(f"with --dask the output is a COG (.tif), got {args.output}")
    if args.fill_holes:
        raise UsageError("--fill-holes needs the whole map; grid with --dask, then fill the COG")
    if args.dask_workers is not None and (args.dask_workers < 1 or args.dask != "local"):
        raise UsageError("--dask-workers (>= 1) sizes the LocalCluster of --dask alone")
    with _usage_errors(_inputs_name(args)):
        points = open_tiles(args.input).point_count
        scheduler = None if args.dask == "local" else args.dask
        with (
            dask_client(scheduler, n_workers=args.dask_workers) as client,
            _progress_bar(args, points) as bar,
        ):
            frame, summary = grid_tiles_on_dask(
                client,
                args.input,
                args.output,
                resolution_m=args.resolution,
                options=_grid_options(args),
                crs=args.crs,
                max_cells=args.max_cells,
                chunk_cells=args.chunk_cells,
                chunk_points=args.chunk_points,
                progress=bar.update,
            )
    _print_summary(args, summary, frame, 0, time.perf_counter() - started)
    return 0


def _check_grid_args(args: argparse.Namespace) -> None:
    from embank.cli import UsageError
    from embank.terrain.io import TerrainIOError, raster_format

    if not (math.isfinite(args.resolution) and args.resolution > 0):
        raise UsageError(f"--resolution must be a number of metres > 0, got {args.resolution}")
    if args.min_points < 1:
        raise UsageError(f"--min-points must be >= 1, got {args.min_points}")
    if not (math.isfinite(args.cluster_tolerance_m) and args.cluster_tolerance_m > 0):
        raise UsageError(f"--cluster-tolerance-m must be > 0, got {args.cluster_tolerance_m}")
    if not (math.isfinite(args.max_hole_m) and args.max_hole_m >= 0):
        raise UsageError(f"--max-hole-m must be >= 0, got {args.max_hole_m}")
    if args.max_cells < 1 or args.chunk_points < 1:
        raise UsageError("--max-cells and --chunk-points must be >= 1")
    try:
        raster_format(args.output)
    except TerrainIOError as exc:
        raise UsageError(f"the output must be .tif, .npz or .asc, got {args.output}") from exc
    if args.crs is not None:
        from pyproj import CRS
        from pyproj.exceptions import CRSError

        try:
            CRS.from_user_input(args.crs)
        except CRSError as exc:
            raise UsageError(f"--crs {args.crs!r} is not a coordinate reference system") from exc


@contextlib.contextmanager
def _usage_errors(name: str):
    """Turn the domain's ValueErrors (bad file, bad points, too many cells) into UsageError."""
    from embank.cli import UsageError

    try:
        yield
    except ValueError as exc:
        message = str(exc)
        raise UsageError(message if name in message else f"{name}: {message}") from exc


def _grid_options(args: argparse.Namespace):
    from embank.terrain.gridding_tiles import GridOptions

    return GridOptions(args.stat, args.min_points, args.cluster_tolerance_m)


def _progress_bar(args: argparse.Namespace, total: int | None):
    from tqdm import tqdm

    return tqdm(
        total=total,
        unit="pt",
        unit_scale=True,
        desc="gridding",
        disable=args.quiet or not sys.stderr.isatty(),
        file=sys.stderr,
    )


def _print_summary(args, summary, frame, filled: int, seconds: float) -> None:
    print(f"wrote {args.output}: {frame.rows} x {frame.cols} cells at {frame.resolution_m} m")
    print(
        f"points read:      {summary.points_read:,} ({summary.points_outside:,} outside the frame)"
    )
    print(
        f"cells with data:  {summary.cells_with_data:,} of {frame.cell_count:,} "
        f"({summary.cells_below_min_points:,} below {args.min_points} points, stat {summary.stat})"
    )
    print(f"holes filled:     {filled:,} cells" if args.fill_holes else "holes filled:     off")
    print(f"crs:              {summary.crs_note}")
    print(f"seconds:          {seconds:.2f}")


def run_info(args: argparse.Namespace) -> int:
    from embank.terrain.io import POINT_FORMATS, open_points, read_map

    suffix = args.path.lower().rsplit(".", 1)[-1]
    with _usage_errors(args.path):
        if suffix in POINT_FORMATS:
            source = open_points(args.path)
            print(f"points: {source.point_count:,}")
            print(f"crs:    {source.crs or 'none'}")
            if source.bounds is not None:
                print(
                    "bounds: x [{:.3f}, {:.3f}] m, y [{:.3f}, {:.3f}] m".format(
                        *_xy_order(source.bounds)
                    )
                )
            return 0
        elevation = read_map(args.path)
    for line in describe_map(elevation):
        print(line)
    return 0


def _xy_order(bounds):
    return bounds[0], bounds[2], bounds[1], bounds[3]


def describe_map(elevation) -> list[str]:
    """The lines `embank info` prints for a map."""
    frame = elevation.frame
    heights = elevation.height_range_m()
    valid = int(elevation.valid_mask.sum())
    return [
        f"frame:  {frame.rows} rows x {frame.cols} cols at {frame.resolution_m} m"
        f" ({frame.length_x_m:g} m x {frame.length_y_m:g} m)",
        f"origin: ({frame.origin_x_m}, {frame.origin_y_m}) m, lower-left corner of cell (0, 0)",
        f"crs:    {frame.crs or 'none (site-local coordinates)'}",
        f"valid:  {valid / frame.cell_count:.1%} ({valid:,} of {frame.cell_count:,} cells)",
        "height: no known cell"
        if heights is None
        else f"height: {heights[0]:.3f} m to {heights[1]:.3f} m",
    ]
