"""What a preview or an export may cost, counted before it starts (docs/service.md, "Limits").

One rule for every format, the Hops meshes included: ``export_cost`` counts the cells,
faces, output bytes and memory of a format on a frame (a mesh-plan preview adds its
cell-triangle pairs, ``plan_pairs``); ``check_cost`` compares them with the role's limits
and raises 413 naming the format, the figure and the setting:

* cells: ``export_max_cells`` ("role:format" wins over "role"; the mesh formats and Hops);
* output bytes: ``export_max_bytes`` (every format, maps included);
* memory: ``export_memory_bytes`` (per role; the estimate of the work's peak);
* mesh-plan pairs: ``preview_max_plan_pairs`` (their time and memory grow with them).

``ExportBudget.admit`` then runs the work under a bounded number at once: at most
``export_per_token`` per token (429), ``export_at_once`` and ``export_memory_total_bytes``
of estimates in all (503), each with Retry-After; inside, a ``MemoryError`` becomes a 503
naming the budget (never a 500) and ``Deadline.check`` a 503 past ``export_timeout_s``.

The figures per cell were measured on a 100,000-cell map (bench of 2026-12-25: each
writer's output and the rise of VmHWM over a warm process), rounded up.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

from embank.service.errors import ExportBusy, ExportTooLarge, TooManyRequests
from embank.service.settings import Settings
from embank.terrain.frame import MapFrame

RETRY_AFTER_S = 2
CHILD_MIN_BYTES = 256 * 1024**2  # a writer's child: numpy and rhino3dm's own mappings
# what the budget refuses with: Hops passes these on as HTTP answers (routes/hops.py)
REFUSALS = (ExportTooLarge, ExportBusy, TooManyRequests)


@dataclass(frozen=True)
class FormatCost:
    """Output bytes per vertex (a cell), per triangle and in all; peak memory per cell."""

    vertex_bytes: float
    face_bytes: float
    fixed_bytes: int
    memory_per_cell: int


# Meshes: a vertex per cell and two triangles per 2 x 2 block (design.exports). LandXML
# holds two surfaces (desired and existing); Hops sends the whole mesh and one per part.
FORMATS = {
    "summary": FormatCost(0, 0, 4096, 0),
    "json": FormatCost(11, 0, 4096, 48),  # base64 float32 map, and the part layer
    "npy": FormatCost(4, 0, 128, 16),
    "tif": FormatCost(4.1, 0, 4096, 24),
    "png": FormatCost(4, 0, 65536, 200),
    "stl": FormatCost(0, 50, 84, 720),
    "obj": FormatCost(48, 30, 256, 560),
    "glb": FormatCost(12, 12, 4096, 250),
    "ply": FormatCost(24, 13, 1024, 250),
    "landxml": FormatCost(132, 66, 4096, 1800),
    "compas": FormatCost(100, 40, 1024, 2800),
    "3dm": FormatCost(36, 16, 65536, 1600),
    "hops": FormatCost(100, 50, 4096, 1400),
}
MESH_FORMATS = ("landxml", "obj", "stl", "glb", "ply", "3dm", "compas", "hops")
COMPUTE_BYTES_PER_CELL = 400  # a preview's design compute besides its output
PLAN_BYTES_PER_PAIR = 280  # design.mesh_plan: the arrays of a chunk of pairs
PLAN_BYTES_PER_CELL = 17  # a plan's float64 heights and its mask


@dataclass(frozen=True)
class ExportCost:
    """What one preview or export of fmt will take, counted before it starts."""

    fmt: str
    cells: int
    faces: int
    output_bytes: int
    memory_bytes: int
    plan_pairs: int = 0


def export_cost(
    fmt: str,
    frame: MapFrame,
    *,
    step: int = 1,
    compute: bool = False,
    plan_pairs: int = 0,
    plans: int = 0,
) -> ExportCost:
    """The cost of fmt on every step-th cell of frame: every cell a vertex (an upper bound),
    two triangles per 2 x 2 block. compute adds a preview's design compute on the whole
    frame, plan_pairs and plans a mesh-plan spec's rasterization (design.mesh_plan)."""
    cost = FORMATS[fmt]
    rows, cols = -(-frame.rows // step), -(-frame.cols // step)
    cells = rows * cols
    faces = 2 * max(rows - 1, 0) * max(cols - 1, 0) if fmt in MESH_FORMATS else 0
    output = int(cost.fixed_bytes + cost.vertex_bytes * cells + cost.face_bytes * faces)
    memory = cost.memory_per_cell * cells
    if compute:
        memory += (COMPUTE_BYTES_PER_CELL + PLAN_BYTES_PER_CELL * plans) * frame.cell_count
        memory += PLAN_BYTES_PER_PAIR * min(plan_pairs, _chunk_pairs())
    return ExportCost(fmt, cells, faces, output, memory, plan_pairs)


def plan_pairs(spec_doc: object, frame: MapFrame) -> tuple[int, int]:
    """(cell-triangle pairs, plans) of a mesh-plan spec on frame; (0, 0) for another kind.
    The spec must have parsed (the engine's parse)."""
    if not isinstance(spec_doc, dict) or spec_doc.get("kind") != "mesh_plans":
        return 0, 0
    from embank.design.mesh_plan import raster_pairs
    from embank.design.plan_spec import parse_plans

    plans = parse_plans(spec_doc.get("plans"))
    return sum(raster_pairs(frame, p.vertices_m, p.faces) for p in plans), len(plans)


def check_cost(settings: Settings, role: str, cost: ExportCost) -> None:
    """413 naming the format, the figure and the limit when cost is over one of the role's."""
    fmt, what = cost.fmt, _what(cost.fmt)
    cells_limit = _limit(settings.export_max_cells, role, fmt)
    if fmt in MESH_FORMATS and cells_limit is not None and cost.cells > cells_limit:
        raise ExportTooLarge(
            f"a {what} of {cost.cells:,} cells is over the limit of {cells_limit:,} cells "
            f"for role {role!r} (export_max_cells); the map itself is offered as format=tif "
            "or npy"
        )
    bytes_limit = _limit(settings.export_max_bytes, role, fmt)
    if bytes_limit is not None and cost.output_bytes > bytes_limit:
        raise ExportTooLarge(
            f"a {what} of {cost.cells:,} cells makes about {cost.output_bytes:,} bytes, over "
            f"the limit of {bytes_limit:,} bytes for role {role!r} (export_max_bytes)"
        )
    if cost.plan_pairs > settings.preview_max_plan_pairs:
        raise ExportTooLarge(
            f"the mesh plans of this preview test {cost.plan_pairs:,} cell-triangle pairs, "
            f"over the limit of {settings.preview_max_plan_pairs:,} (preview_max_plan_pairs); "
            "send fewer or smaller triangles"
        )
    memory_limit = _limit(settings.export_memory_bytes, role, fmt)
    if memory_limit is not None and cost.memory_bytes > memory_limit:
        raise ExportTooLarge(
            f"a {what} of {cost.cells:,} cells needs about {cost.memory_bytes:,} bytes of "
            f"memory, over the limit of {memory_limit:,} bytes for role {role!r} "
            "(export_memory_bytes)"
        )
    if cost.memory_bytes > settings.export_memory_total_bytes:
        raise ExportTooLarge(
            f"a {what} of {cost.cells:,} cells needs about {cost.memory_bytes:,} bytes of "
            f"memory, over the {settings.export_memory_total_bytes:,} bytes of all previews "
            "and exports at once (export_memory_total_bytes)"
        )


def child_memory_bytes(settings: Settings, role: str, fmt: str) -> int:
    """The address space a writer's child process may add (service.http.export_child): the
    role's memory limit, else what all previews and exports may hold at once."""
    limit = _limit(settings.export_memory_bytes, role, fmt)
    return max(limit or settings.export_memory_total_bytes, CHILD_MIN_BYTES)


def _what(fmt: str) -> str:
    return {"hops": "Hops mesh output", "summary": "preview summary"}.get(fmt, f"{fmt} export")


def _limit(table: Mapping[str, int], role: str, fmt: str) -> int | None:
    return table.get(f"{role}:{fmt}", table.get(role))


def _chunk_pairs() -> int:
    from embank.design.mesh_plan import MAX_PAIRS_PER_CHUNK

    return MAX_PAIRS_PER_CHUNK


class Deadline:
    """A preview's or an export's end time: check() between its steps raises 503 past it."""

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self._end = time.monotonic() + timeout_s

    def remaining_s(self) -> float:
        return self._end - time.monotonic()

    def check(self, what: str) -> None:
        if time.monotonic() > self._end:
            raise ExportBusy(
                f"{what} took longer than the limit of {self.timeout_s:g} s "
                "(export_timeout_s); send it again, or ask for less (step, format=tif)",
                headers={"Retry-After": str(RETRY_AFTER_S)},
            )


class ExportBudget:
    """The previews and exports running now: per token, in all and their memory estimates."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_token: dict[object, int] = {}
        self._running = 0
        self._memory_bytes = 0

    @contextlib.contextmanager
    def admit(self, settings: Settings, token: object, cost: ExportCost) -> Iterator[None]:
        """Run the work of cost under the limits (see the module docstring). token names the
        caller (its token id; None for one without)."""
        self._enter(settings, token, cost)
        try:
            yield
        except MemoryError:
            raise ExportBusy(
                f"the {_what(cost.fmt)} of {cost.cells:,} cells ran out of memory "
                f"(estimated {cost.memory_bytes:,} bytes; export_memory_bytes, "
                "export_memory_total_bytes); send it again later, or ask for less",
                headers={"Retry-After": str(RETRY_AFTER_S)},
            ) from None
        finally:
            self._leave(token, cost)

    def running(self) -> tuple[int, int]:
        """(previews and exports running, their memory estimates in bytes)."""
        with self._lock:
            return self._running, self._memory_bytes

    def _enter(self, settings: Settings, token: object, cost: ExportCost) -> None:
        retry = {"Retry-After": str(RETRY_AFTER_S)}
        with self._lock:
            if self._by_token.get(token, 0) >= settings.export_per_token:
                raise TooManyRequests(
                    f"this token runs {settings.export_per_token} previews or exports at "
                    "once already (export_per_token); send it again when one has answered",
                    headers=retry,
                )
            if self._running >= settings.export_at_once:
                raise ExportBusy(
                    f"the service runs {settings.export_at_once} previews or exports at once "
                    "already (export_at_once); send it again shortly",
                    headers=retry,
                )
            if self._memory_bytes + cost.memory_bytes > settings.export_memory_total_bytes:
                raise ExportBusy(
                    f"the {_what(cost.fmt)} needs about {cost.memory_bytes:,} bytes and "
                    f"{self._memory_bytes:,} of the {settings.export_memory_total_bytes:,} "
                    "bytes for previews and exports at once are taken "
                    "(export_memory_total_bytes); send it again shortly",
                    headers=retry,
                )
            self._by_token[token] = self._by_token.get(token, 0) + 1
            self._running += 1
            self._memory_bytes += cost.memory_bytes

    def _leave(self, token: object, cost: ExportCost) -> None:
        with self._lock:
            left = self._by_token.pop(token) - 1
            if left:
                self._by_token[token] = left
            self._running -= 1
            self._memory_bytes -= cost.memory_bytes
