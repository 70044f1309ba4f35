"""Where a survey upload is decoded: in the request thread, or in a worker process that can
be stopped (docs/service.md, "Limits").

``SurveyDecoder`` has two implementations:

* ``InProcessDecoder``: ``maps_in.decode_survey`` in the calling thread; its deadline is
  checked between chunks of gridding only, and a reader busy in C code (laspy, lazrs,
  GDAL) holds the GIL and cannot be stopped. For tests and ``DECODE_PROCESSES=0``.
* ``ProcessDecoder``: ``processes`` worker processes (service.ingest.decode_worker), each capped
  at ``memory_bytes`` of address space. The request thread waits for the answer while
  the GIL stays free for the rest of the service; a decode past ``timeout_s`` (plus
  KILL_MARGIN_S, for the worker's own deadline to answer first) has its worker killed and
  gets a 422 naming decode_timeout_s; when the service begins to shut down, running
  decodes are killed and get a 503; a worker that dies otherwise gives a 503 (killed) or a
  422 (crashed on the file). A lost worker is replaced at once. Small NPY and map-JSON
  uploads (their work linear in their bytes; at most ``in_process_bytes`` and 8 bytes a
  site cell) are decoded in the calling thread, where they cost less than a worker's round
  trip (bench/decode.py).

The body goes to the worker over a socket pair and the map comes back the same way: no
temporary file, so nothing for a kill to leave behind.
"""

from __future__ import annotations

import logging
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Protocol

import numpy as np

from embank.service import errors
from embank.service.errors import MapRejected, NotReady
from embank.service.http.limits import Deadline
from embank.service.ingest.maps_in import DecodedSurvey, decode_survey
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.io.limits import ReadLimits

log = logging.getLogger("embank.service.ingest.decodes")

KILL_MARGIN_S = 0.5  # past the time limit before the worker is killed
POLL_S = 0.05  # how often a waiting request looks at the shutdown flag
START_TIMEOUT_S = 60.0  # a new worker imports numpy and the readers before it answers
IN_PROCESS_FORMATS = ("npy", "json")
STOPPED_BY = (signal.SIGKILL, signal.SIGTERM, signal.SIGINT)  # an operator's or ours: 503

Stopping = Callable[[], bool]


class DecodeCrashed(RuntimeError):
    """The decode raised an unexpected exception in its worker (a bug: a 500)."""


class SurveyDecoder(Protocol):
    def decode(
        self,
        body: bytes,
        fmt: str,
        site_frame: MapFrame,
        *,
        limits: ReadLimits,
        timeout_s: float,
        stopping: Stopping,
    ) -> DecodedSurvey: ...

    def start(self) -> None: ...

    def close(self) -> None: ...


class InProcessDecoder:
    """Decodes in the calling thread (checks its deadline between chunks of gridding)."""

    def decode(self, body, fmt, site_frame, *, limits, timeout_s, stopping) -> DecodedSurvey:
        deadline = Deadline(timeout_s, stopping)
        return decode_survey(body, fmt, site_frame, limits=limits, deadline=deadline)

    def start(self) -> None:
        pass

    def close(self) -> None:
        pass


class ProcessDecoder:
    """Decodes in up to `processes` worker processes (see the module docstring)."""

    def __init__(self, *, processes: int, memory_bytes: int, in_process_bytes: int):
        if processes < 1:
            raise ValueError(f"processes must be >= 1, got {processes}")
        self._processes = processes
        self._memory_bytes = memory_bytes
        self._in_process_bytes = in_process_bytes
        self._idle: list[_Worker] = []
        self._live: set[_Worker] = set()
        self._changed = threading.Condition()
        self._closed = False
        self._local = InProcessDecoder()

    def start(self) -> None:
        """Start the workers now rather than at the first upload."""
        with self._changed:
            while not self._closed and len(self._live) < self._processes:
                self._add_worker()

    def decode(self, body, fmt, site_frame, *, limits, timeout_s, stopping) -> DecodedSurvey:
        if self._small(body, fmt, site_frame):
            return self._local.decode(
                body, fmt, site_frame, limits=limits, timeout_s=timeout_s, stopping=stopping
            )
        worker = self._take(timeout_s, stopping)
        try:
            answer = worker.run(body, (fmt, site_frame, limits, timeout_s), timeout_s, stopping)
        except BaseException:  # killed, dead or interrupted: not to be used again
            self._discard(worker)
            raise
        self._give(worker)
        if isinstance(answer, Exception):  # the worker refused the upload and is ready again
            raise answer
        return answer

    def wait_ready(self, timeout_s: float) -> None:
        """Wait until the idle workers have started (imported what they need)."""
        with self._changed:
            workers, self._idle = self._idle, []
        try:
            for worker in workers:
                worker.await_ready(timeout_s, lambda: False, "first")
        finally:
            for worker in workers:
                self._give(worker)

    def close(self) -> None:
        """Kill every worker, busy or idle (their requests get a 503)."""
        with self._changed:
            self._closed = True
            workers = list(self._live)
            self._live.clear()
            self._idle.clear()
            self._changed.notify_all()
        for worker in workers:
            worker.kill()

    def worker_pids(self) -> list[int]:
        with self._changed:
            return sorted(w.pid for w in self._live)

    def _small(self, body: bytes, fmt: str, site_frame: MapFrame) -> bool:
        """Linear in its bytes and small (placing it on the site is linear in the cells)."""
        work_bytes = max(len(body), 8 * site_frame.rows * site_frame.cols)
        return fmt in IN_PROCESS_FORMATS and work_bytes <= self._in_process_bytes

    def _take(self, timeout_s: float, stopping: Stopping) -> _Worker:
        """An idle worker; waits up to timeout_s for one (then 503: all are busy)."""
        end = time.monotonic() + timeout_s
        with self._changed:
            while True:
                if self._closed or stopping():
                    raise NotReady("the service is shutting down; send the upload again")
                if self._idle:
                    worker = self._idle.pop()
                    if worker.proc.poll() is None:
                        return worker
                    worker.kill()  # it died while idle: not this upload's fault
                    self._live.discard(worker)
                    continue
                if len(self._live) < self._processes:
                    self._add_worker()
                    continue
                if time.monotonic() > end:
                    raise NotReady(
                        f"all {self._processes} decode workers stayed busy for {timeout_s:g} s "
                        "(decode_processes); send the upload again",
                        headers={"Retry-After": "5"},
                    )
                self._changed.wait(POLL_S)

    def _give(self, worker: _Worker) -> None:
        with self._changed:
            if self._closed or worker not in self._live:
                worker.kill()
                return
            self._idle.append(worker)
            self._changed.notify()

    def _discard(self, worker: _Worker) -> None:
        """A worker that was killed, died or is in an unknown state: replaced at once."""
        worker.kill()
        with self._changed:
            self._live.discard(worker)
            if not self._closed:
                self._add_worker()
            self._changed.notify()

    def _add_worker(self) -> None:  # with self._changed held
        worker = _Worker(self._memory_bytes)
        self._live.add(worker)
        self._idle.append(worker)


