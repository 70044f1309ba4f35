"""Benchmark of a section slider on the site page in headless Chromium, on the demo-sized site.

    .venv/bin/python bench/slider_page.py [--moves 15] [--resolution 0.1]

Starts `embank serve` (SQLite, in a temporary folder), makes the S-curve site of `make demo`
(36 m x 30 m at 0.1 m: 360 x 300 cells, one survey, the design at revision 1), opens the page
at 1400 x 1000 CSS px and moves the back face's slope slider ``--moves`` times, each after
the answer to the one before is drawn. The page times every move (app.js ``state.tune.timings``):
the answer (request sent to answer parsed) and the drawing (answer parsed to every map,
legend and the section drawn; the browser's paint after that is not in it), the drawing
split into its steps (decoding the answer, scales, hillshade, pictures, legends, the four
map views, the section) as the page records them.

Prints the medians, the CPU time per move of the service, of the page's renderer process
and of all the browser's processes (from /proc: steadier than wall times on a shared
machine; the wait for each move's answer polls the page from here, which costs the browser a
little CPU too) and the load average.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import uuid
from pathlib import Path

sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from embank.clients.design_client import DesignClient  # noqa: E402
from embank.design.synthetic import s_curve_spec_doc, sloping_site  # noqa: E402
from embank.processes import start_service, stop  # noqa: E402

SLIDER = '#tune-sliders input[data-path="back_face.slope_deg"]'
MOVE_JS = """
const input = document.querySelector(arguments[0]);
input.value = arguments[1];
input.dispatchEvent(new Event('input', {bubbles: true}));
"""
IDLE_JS = (
    "return !state.tune.timer && !state.tune.inFlight && !state.tune.pending"
    " && state.tune.shownSeq === state.tune.seq;"
)


def cpu_s(pid: int) -> float:
    """CPU time (user + system) a process used so far [s], from /proc/<pid>/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def descendants(pid: int) -> dict[int, str]:
    """pid -> command line of every process below pid (the browser's processes)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rpartition(")")[2].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = {}, list(children.get(pid, []))
    while todo:
        p = todo.pop()
        try:
            out[p] = (Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ")).decode()
        except OSError:
            continue
        todo.extend(children.get(p, []))
    return out


def cpu_by_role(driver_pid: int, service_pid: int) -> dict[str, float]:
    """CPU seconds so far of the service, the page's renderer and every browser process."""
    procs = descendants(driver_pid)
    total = renderer = 0.0
    for pid, cmd in procs.items():
        try:
            used = cpu_s(pid)
        except OSError:
            continue
        total += used
        renderer += used if "--type=renderer" in cmd else 0.0
    return {"service": cpu_s(service_pid), "renderer": renderer, "browser": total}


def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = "/usr/bin/chromium"
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        options.add_argument(arg)
    options.add_argument("--window-size=1400,1000")
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=options)


def wait_js(driver, script: str, timeout_s: float = 120.0):
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, timeout_s).until(lambda d: d.execute_script(script))


def make_site(url: str, resolution_m: float) -> str:
    with DesignClient(url) as client:
        ground = sloping_site(resolution_m=resolution_m)
        name = f"bench-{uuid.uuid4().hex[:6]}"
        client.create_site(name, ground.frame)
        client.upload_survey(name, ground, source="drone")
        client.create_design(name, s_curve_spec_doc(), name="s-curve")
    return name


def slider_values(moves: int) -> list[float]:
    """Slopes between 20 and 30 deg, each one different from the one before."""
    return [round(20.0 + (7.3 * k) % 10.0, 1) for k in range(1, moves + 1)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=15)
    parser.add_argument("--resolution", type=float, default=0.1, help="cell size [m]")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        child, url = start_service(f"sqlite:///{Path(tmp) / 'embank.db'}", log_dir=Path(tmp))
        driver = None
        try:
            name = make_site(url, args.resolution)
            driver = browser()
            driver.get(f"{url}/?site={name}")
            wait_js(driver, "return document.body.dataset.ready === 'yes';")
            wait_js(
                driver,
                f"return state.revisions.length > 0 && !!document.querySelector('{SLIDER}');",
            )
            driver.execute_script(MOVE_JS, SLIDER, 24.0)  # warm the service's caches
            wait_js(driver, IDLE_JS)
            before = cpu_by_role(driver.service.process.pid, child.proc.pid)
            for value in slider_values(args.moves):
                driver.execute_script(MOVE_JS, SLIDER, value)
                wait_js(driver, IDLE_JS)
            after = cpu_by_role(driver.service.process.pid, child.proc.pid)
            timings = driver.execute_script("return state.tune.timings;")[-args.moves :]
        finally:
            if driver is not None:
                driver.quit()
            stop(child)
    keys = ("ms", "waitMs", "answerMs", "drawMs")
    med = {k: statistics.median(t[k] for t in timings) for k in keys}
    print(
        f"slider move -> preview drawn, {args.resolution} m site, {len(timings)} moves: median "
        f"{med['ms']:.0f} ms per move (sent after {med['waitMs']:.0f} ms, answer "
        f"{med['answerMs']:.0f} ms, drawing "
        f"{med['drawMs']:.0f} ms), max {max(t['ms'] for t in timings):.0f} ms; target 200 ms"
    )
    steps = timings[0].get("steps", {})
    print(
        "the drawing by step, median [ms]: "
        + ", ".join(f"{k} {statistics.median(t['steps'][k] for t in timings):.1f}" for k in steps)
    )
    per_move = {k: 1000 * (after[k] - before[k]) / args.moves for k in after}
    print(
        "CPU per move [ms]: "
        + ", ".join(f"{k} {v:.0f}" for k, v in per_move.items())
        + " (the renderer runs the page's drawing, the browser all its processes)"
    )
    load = os.getloadavg()
    print(f"load average {load[0]:.1f} {load[1]:.1f} (wall times on a shared machine)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
