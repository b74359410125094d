"""The flight's executor for MAVSDK's calls (`session.CallThreads`): results and errors handed back, at most
`max_calls` at once, and a call that never returns (MAVSDK's LogFiles.get_entries over a lossy link) does not
hold up the loop's close, which a ThreadPoolExecutor made wait forever."""

from __future__ import annotations

import asyncio
import threading

import pytest

from etasmc_sitl.fleet.link.session import CallThreads

WAIT_S = 10.0      # deadlines for observable states, not pauses


def test_calls_return_their_results_and_errors():
    ex = CallThreads(2)
    assert ex.submit(lambda a, b: a + b, 2, 3).result(WAIT_S) == 5
    with pytest.raises(ZeroDivisionError):
        ex.submit(lambda: 1 / 0).result(WAIT_S)


def test_at_most_max_calls_run_at_once_and_the_others_follow():
    ex = CallThreads(2)
    release, running, lock, peak = threading.Event(), [0], threading.Lock(), [0]
    two_in = threading.Barrier(3)

    def call(k):
        with lock:
            running[0] += 1
            peak[0] = max(peak[0], running[0])
        if k < 2:
            two_in.wait(WAIT_S)
        release.wait(WAIT_S)
        with lock:
            running[0] -= 1
        return k

    futures = [ex.submit(call, k) for k in range(5)]
    two_in.wait(WAIT_S)                  # the first two run ...
    assert not futures[2].running() and not futures[2].done()      # ... the third waits for a slot
    release.set()
    assert [f.result(WAIT_S) for f in futures] == list(range(5))
    assert peak[0] == 2


def test_a_call_that_never_returns_does_not_hold_up_the_loops_close():
    blocked, release = threading.Event(), threading.Event()

    def stuck():
        blocked.set()
        release.wait(60.0)

    async def flight():
        loop = asyncio.get_running_loop()
        loop.set_default_executor(CallThreads(4))
        loop.run_in_executor(None, stuck)
        assert await asyncio.to_thread(blocked.wait, WAIT_S)
        return "landed"

    try:
        done: list[str] = []
        runner = threading.Thread(target=lambda: done.append(asyncio.run(flight())), daemon=True)
        runner.start()
        runner.join(WAIT_S)
        assert done == ["landed"], "asyncio.run did not return: the executor's shutdown waited for the stuck call"
    finally:
        release.set()
    with pytest.raises(RuntimeError, match="after the flight's executor shut down"):
        ex = CallThreads(1)
        ex.shutdown()
        ex.submit(print)