class _Worker:
    """One decode worker process and the socket to it."""

    def __init__(self, memory_bytes: int):
        ours, theirs = socket.socketpair()
        argv = [sys.executable, "-m", "embank.service.ingest.decode_worker"]
        argv += [str(theirs.fileno()), str(memory_bytes)]
        self.proc = subprocess.Popen(argv, pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
        theirs.close()
        self.pid = self.proc.pid
        self.conn = Connection(ours.detach())
        self.ready = False
        self.killed = False

    def run(self, body: bytes, job: tuple, timeout_s: float, stopping: Stopping):
        """The decoded survey of body, or the exception the worker refused it with; raises
        (and the worker is not to be used again) when it is late, stopped or dead."""
        fmt = job[0]
        self.await_ready(START_TIMEOUT_S, stopping, fmt)  # not part of the decode's time
        end = time.monotonic() + timeout_s + KILL_MARGIN_S
        try:
            self.conn.send(job)
            self.conn.send_bytes(body)
        except OSError:
            raise self._lost(fmt) from None
        reply = self._next(end, stopping, fmt)
        if reply is None:
            raise MapRejected(
                f"decoding the {fmt} upload took longer than the limit of {timeout_s:g} s "
                "(decode_timeout_s)"
            )
        if reply[0] == "ok":
            _, frame, input_format, reprojected_from, shape = reply
            try:
                z = np.frombuffer(self.conn.recv_bytes(), dtype=np.float32).reshape(shape)
            except (EOFError, OSError):
                raise self._lost(fmt) from None
            return DecodedSurvey(ElevationMap(frame, z), input_format, reprojected_from)
        if reply[0] == "refused":
            _, name, detail = reply
            return getattr(errors, name, errors.Unprocessable)(detail)
        log.error("decode worker %s failed on a %s upload:\n%s", self.pid, fmt, reply[1])
        return DecodeCrashed(f"the decode of a {fmt} upload failed in its worker")

    def await_ready(self, timeout_s: float, stopping: Stopping, fmt: str) -> None:
        """Wait for the worker's "ready" (its imports done); raises NotReady past timeout_s."""
        if self.ready:
            return
        if self._next(time.monotonic() + timeout_s, stopping, fmt) is None:
            raise NotReady(f"a decode worker did not start within {timeout_s:g} s")
        self.ready = True

    def _next(self, end: float, stopping: Stopping, fmt: str):
        """The worker's next message, None past end; raises when the service stops or the
        worker died."""
        while True:
            try:
                if self.conn.poll(POLL_S):
                    return self.conn.recv()
            except (EOFError, OSError):  # it died, or close() killed it and closed the socket
                raise self._lost(fmt) from None
            if stopping():
                raise NotReady(
                    f"the service is shutting down; decoding the {fmt} upload was stopped, "
                    "send it again"
                )
            if time.monotonic() > end:
                return None

    def _lost(self, fmt: str) -> errors.ServiceError:
        """What a request is told when its worker died: 503 when it was killed (by an
        operator, the OOM killer or a shutdown), 422 when it crashed on the file."""
        if self.killed:  # by close(): the service is stopping
            return NotReady(
                f"the service is shutting down; decoding the {fmt} upload was stopped, "
                "send it again"
            )
        try:
            code = self.proc.wait(timeout=2)
        except subprocess.TimeoutExpired:
            code = None
        if code is not None and code < 0 and -code not in STOPPED_BY:
            return MapRejected(
                f"decoding the {fmt} upload crashed its worker process "
                f"({signal.Signals(-code).name}); the file cannot be read here"
            )
        how = f"ended ({_exit_name(code)})" if code is not None else "stopped answering"
        return NotReady(
            f"the process decoding the {fmt} upload {how}; send the upload again",
            headers={"Retry-After": "1"},
        )

    def kill(self) -> None:
        self.killed = True
        if self.proc.poll() is None:
            self.proc.kill()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            log.error("decode worker %s did not end after SIGKILL", self.pid)
        self.conn.close()


def _exit_name(code: int) -> str:
    return signal.Signals(-code).name if code < 0 else f"exit status {code}"
