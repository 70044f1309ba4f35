"""The decode worker process: ``python -m embank.service.ingest.decode_worker FD MEMORY_BYTES``.

It reads jobs from the socket FD (service.ingest.decodes.ProcessDecoder holds the other end), runs
``maps_in.decode_survey`` on each and answers with the map or the refusal:

    parent -> child   (fmt, site frame, ReadLimits, timeout_s) then the body as raw bytes
    child -> parent   ("ready",) once, at start
                      ("ok", frame, input_format, reprojected_from, shape) then z (float32 bytes)
                      ("refused", ServiceError class name, detail)
                      ("crash", traceback text)   a bug: the parent answers 500

Its address space is capped at MEMORY_BYTES (RLIMIT_AS), so a decode that needs more gets a
MemoryError (a 413), not the machine's memory. Ctrl-C is the parent's to handle (SIGINT is
ignored here); SIGTERM and SIGKILL end it. A watchdog thread ends the process when its
parent is gone or a job runs past its time limit plus a margin.
"""

from __future__ import annotations

import resource
import signal
import sys
import time
import traceback
from multiprocessing.connection import Connection

from embank.service.compute.orphan_watch import watch_parent

WATCHDOG_PERIOD_S = 1.0
ORPHAN_MARGIN_S = 5.0  # past its time limit a job is the parent's to kill; this much later, ours


def main(argv: list[str]) -> int:
    conn = Connection(int(argv[1]))
    _limit_address_space(int(argv[2]))
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    job_end = [float("inf")]  # monotonic time past which the running job is abandoned
    # reparented (no one reads the answer) or past its job's limit plus a margin (the
    # parent should have killed it by then): exit
    watch_parent(WATCHDOG_PERIOD_S, exit_code=3, expired=lambda: time.monotonic() > job_end[0])
    _import_readers()
    conn.send(("ready",))
    while True:
        try:
            fmt, frame, limits, timeout_s = conn.recv()
            body = conn.recv_bytes()
        except EOFError:
            return 0
        job_end[0] = time.monotonic() + timeout_s + ORPHAN_MARGIN_S
        try:
            _answer(conn, body, fmt, frame, limits, timeout_s)
        except (BrokenPipeError, ConnectionResetError):
            return 0
        finally:
            job_end[0] = float("inf")
            del body
            _release_memory()


READER_MODULES = (
    "embank.service.ingest.maps_in",
    "laspy",
    "lazrs",
    "rasterio",
    "pyproj",
    "rhino3dm",  # Rhino surveys from Hops (service.ingest.rhino_points)
)


def _import_readers() -> None:
    """Import the format libraries before "ready": their import (about a second on a loaded
    machine) is then not part of the first decode's time limit."""
    import contextlib
    import importlib

    for name in READER_MODULES:
        with contextlib.suppress(ImportError):  # not installed: its uploads are refused later
            importlib.import_module(name)


def _answer(conn: Connection, body: bytes, fmt: str, frame, limits, timeout_s: float) -> None:
    import numpy as np

    from embank.service.errors import ServiceError
    from embank.service.http.limits import Deadline
    from embank.service.ingest.maps_in import decode_survey

    try:
        decoded = decode_survey(body, fmt, frame, limits=limits, deadline=Deadline(timeout_s))
    except ServiceError as exc:
        conn.send(("refused", type(exc).__name__, exc.detail))
        return
    except MemoryError:
        conn.send(("refused", "PayloadTooLarge", _memory_detail(fmt)))
        return
    except Exception:
        conn.send(("crash", traceback.format_exc()))
        return
    z = np.ascontiguousarray(decoded.elevation.z_m, dtype=np.float32)
    head = (decoded.elevation.frame, decoded.input_format, decoded.reprojected_from, z.shape)
    conn.send(("ok", *head))
    conn.send_bytes(z.data.cast("B"))


def _memory_detail(fmt: str) -> str:
    limit = resource.getrlimit(resource.RLIMIT_AS)[0]
    where = "" if limit == resource.RLIM_INFINITY else f" ({limit / 2**20:,.0f} MiB"
    where += ", decode_memory_bytes)" if where else ""
    return f"decoding the {fmt} upload needs more memory than a decode worker may use{where}"


def _limit_address_space(memory_bytes: int) -> None:
    """RLIMIT_AS to memory_bytes, or the inherited hard limit when that is lower."""
    if memory_bytes <= 0:
        return
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    limit = memory_bytes if hard == resource.RLIM_INFINITY else min(memory_bytes, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))


def _release_memory() -> None:
    from embank.service.compute.memory import release_free_memory

    release_free_memory()


if __name__ == "__main__":
    sys.exit(main(sys.argv))
