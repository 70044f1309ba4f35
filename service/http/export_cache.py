"""Exports of a revision, produced once, kept on disk and streamed (docs/service.md, Limits).

A revision never changes, so its export is named by what it is made of: the desired map's
and part layer's sha256, the design line, the engine and the format. The first request
makes it, admitted first by the caller's budget (service.http.export_budget) and then one
export at a time per process (a 1 M-cell mesh peaks at about 0.7 GB), writes
``<key>.<fmt>.<pid>.<random>.part`` and renames it into place; every later request, in any
process sharing the folder, streams the file in 1 MiB chunks. The folder is trimmed to
max_bytes (least recently used first), and ``sweep()`` at start-up removes the ``.part``
files a killed process left.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import secrets
import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import BinaryIO

CHUNK_BYTES = 1 << 20


class ExportCache:
    """Export files in directory, at most max_bytes in all (the newest one is always kept)."""

    def __init__(self, directory: str | os.PathLike, *, max_bytes: int):
        self.directory = Path(directory)
        self.max_bytes = max_bytes
        self._make_lock = threading.Lock()  # one export at a time: bounds peak memory
        self.directory.mkdir(parents=True, exist_ok=True)

    @staticmethod
    def key(*parts: str) -> str:
        return hashlib.sha256("|".join(parts).encode()).hexdigest()[:40]

    def sweep(self) -> int:
        """Remove partial files (a kill during a write); the number removed."""
        removed = 0
        for path in self.directory.glob("*.part"):
            path.unlink(missing_ok=True)
            removed += 1
        return removed

    def open(
        self,
        key: str,
        fmt: str,
        make: Callable[[], bytes],
        admit: Callable[[], AbstractContextManager] = contextlib.nullcontext,
    ) -> tuple[BinaryIO, int]:
        """(an open binary file of the export, its size); make() runs when it is not cached,
        inside admit() (service.http.export_budget: before it waits for the one make)."""
        path = self.directory / f"{key}.{fmt}"
        handle = _open_or_none(path)
        if handle is None:
            with admit(), self._make_lock:
                handle = _open_or_none(path)
                if handle is None:
                    self._write(path, make())
                    self._trim(keep=path)
                    handle = open(path, "rb")  # noqa: SIM115 - closed by chunks()
        else:
            os.utime(path)  # recently used: trimmed last
        return handle, os.fstat(handle.fileno()).st_size

    def _write(self, path: Path, data: bytes) -> None:
        tmp = path.with_name(f"{path.name}.{os.getpid()}.{secrets.token_hex(4)}.part")
        try:
            with open(tmp, "wb") as out:
                out.write(data)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)

    def _trim(self, *, keep: Path) -> None:
        files = []
        for path in self.directory.iterdir():
            if path.suffix == ".part" or not path.is_file():
                continue
            try:
                stat = path.stat()
            except FileNotFoundError:
                continue
            files.append((stat.st_mtime, stat.st_size, path))
        total = sum(size for _, size, _ in files)
        for _, size, path in sorted(files):
            if total <= self.max_bytes:
                break
            if path != keep:
                path.unlink(missing_ok=True)  # an open handle still reads it (POSIX)
                total -= size


def chunks(handle: BinaryIO) -> Iterator[bytes]:
    """The file's bytes in CHUNK_BYTES pieces; closes it at the end or when abandoned."""
    try:
        while block := handle.read(CHUNK_BYTES):
            yield block
    finally:
        handle.close()


def _open_or_none(path: Path) -> BinaryIO | None:
    try:
        return open(path, "rb")  # noqa: SIM115 - the caller streams and closes it
    except FileNotFoundError:
        return None
