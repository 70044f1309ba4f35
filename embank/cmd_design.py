"""`embank design SPEC.json --terrain MAP -o OUTDIR`: design, balance, and write maps, volumes, pictures."""

from __future__ import annotations

import argparse

EXPORT_FORMATS = ("obj", "stl", "ply", "glb", "3dm", "landxml", "compas")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "design",
        help="balanced parametric embankment (or CAD plans) on a survey map",
        description="Design on the terrain map, balance cut and fill, write desired.tif, cutfill.tif, "
        "volumes.json, plan.png and section.png to OUTDIR.",
    )
    parser.add_argument("spec", help="design spec JSON (schemas/design_spec.schema.json)")
    parser.add_argument("--terrain", required=True, help="original survey map (.tif, .asc, .npz)")
    parser.add_argument("--current", help="current survey map mid-build: re-balance against it")
    parser.add_argument("-o", "--output", required=True, help="output directory")
    parser.add_argument(
        "--station",
        type=float,
        help="station [m] of the section picture (default: mid line; with --current where the design changed most)",
    )
    parser.add_argument(
        "--export",
        default="",
        help=f"comma-separated extra exports of the desired surface: {', '.join(EXPORT_FORMATS)}",
    )
    parser.add_argument(
        "--checks",
        action="store_true",
        help="also write checks.json and checks.png: swale drainage and capacity, ponds, face stability",
    )
    parser.set_defaults(func=run_design)


def run_design(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from embank.cli import UsageError

    exports = [f.strip().lower() for f in args.export.split(",") if f.strip()]
    unknown = sorted(set(exports) - set(EXPORT_FORMATS))
    if unknown:
        raise UsageError(f"--export {unknown[0]!r} is not one of {', '.join(EXPORT_FORMATS)}")
    spec_path = Path(args.spec)
    try:
        spec_doc = json.loads(spec_path.read_text())
    except OSError as exc:
        raise UsageError(f"cannot read the spec {spec_path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"the spec {spec_path} is not valid JSON: {exc}") from None
    original = _read(args.terrain, "--terrain")
    current = _read(args.current, "--current") if args.current else original
    result = _revise(spec_doc, original, current, spec_path.parent)
    first = None
    if current is not original:  # the first design, for the Fig. 17 comparison
        first = _revise(spec_doc, original, original, spec_path.parent)
    previous = None if first is None else first.desired
    files = _render(result, original, current, args.station, exports, previous=previous)
    messages = (
        _checks(spec_doc, result, current, original, files, spec_path.parent, first=first)
        if args.checks
        else []
    )
    _write_all(Path(args.output), files)
    v = result.volumes
    state = "balanced" if result.balanced else "NOT balanced"
    print(
        f"{state}: cut {v.cut_m3:.2f} m3, fill {v.fill_m3:.2f} m3 (swell {v.swell_factor:g}), "
        f"imbalance {result.imbalance_m3:+.3f} m3, {result.free_parameter} = {result.free_value:.4f}"
    )
    if not result.balanced:
        print(result.message)
    for line in messages:
        print(f"check: {line}")
    print(f"wrote {', '.join(sorted(files))} to {args.output}")
    return 0


def _read(path: str, option: str):
    from embank.cli import UsageError
    from embank.terrain.io import read_map

    try:
        return read_map(path)
    except ValueError as exc:
        raise UsageError(f"{option} {path}: {exc}") from None


def _revise(spec_doc, original, current, base_dir):
    from embank.cli import UsageError
    from embank.design.errors import DesignError
    from embank.design.revision import compute_revision
    from embank.terrain.frame import FrameError

    try:
        return compute_revision(spec_doc, original, current, base_dir=base_dir)
    except (DesignError, FrameError) as exc:
        raise UsageError(f"invalid design: {exc}") from None


def _render(result, original, current, station_m, exports, *, previous=None) -> dict[str, bytes]:
    """All output files as bytes, computed before anything is written.

    With a previous design, the default section station is where the design changed most
    (the section of paper Fig. 17); otherwise the middle of the line.
    """
    import json

    from embank.cli import UsageError
    from embank.design import exports as ex
    from embank.design.line import line_length_m
    from embank.design.pictures import plan_png, section_png

    desired = result.desired
    dz = ex.cut_fill_map(original, desired)
    length = line_length_m(result.design_line_xy)
    station = station_m
    if station is None:
        station = 0.5 * length if previous is None else _largest_change_m(result, previous)
    if not 0 <= station <= length:
        raise UsageError(f"--station must lie in [0, {length:.2f}] m, got {station}")
    files = {
        "desired.tif": ex.geotiff_bytes(desired),
        "cutfill.tif": ex.geotiff_bytes(dz),
        "volumes.json": (json.dumps(result.volumes.as_dict(), indent=2) + "\n").encode(),
        "plan.png": plan_png(original, desired, design_line_xy=result.design_line_xy),
        "section.png": section_png(
            original,
            desired,
            result.design_line_xy,
            station_m=station,
            current=None if current is original else current,
            previous=previous,
        ),
    }
    for fmt in exports:
        files["desired" + ex.EXPORT_FILES[fmt][0]] = ex.export_bytes(
            desired, fmt, part=result.part, design_line_xy=result.design_line_xy
        )
    return files


def _checks(spec_doc, result, current, original, files, base_dir, *, first=None) -> list[str]:
    """Add checks.json and checks.png to files; the headline (against the first design on
    the original terrain, when there is one) and the checks' one-line findings."""
    import json

    from embank.design.checks import design_checks, headline, headline_sentence
    from embank.design.pictures import checks_png
    from embank.design.spec import parse_spec

    spec = parse_spec(spec_doc, base_dir=base_dir)
    checks = design_checks(spec, result, current=None if current is original else current)
    files["checks.json"] = (json.dumps(checks.report, indent=2) + "\n").encode()
    files["checks.png"] = checks_png(result.desired, checks)
    before = None if first is None else design_checks(spec, first).report["counts"]["drains"]
    return [headline_sentence(headline(checks.report, before)), *checks.report["messages"]]


def _largest_change_m(result, previous) -> float:
    """Station of the cell where the design moved most from the previous one."""
    import numpy as np
    from shapely.geometry import LineString, Point

    change = np.nan_to_num(np.abs(result.desired.z_m - previous.z_m))
    row, col = np.unravel_index(int(np.argmax(change)), change.shape)
    x, y = result.desired.frame.position_of(row, col)
    return float(LineString(result.design_line_xy).project(Point(float(x), float(y))))


def _write_all(outdir, files: dict[str, bytes]) -> None:
    from embank.design.exports import _write_atomic

    outdir.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        _write_atomic(outdir / name, data)
