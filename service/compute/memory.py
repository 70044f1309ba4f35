"""Give freed heap memory back to the operating system after large work.

glibc's malloc raises its mmap threshold after each large block it frees (up to 32 MB), so
the arrays of the next surveys and revisions come from the arenas, and what they free stays
resident: a long-running service's RSS climbs with the largest work it ever did and never
falls. `malloc_trim(0)` returns the free pages of every arena (glibc >= 2.8). It costs a walk
of the arenas (about a millisecond here), so it runs after a job or an upload, not per
request. On a libc without it (musl, macOS) it does nothing.

A compute child does the opposite (keep_heap_for_repeated_work): it keeps its freed pages
for the next revision, which needs as many again.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
from collections.abc import Callable
from functools import cache

log = logging.getLogger("embank.service.compute.memory")


@cache
def _libc_function(name: str, argtypes: tuple[type, ...]) -> Callable[..., int] | None:
    """The libc's function `name` with its argument types, None when the libc lacks it."""
    path = ctypes.util.find_library("c")
    if path is None:
        return None
    try:
        function = getattr(ctypes.CDLL(path), name)
    except (OSError, AttributeError):
        return None
    function.argtypes = list(argtypes)
    function.restype = ctypes.c_int
    return function


def release_free_memory() -> bool:
    """Return the heap's free pages to the OS; True when the libc could do it."""
    trim = _libc_function("malloc_trim", (ctypes.c_size_t,))
    if trim is None:
        return False
    trim(0)
    return True


# mallopt parameters of glibc's malloc.h
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD_MAX_BYTES = 32 * 1024**2  # glibc's largest on 64-bit (HEAP_MAX_SIZE / 2)


def keep_heap_for_repeated_work(*, trim_threshold_bytes: int = 512 * 1024**2) -> bool:
    """Keep freed heap pages mapped in a process that does the same large work again and again.

    For a compute child (service.compute.processes), whose every revision allocates and frees
    the same few hundred MB of arrays: blocks up to 32 MB come from the heap, not from their
    own mmap, and up to trim_threshold_bytes of free heap stay mapped, so the next revision's
    arrays reuse the pages instead of faulting in fresh zeroed ones, which saves most of a
    warm revision's minor faults and system time.
    The child keeps its peak heap between revisions (it is there to compute the next).
    True when the libc took both settings; False on a libc without mallopt (musl, macOS).
    """
    mallopt = _libc_function("mallopt", (ctypes.c_int, ctypes.c_int))
    if mallopt is None:
        return False
    return bool(
        mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX_BYTES)
        and mallopt(_M_TRIM_THRESHOLD, trim_threshold_bytes)
    )
