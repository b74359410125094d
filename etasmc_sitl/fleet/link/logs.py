"""After the flight: every vehicle's latest ULog, downloaded with MAVSDK's LogFiles plugin (MAVLink's log
protocol: LOG_REQUEST_LIST / LOG_ENTRY, LOG_REQUEST_DATA / LOG_DATA), the same code for SITL and real
vehicles.

Only a vehicle that reports landed and disarmed is asked (PX4 closes its log at disarm). The latest log
is the entry with the highest id (PX4 numbers its logs oldest first). Each vehicle's download runs under
its own deadline, all at once; one that has no logs, refuses, or is too slow is reported, never raised:
a download never fails the flight. A file appears under its final name only when complete (MAVSDK writes
`NAME.part`, renamed on success; a cancelled download's part is deleted by MAVSDK).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from pathlib import Path
from typing import Any

from etasmc_sitl.fleet.link import vehicles as vh
from etasmc_sitl.runlog.ulog import ulog_relpath

log = logging.getLogger(__name__)

ENTRIES_TIMEOUT_S = 15.0     # MAVSDK itself gives up on LOG_REQUEST_LIST after about 7.5 s (6 retries)
CANCEL_TIMEOUT_S = 2.0


async def _latest_entry(v: vh.VehicleLink, timeout_s: float) -> Any:
    try:
        async with asyncio.timeout(timeout_s):
            entries = await v.log_files.get_entries()
    except TimeoutError:
        raise _NoLog(f"no answer to the log list request (LOG_REQUEST_LIST) within {timeout_s:g} s") from None
    except Exception as exc:
        if type(exc).__module__.startswith("mavsdk"):
            result = getattr(getattr(exc, "_result", None) or getattr(exc, "result", None), "name", None) or str(exc)
            raise _NoLog(f"no log list from the vehicle (LOG_REQUEST_LIST answered by MAVSDK result {result})") from None
        raise
    entries = [e for e in entries if e.size_bytes > 0]
    if not entries:
        raise _NoLog("the vehicle has no log files")
    return max(entries, key=lambda e: e.id)


class _NoLog(Exception):
    pass


async def download_latest(v: vh.VehicleLink, path: Path, timeout_s: float) -> dict[str, Any]:
    """Download `v`'s latest ULog to `path` under `timeout_s` (wall) in all; a dict for outcome.json:
    {"sysid", "path", "bytes", "id", "date", "wall_s"} or {"sysid", "path": None, "reason"}."""
    t = time.monotonic()
    path = Path(path)
    part = path.with_name(path.name + ".part")
    entry = None
    try:
        async with asyncio.timeout(timeout_s):
            entry = await _latest_entry(v, min(ENTRIES_TIMEOUT_S, timeout_s))
            log.info("vehicle %d: downloading log %d (%s, %d bytes) to %s", v.sysid, entry.id, entry.date,
                     entry.size_bytes, path)
            path.parent.mkdir(parents=True, exist_ok=True)
            last = -1.0
            async for _result, progress in v.log_files.download_log_file(entry, str(part)):
                if progress.progress >= last + 0.25:
                    last = progress.progress
                    log.info("vehicle %d: log %d %3.0f %%", v.sysid, entry.id, 100 * progress.progress)
        part.replace(path)
        return {"sysid": v.sysid, "path": path.name, "bytes": path.stat().st_size, "id": entry.id,
                "date": entry.date, "wall_s": round(time.monotonic() - t, 3)}
    except TimeoutError:
        reason = (f"download not finished within {timeout_s:g} s (--logs-timeout)" if entry is not None else
                  f"no log list within {timeout_s:g} s (--logs-timeout)")
        with contextlib.suppress(Exception):
            async with asyncio.timeout(CANCEL_TIMEOUT_S):
                await v.log_files.cancel_download_log_file()
    except _NoLog as exc:
        reason = str(exc)
    except asyncio.CancelledError:
        raise
    except Exception as exc:  # noqa: BLE001 - a failed download is reported, never fails the flight
        reason = f"download failed: {exc}"
    with contextlib.suppress(OSError):
        part.unlink(missing_ok=True)
    log.warning("vehicle %d: no ULog downloaded: %s", v.sysid, reason)
    return {"sysid": v.sysid, "path": None, "reason": reason}


async def download_all(links: dict[int, vh.VehicleLink], out: Path, algorithm: str, timeout_s: float,
                       landed: dict[int, bool]) -> dict[int, dict[str, Any]]:
    """follower -> what `download_latest` returned, for every follower (links[i] is follower i + 1's vehicle);
    a follower not reported landed and disarmed is not asked (its reason says so)."""
    async def one(i: int, v: vh.VehicleLink) -> dict[str, Any]:
        if not landed.get(i + 1, False):
            return {"sysid": v.sysid, "path": None,
                    "reason": "not downloaded: the vehicle did not report landed and disarmed"}
        rel = ulog_relpath(algorithm, v.sysid)
        result = await download_latest(v, Path(out) / rel, timeout_s)
        if result["path"] is not None:
            result["path"] = rel          # relative to the run folder
        return result

    async with asyncio.TaskGroup() as tg:
        tasks = {i: tg.create_task(one(i, links[i]), name=f"ulog-{links[i].sysid}") for i in sorted(links)}
    return {i + 1: t.result() for i, t in tasks.items()}
