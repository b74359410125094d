"""The links of one flight, opened and closed together: one MAVSDK instance per URL, every wanted vehicle found,
no stranger on the links, the ground tlog, and the motion-capture client when the positions come from one.

`async with connected(...) as conn:` yields the vehicles (`conn.fleet`, follower index -> VehicleLink) and the
mocap source; it raises `NotConnected` (with the phase it failed in) when a vehicle does not answer, an extra
vehicle answers, or the mocap system is silent: nothing has armed then.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import queue
import threading
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

from etasmc_sitl.errors import EtasmcError, LinkError
from etasmc_sitl.fleet.inputs import Fleet
from etasmc_sitl.fleet.interrupts import Stopper
from etasmc_sitl.fleet.link import vehicles as vh
from etasmc_sitl.fleet.link.capture import TlogCapture
from etasmc_sitl.fleet.link.mocap import MocapSource
from etasmc_sitl.fleet.lockstep import LockstepLoop
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.fleet.outcome import Phase

# MAVSDK 4.1 instances in one process: measured, with 20 the 20th spoke MAVLink 1 on its link and the process
# aborted at exit (free(): invalid pointer); 15 flew clean. A fleet with more links shares instances.
MAX_INSTANCES = 16
STRANGER_WAIT_S = 1.2      # every other vehicle on these links gets one heartbeat period (1 s) to show itself
CALL_THREADS_PER_VEHICLE = 4   # a command, a parameter, a setpoint and a log request of each vehicle at once


class NotConnected(EtasmcError):
    """The flight's links could not be made ready: `phase` says where, `refused` when the set-up is wrong."""

    def __init__(self, message: str, phase: Phase, refused: bool = False) -> None:
        super().__init__(message)
        self.phase, self.refused = phase, refused


