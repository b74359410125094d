"""Interpreter settings for the law phase, each a context manager that puts things back.

`frozen_garbage`: a full garbage collection of this process's millions of long-lived objects (numpy, MAVSDK,
pandas...) stalls the event loop for 0.1-0.3 s (more on a loaded machine): in the law phase at speed 5 that is
0.5-1.5 s of vehicle time without a tick. So collect once while every vehicle is still on the ground, then keep
those objects out of later collections until the flight ends.

`switch_interval`: the GIL switch interval in the law phase: the threads beside the event loop (MAVSDK's
callbacks, the recorder's parquet writer) otherwise hold the GIL for up to 5 ms at a time (Python's default),
more than a law period at speed 5 (4 ms of wall time); measured at speed 5 on a loaded 2-core machine, 1 ms
halved the ticks skipped (186 -> 86 of 1000 per follower, three flights each).
"""

from __future__ import annotations

import contextlib
import gc
import sys

LAW_SWITCH_INTERVAL_S = 0.001


@contextlib.contextmanager
def frozen_garbage():
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


@contextlib.contextmanager
def switch_interval(seconds: float = LAW_SWITCH_INTERVAL_S):
    before = sys.getswitchinterval()
    sys.setswitchinterval(min(before, seconds))
    try:
        yield
    finally:
        sys.setswitchinterval(before)
