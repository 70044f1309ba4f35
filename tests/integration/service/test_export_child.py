"""service.http.export_child: a writer's child process answers, is capped in memory and is
killed at its deadline (real child processes of a forkserver)."""

from __future__ import annotations

import time

import pytest

from embank.service.errors import NotReady
from embank.service.http.export_child import run_in_child

MIB = 1024**2


def _double(values: list[int]) -> list[int]:
    return [2 * v for v in values]


def _refuse(message: str) -> None:
    raise ValueError(message)


def _allocate(mib: int) -> int:
    return len(bytearray(mib * MIB))


def _sleep(seconds: float) -> None:
    time.sleep(seconds)


def test_the_child_answers_with_the_value_or_the_exception():
    assert run_in_child(_double, [1, 2], memory_bytes=0, timeout_s=30, what="w") == [2, 4]
    with pytest.raises(ValueError, match="^no$"):
        run_in_child(_refuse, "no", memory_bytes=0, timeout_s=30, what="w")


def test_the_child_is_capped_at_its_memory_and_says_so_as_a_memory_error():
    assert run_in_child(_allocate, 16, memory_bytes=256 * MIB, timeout_s=30, what="w") == 16 * MIB
    with pytest.raises(MemoryError):
        run_in_child(_allocate, 1024, memory_bytes=256 * MIB, timeout_s=30, what="w")


def test_a_child_past_its_deadline_is_killed_and_gets_a_503():
    start = time.monotonic()
    with pytest.raises(NotReady) as caught:
        run_in_child(_sleep, 30.0, memory_bytes=0, timeout_s=0.5, what="the 3dm export")
    assert time.monotonic() - start < 10
    assert caught.value.status == 503 and caught.value.headers == {"Retry-After": "2"}
    assert caught.value.detail == (
        "the 3dm export took longer than the limit of 0.5 s left of export_timeout_s and was "
        "stopped; send it again, or ask for less (step, format=tif)"
    )
