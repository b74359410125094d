"""Structured concurrency for the flight: every task in a task group, the first error of a group as itself.

`run_all` runs coroutines at once under one TaskGroup (the first project error is raised, the others are
cancelled); `first_of` waits for the first of several awaitables, cancelling the rest, inside a TaskGroup;
`shielded` runs a coroutine that must finish (the landing) to its end even when its caller is cancelled.
Nothing in fleet/ creates a task outside a TaskGroup (tests/test_architecture.py checks it).
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Coroutine
from typing import Any, TypeVar

from etasmc_sitl.errors import EtasmcError

T = TypeVar("T")


def first_leaf(eg: BaseExceptionGroup) -> BaseException:
    e: BaseException = eg
    while isinstance(e, BaseExceptionGroup):
        e = e.exceptions[0]
    return e


async def run_all(coros: list[Coroutine[Any, Any, Any]]) -> None:
    """Run every coroutine at once; the first EtasmcError is raised, the others are cancelled."""
    try:
        async with asyncio.TaskGroup() as tg:
            for c in coros:
                tg.create_task(c)
    except* EtasmcError as eg:
        raise first_leaf(eg) from None


class _Done(Exception):
    def __init__(self, index: int, value: Any) -> None:
        self.index, self.value = index, value


async def first_of(*aws: Awaitable[Any]) -> tuple[int, Any]:
    """Await every one of `aws` at once until the first ends: (its index, its result); the others are
    cancelled (and awaited). An error of the first to end is raised as itself."""
    async def one(i: int, aw: Awaitable[Any]) -> None:
        raise _Done(i, await aw)

    try:
        async with asyncio.TaskGroup() as tg:
            for i, aw in enumerate(aws):
                tg.create_task(one(i, aw))
    except BaseExceptionGroup as eg:
        leaves = _leaves(eg)
        done = [e for e in leaves if isinstance(e, _Done)]
        if done:
            return done[0].index, done[0].value
        raise leaves[0] from None
    raise RuntimeError("first_of: nothing to wait for")


def _leaves(eg: BaseExceptionGroup) -> list[BaseException]:
    out = []
    for e in eg.exceptions:
        out += _leaves(e) if isinstance(e, BaseExceptionGroup) else [e]
    return out


async def shielded(coro: Coroutine[Any, Any, T]) -> T:
    """Run `coro` to its end even if the caller is cancelled meanwhile (the cancellation is re-raised after it:
    a landing is never cut short by whoever cancelled the flight)."""
    async with asyncio.TaskGroup() as tg:
        task = tg.create_task(coro)
        try:
            return await asyncio.shield(task)
        except asyncio.CancelledError:
            await task
            raise