class CallThreads(concurrent.futures.ThreadPoolExecutor):
    """The event loop's executor for MAVSDK's calls: a pool of daemon threads, at most `max_calls` (a call waits
    for a free one), and `shutdown` never waits. MAVSDK's blocking calls have no deadline of their own (ours is the
    awaiting side's): over a lossy link `LogFiles.get_entries` was seen never to return, and a ThreadPoolExecutor's
    shutdown, which asyncio's runner awaits when the flight's loop closes (and Python again at exit), then waited
    for it forever. A thread stuck in such a call is left to the process's end."""

    def __init__(self, max_calls: int) -> None:
        # (a ThreadPoolExecutor only because asyncio's set_default_executor takes nothing else; its own pool of
        # threads, which Python joins at exit, is never used: submit and shutdown are these)
        super().__init__(max_workers=1, thread_name_prefix="unused")
        self._max = max_calls
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._workers = 0
        self._idle = 0
        self._closed = False

    def submit(self, fn, /, *args, **kwargs) -> concurrent.futures.Future:
        if self._closed:
            raise RuntimeError("cannot schedule a MAVSDK call after the flight's executor shut down")
        future: concurrent.futures.Future = concurrent.futures.Future()
        with self._lock:
            self._jobs.put((future, fn, args, kwargs))
            if self._jobs.qsize() > self._idle and self._workers < self._max:
                self._workers += 1
                threading.Thread(target=self._work, name=f"mavsdk-call-{self._workers}", daemon=True).start()
        return future

    def _work(self) -> None:
        while True:
            with self._lock:
                self._idle += 1
            job = self._jobs.get()
            with self._lock:
                self._idle -= 1
            if job is None:
                return
            future, fn, args, kwargs = job
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn(*args, **kwargs))
            except BaseException as exc:  # noqa: BLE001 - handed to the awaiting side
                future.set_exception(exc)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Idle threads end; a busy one ends after its call, a stuck one never (it is a daemon): nothing waits."""
        with self._lock:
            self._closed = True
            if cancel_futures:
                while True:
                    try:
                        job = self._jobs.get_nowait()
                    except queue.Empty:
                        break
                    if job is not None:
                        job[0].cancel()
            for _ in range(self._workers):
                self._jobs.put(None)


def instances_for(n_links: int, mocap: bool) -> list[int]:
    """Which MAVSDK instance serves each of `n_links` links: its own (k) up to MAX_INSTANCES links; beyond, the
    links share MAX_INSTANCES instances round-robin. NotConnected (refused) for a mocap flight with more links:
    an instance sends the forwarded poses on every link it has."""
    if n_links <= MAX_INSTANCES:
        return list(range(n_links))
    if mocap:
        raise NotConnected(f"{n_links} links with motion capture: each needs a MAVSDK instance of its own (the poses "
                           f"are forwarded on every link of an instance), and MAVSDK 4.1 takes at most {MAX_INSTANCES} "
                           "in one process: fly at most that many followers, or put several vehicles on one link "
                           "(a radio) with positions from their own telemetry", Phase.CONNECT, refused=True)
    return [k % MAX_INSTANCES for k in range(n_links)]


@dataclass
class Connection:
    fleet: Fleet
    mocap: MocapSource | None
    capture: TlogCapture | None


@contextlib.asynccontextmanager
async def connected(mission: Mission, urls: list[str], sysids: list[int], followers: list[int], tlog_path,
                    *, stopper: Stopper, speed: float, on_tlog: Callable[[dict], None] = lambda _: None,
                    lockstep: tuple[str, int] | None = None, name: str = "ground") -> AsyncIterator[Connection]:
    """The links to the vehicles of `sysids` (follower `followers[k]` flies the vehicle of `sysids[k]`), with
    the ground tlog at `tlog_path` (None: none; `on_tlog({"path", "packets"})` when it closes). With `lockstep`
    (the simulator's side channel, host and port) the event loop must be a fleet.lockstep.LockstepLoop (the
    flight joins once its telemetry runs: `Flight.fly`)."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    vh.route_mavsdk_logs()
    # MAVSDK's asyncio API runs every call in the loop's default executor: Python's default (cores + 4 threads)
    # lets a fleet's calls that wait for an answer (commands, parameters) queue its setpoints behind them, late
    # in real time and, in lockstep, never sent while time waits for them
    asyncio.get_running_loop().set_default_executor(CallThreads(CALL_THREADS_PER_VEHICLE * len(sysids) + 4))
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with contextlib.AsyncExitStack() as links:
        capture = None
        if tlog_path is not None:     # closed last (entered first): after the MAVSDK instances stop; counted closed
            capture = TlogCapture(tlog_path)
            links.callback(lambda: on_tlog({"path": capture.path.name, "packets": capture.writer.packets}))
            links.enter_context(capture)
        serving = instances_for(len(urls), mission.positions.source == "mocap")
        instances = [await links.enter_async_context(Mavsdk(cfg)) for _ in range(max(serving, default=-1) + 1)]
        mavsdks = [instances[k] for k in serving]            # one per link where it can be: vh.connect
        try:
            via = [capture.tap(u) for u in urls] if capture else list(urls)    # a udpin link through the tlog's relay
            shared = {k for k in serving if serving.count(k) > 1}
            # (no forwarding fallback on a shared instance: it would forward one vehicle's link to the other's)
            forward = {v: capture.forward_url for u, v, k in zip(urls, via, serving)
                       if u in capture.fell_back and k not in shared} if capture else {}
            found = await stopper.run(vh.connect(mavsdks, via, sysids, mission.safety.connect_timeout_s,
                                                 forward_to=forward), Phase.CONNECT)
            shown = dict(zip(via, urls))
            for v in found.values():           # the link as the user named it, not the relay's loopback port
                v.url = ", ".join(shown[u] for u in v.url.split(", "))
            await stopper.run(asyncio.sleep(STRANGER_WAIT_S), Phase.CONNECT)
            extra = sorted(set(await vh.count_systems(mavsdks)) - set(sysids))
        except LinkError as exc:
            raise NotConnected(str(exc), Phase.CONNECT) from None
        if extra:
            raise NotConnected(f"{len(sysids)} followers are flown here (system ids {sysids}) but vehicles {extra} also "
                               "answer: refusing to fly with a follower count that does not match the vehicles",
                               Phase.CONNECT, refused=True)
        if lockstep is not None and not isinstance(asyncio.get_running_loop(), LockstepLoop):
            raise NotConnected("lockstep needs the flight to run on fleet.lockstep.LockstepLoop", Phase.CONNECT)
        async with contextlib.AsyncExitStack() as stack:
            source = None
            if mission.positions.source == "mocap":
                mc = mission.positions.mocap
                try:
                    source = await stack.enter_async_context(MocapSource(
                        mc.type, mc.client_config(), [mc.body(f, s) for f, s in zip(followers, sysids)], mc.frame,
                        speed=speed, connect_timeout_s=mc.connect_timeout_s))
                except LinkError as exc:           # the mocap system did not answer: nothing armed
                    raise NotConnected(str(exc), Phase.MOCAP) from None
            yield Connection(Fleet({f: found[s] for f, s in zip(followers, sysids)}), source, capture)
