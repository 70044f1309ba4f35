"""Arguments and results between the server and a compute child, their arrays in shared memory.

Why: a revision sends its original and current maps to a child (service.compute.processes)
and gets its desired map and part layer back: megabytes each way at 1 M cells. Pickled
through the executor's pipe (64 KiB at a time, each chunk a wake-up of the other side) that
cost the server and the child CPU on the same cores the computes need (docs/service.md,
"What the figures taught"; bench/RESULTS.md).

How: an object is pickled with protocol 5, its arrays handed out of band; their bytes go
into a memfd the sending process owns and grows (``Outbox``), and the pickle, now a few
kB, goes through the pipe with the offsets (``Packed``). The receiving process maps the
sender's memfd through ``/proc/<pid>/fd/<fd>`` (``Inbox``) and copies each buffer out, so
the arrays it gets are its own and the sender may reuse its memfd for the next call. Each
side writes only its own memfd, and a child serves one call at a time, so the parent writes
the arguments while the child is idle and reads the result before it hands the child the
next call: nothing needs a lock.

Linux only (memfd_create, /proc); ``open_outbox`` returns None elsewhere and the caller
sends through the pipe as before. The memfds live as long as their processes: a killed
child takes its own with it, and nothing is left in /dev/shm.
"""

from __future__ import annotations

import mmap
import os
import pickle
from dataclasses import dataclass

GROW_FACTOR = 1.5  # an outbox that is too small grows to this times what is needed
PAGE = mmap.PAGESIZE


@dataclass(frozen=True)
class Packed:
    """A pickled object whose buffers lie in the sender's outbox (what crosses the pipe)."""

    data: bytes  # the protocol-5 pickle, without the buffers' bytes
    spans: tuple[tuple[int, int], ...]  # (offset, length) in the outbox of each buffer, in order


class _MappedFd:
    """An open file and its mapping here (none until the first call needs one)."""

    def __init__(self, fd: int):
        self._fd = fd
        self._size = 0
        self._map: mmap.mmap | None = None

    def close(self) -> None:
        if self._map is not None:
            self._map.close()
            self._map = None
        os.close(self._fd)


class Outbox(_MappedFd):
    """A memfd this process writes buffers into for one other process to read."""

    @property
    def path(self) -> str:
        """Where another process of the same user opens this memfd."""
        return f"/proc/{os.getpid()}/fd/{self._fd}"

    def dump(self, obj: object) -> Packed:
        """obj pickled, its out-of-band buffers written here (replacing the last call's)."""
        buffers: list[pickle.PickleBuffer] = []
        data = pickle.dumps(obj, protocol=5, buffer_callback=buffers.append)
        views = [buffer.raw() for buffer in buffers]
        spans, offset = [], 0
        for view in views:
            spans.append((offset, view.nbytes))
            offset += -(-view.nbytes // 64) * 64  # each buffer 64-byte aligned
        mapped = self._reserve(offset)
        for (start, length), view in zip(spans, views, strict=True):
            mapped[start : start + length] = view
        return Packed(data, tuple(spans))

    def _reserve(self, nbytes: int) -> mmap.mmap:
        """The mapping, grown to hold nbytes (a page at least: an empty file maps not)."""
        if self._map is not None and nbytes <= self._size:
            return self._map
        size = -(-max(int(nbytes * GROW_FACTOR), 1) // PAGE) * PAGE
        if self._map is not None:
            self._map.close()
        os.ftruncate(self._fd, size)
        self._map = mmap.mmap(self._fd, size)
        self._size = size
        return self._map


class Inbox(_MappedFd):
    """Another process's outbox, mapped read-only here."""

    def __init__(self, path: str):
        super().__init__(os.open(path, os.O_RDONLY | os.O_CLOEXEC))

    def load(self, packed: Packed) -> object:
        """The object of packed, each of its buffers copied out of the sender's outbox."""
        end = max((start + length for start, length in packed.spans), default=0)
        if end > self._size:  # the sender grew its memfd since the last call
            if self._map is not None:
                self._map.close()
            self._size = os.fstat(self._fd).st_size
            self._map = mmap.mmap(self._fd, self._size, prot=mmap.PROT_READ)
        view = memoryview(self._map) if self._map is not None else memoryview(b"")
        try:
            buffers = [bytearray(view[start : start + length]) for start, length in packed.spans]
        finally:
            view.release()
        return pickle.loads(packed.data, buffers=buffers)


def open_outbox(name: str) -> Outbox | None:
    """A new outbox, or None where memfds or /proc/<pid>/fd are not to be had."""
    create = getattr(os, "memfd_create", None)
    if create is None or not os.path.isdir(f"/proc/{os.getpid()}/fd"):
        return None
    try:
        return Outbox(create(name, os.MFD_CLOEXEC))
    except OSError:
        return None
