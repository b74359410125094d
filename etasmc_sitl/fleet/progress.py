"""The law phase's progress on stderr: a tqdm bar on a terminal; otherwise (a pipe, a CI log) one plain line per
tenth of the mission, and never a carriage return."""

from __future__ import annotations

import asyncio
import sys
from collections.abc import Callable

PROGRESS_PERIOD_S = 0.5


async def show_progress(algorithm: str, total_s: float, mission_time: Callable[[], float | None],
                        status: Callable[[float], str]) -> None:
    """Until cancelled: `mission_time()` (None before it is known) against `total_s`, with `status(t)`."""
    tty = sys.stderr.isatty()
    bar = None
    if tty:
        from tqdm import tqdm

        bar = tqdm(total=round(total_s, 1), desc=f"{algorithm:>8}", unit="s", file=sys.stderr, leave=True,
                   bar_format="{desc} {bar} {n:.1f}/{total:.1f} s{postfix}", dynamic_ncols=True)
    next_line = 0.0
    try:
        while True:
            await asyncio.sleep(PROGRESS_PERIOD_S)
            t = mission_time()
            if t is None:
                continue
            t_m = min(total_s, max(0.0, t))
            text = status(t_m)
            if bar is not None:
                bar.n = round(t_m, 1)
                bar.set_postfix_str(text, refresh=False)
                bar.refresh()
            elif t_m >= next_line:
                sys.stderr.write(f"{algorithm}: {t_m:5.1f}/{total_s:.1f} s {text}\n")
                sys.stderr.flush()
                next_line = t_m + total_s / 10.0
    finally:
        if bar is not None:
            bar.close()
