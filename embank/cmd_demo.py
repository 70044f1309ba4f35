"""`embank demo` (interim): a synthetic drone survey, gridded, written as a map and a picture.

Until the whole-loop demo lands this shows the survey side: a seedable synthetic survey
(rolling ground, 2 cm noise, 5 % vegetation) is written as LAZ, gridded with the
lowest-cluster statistic exactly as `embank grid` does, and drawn as a PNG.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path


# --- child processes (also used by the client, browser and demo tests) ----------------
@dataclass(frozen=True)
class Child:
    """A process this program started: its name, the Popen handle and its log file."""

    name: str
    proc: subprocess.Popen
    log_path: Path

    def log_tail(self, lines: int = 20) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def embank_argv(*args: str) -> list[str]:
    """argv that runs an `embank` subcommand with this interpreter."""
    return [sys.executable, "-m", "embank", *args]


def spawn(name: str, argv: list[str], *, log_dir: Path, env: dict[str, str] | None = None) -> Child:
    """Start argv in its own process group, stdout and stderr to log_dir/<name>.log."""
    log_path = Path(log_dir) / f"{name}.log"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            argv,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, **(env or {})},
            start_new_session=True,  # a Ctrl-C reaches only us; we stop the children ourselves
        )
    return Child(name, proc, log_path)


def _check_alive(child: Child | None) -> None:
    if child is not None and child.proc.poll() is not None:
        raise RuntimeError(
            f"{child.name} exited with code {child.proc.returncode}:\n{child.log_tail()}"
        )


def wait_http_ready(url: str, *, timeout_s: float, child: Child | None = None) -> None:
    """Poll url until it answers 200; RuntimeError naming the child when it dies or time runs out."""
    import httpx

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        _check_alive(child)
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(url, timeout=2.0).status_code == 200:
                return
        time.sleep(0.2)
    tail = "" if child is None else f"\n{child.log_tail()}"
    raise RuntimeError(f"{url} was not ready within {timeout_s:.0f} s{tail}")


def wait_tcp_ready(port: int, *, timeout_s: float, child: Child | None = None) -> None:
    """Wait until something accepts TCP connections on 127.0.0.1:port."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        _check_alive(child)
        with (
            contextlib.suppress(OSError),
            socket.create_connection(("127.0.0.1", port), timeout=1.0),
        ):
            return
        time.sleep(0.2)
    raise RuntimeError(f"nothing listened on 127.0.0.1:{port} within {timeout_s:.0f} s")


def stop(child: Child, *, timeout_s: float = 10.0) -> int | None:
    """SIGTERM the child's process group (twice: uvicorn waits for open streams after the
    first), SIGKILL after timeout_s; its exit code."""
    proc = child.proc
    for sig, wait_s in ((signal.SIGTERM, 1.5), (signal.SIGTERM, timeout_s), (signal.SIGKILL, 5.0)):
        if proc.poll() is not None:
            break
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=wait_s)
    return proc.poll()


def stop_all(children: list[Child]) -> None:
    """Stop children in reverse start order."""
    for child in reversed(children):
        stop(child)


def start_service(
    db_url: str,
    *,
    log_dir: Path,
    port: int | None = None,
    secure: bool = False,
    extra: tuple[str, ...] = (),
) -> tuple[Child, str]:
    """`embank serve` on a free port (--insecure-dev unless secure), ready on /readyz: (child, URL)."""
    port = port or free_port()
    argv = embank_argv("serve", "--db", db_url, "--host", "127.0.0.1", "--port", str(port), *extra)
    if not secure:
        argv.append("--insecure-dev")
    child = spawn("service", argv, log_dir=log_dir)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_http_ready(url + "/readyz", timeout_s=60, child=child)
    except BaseException:
        stop(child)
        raise
    return child, url


# --- the command ---------------------------------------------------------------------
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
