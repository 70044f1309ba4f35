"""Writers that hold the GIL for seconds run in a child process of their own.

rhino3dm's ``File3dm.Write`` and ``CommonObject.Encode`` are single C++ calls that keep the
GIL: about 0.1 ms a cell, so a .3dm or the Hops meshes of 40,000 cells froze every other
request of the process for 4-6 s (profiled 2026-12-25, cProfile). COMPAS's mesh is pure
Python, about 2.7 kB and 0.1 ms a cell. These formats (``CHILD_FORMATS``) are made by
``run_in_child``: a process forked from a forkserver that has imported the writers once,
capped in address space at the work's memory budget (RLIMIT_AS), killed at the work's
deadline, at a lower CPU priority; the request's thread waits on a pipe, so the server's
event loop and its memory are not the writer's. A MemoryError there, or a child that dies, is a 503 naming the budget.
"""

from __future__ import annotations

import multiprocessing
import os
import resource
import threading
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

from embank.service.errors import ExportBusy
from embank.service.http.export_budget import Deadline
from embank.service.pipeline.engine import DesignEngine

CHILD_FORMATS = ("3dm", "compas", "hops")
PRELOAD = ("numpy", "rhino3dm", "embank.design.exports", "embank.service.pipeline.engine")
RETRY_AFTER = {"Retry-After": "2"}
CHILD_NICE = 10  # the CPU share of a writer's child: about a tenth of the server's (Linux CFS)

_context = multiprocessing.get_context("forkserver")
_preload_set = threading.Lock()
_preloaded: list[bool] = []


def run_in_child(
    fn: Callable[..., Any], *args: Any, memory_bytes: int, timeout_s: float, what: str
) -> Any:
    """fn(*args) in a child process (fn and args picklable); its value, or its exception.

    Raises ExportBusy (503, Retry-After) when the child passes timeout_s (it is killed), or
    ends without an answer (out of memory_bytes, or killed); MemoryError when it ran out.
    """
    _preload_once()
    receive, send = _context.Pipe(duplex=False)
    child = _context.Process(target=_child_main, args=(send, memory_bytes, fn, args), daemon=True)
    child.start()
    send.close()
    try:
        if not receive.poll(max(timeout_s, 0.0)):
            raise ExportBusy(
                f"{what} took longer than the limit of {timeout_s:g} s left of export_timeout_s "
                "and was stopped; send it again, or ask for less (step, format=tif)",
                headers=RETRY_AFTER,
            )
        ok, value = receive.recv()
    except EOFError:
        raise ExportBusy(
            f"{what} ended without an answer (its process was killed, or ran past its "
            f"{memory_bytes:,} bytes of memory: export_memory_bytes); send it again later",
            headers=RETRY_AFTER,
        ) from None
    finally:
        receive.close()
        if child.is_alive():
            child.kill()
        child.join()
    if not ok:
        raise value
    return value


def _preload_once() -> None:
    """The forkserver imports the writers once, before its first fork."""
    with _preload_set:
        if not _preloaded:
            _context.set_forkserver_preload(list(PRELOAD))
            _preloaded.append(True)


def _child_main(send: Connection, memory_bytes: int, fn: Callable[..., Any], args) -> None:
    os.nice(CHILD_NICE)  # the server's requests come first on a busy machine
    _limit_address_space(memory_bytes)
    try:
        answer: tuple[bool, Any] = (True, fn(*args))
    except MemoryError:
        answer = (False, MemoryError())
    except Exception as exc:  # the caller raises it as the work's own error
        answer = (False, exc)
    try:
        send.send(answer)
    except MemoryError:
        send.send((False, MemoryError()))
    except Exception as exc:  # an exception that does not pickle
        send.send((False, RuntimeError(f"{type(exc).__name__}: {exc}")))


def _limit_address_space(memory_bytes: int) -> None:
    """Allow memory_bytes above what the child maps already (the forkserver's imports)."""
    if memory_bytes <= 0:
        return
    try:
        with open(f"/proc/{os.getpid()}/status") as status:
            mapped = next(int(ln.split()[1]) * 1024 for ln in status if ln.startswith("VmSize"))
    except (OSError, StopIteration):  # no /proc: no limit but the server's own
        return
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    limit = mapped + memory_bytes
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))


def exporter(
    engine: DesignEngine, engine_path: str, fmt: str, *, memory_bytes: int, deadline: Deadline
) -> Callable[..., bytes]:
    """engine.export; for a format of CHILD_FORMATS the same call made in a child process by
    the engine named engine_path (the engine's object stays here)."""
    if fmt not in CHILD_FORMATS:
        return engine.export

    def export(kind: str, desired, part, design_line_xy, **how) -> bytes:
        return run_in_child(
            engine_export,
            engine_path,
            kind,
            desired,
            part,
            design_line_xy,
            how,
            memory_bytes=memory_bytes,
            timeout_s=deadline.remaining_s(),
            what=f"the {kind} export",
        )

    return export


def engine_export(engine_path: str, fmt: str, desired, part, design_line_xy, how: dict) -> bytes:
    """The export of fmt by the engine named engine_path (Settings.design_engine), made in the
    child (the engine's own object stays in the server)."""
    from embank.service.pipeline.engine import load_engine

    return load_engine(engine_path).export(fmt, desired, part, design_line_xy, **how)


def hops_meshes(desired, part, step: int) -> dict[str, Any]:
    """{name: rhino3dm Encode() JSON} of the meshes of every step-th cell (design.rhino_file)."""
    from embank.design.rhino_file import rhino_meshes

    meshes: dict[str, Any] = rhino_meshes(desired, part, step=step)
    return {name: mesh.Encode() for name, mesh in meshes.items()}
