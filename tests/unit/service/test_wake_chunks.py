"""service.watch.hub._set_all: waiters are woken a chunk per turn of the event loop, so what
becomes ready meanwhile (an upload's reply) runs after one chunk, not after every waiter."""

from __future__ import annotations

import asyncio

from embank.service.watch.hub import WAKE_CHUNK, _set_all


async def _order_of_wakes(waiters: int) -> list:
    events = [asyncio.Event() for _ in range(waiters)]
    order: list = []
    loop = asyncio.get_running_loop()

    async def waiter(i: int) -> None:
        await events[i].wait()
        order.append(i)
        if i == 0:  # something else becomes ready while the waiters wake
            loop.call_soon(order.append, "reply")

    tasks = [asyncio.create_task(waiter(i)) for i in range(waiters)]
    await asyncio.sleep(0)  # every waiter waits now
    _set_all(events)
    await asyncio.gather(*tasks)
    return order


def test_a_callback_ready_during_a_wake_runs_after_the_first_chunk():
    order = asyncio.run(_order_of_wakes(10 * WAKE_CHUNK))
    assert order.index("reply") == WAKE_CHUNK
    assert [i for i in order if i != "reply"] == list(range(10 * WAKE_CHUNK))


def test_fewer_waiters_than_a_chunk_wake_in_one_turn():
    order = asyncio.run(_order_of_wakes(WAKE_CHUNK - 1))
    assert order == [*range(WAKE_CHUNK - 1), "reply"]
