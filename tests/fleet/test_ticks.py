"""The law's tick schedule (runner.TickSchedule), the extrapolation of a sample to a tick's time, a vehicle's
clock against the wall clock (vehicles.VehicleClock) and the telemetry rate a flight asks for
(links.telemetry_rate_hz): pure, without the simulator. `serve` below is the law task's loop (Flight._wait_tick, then take) driven by a
list of sample arrivals instead of the event loop: after every arrival (a burst of samples that arrive
together is handed over at once, as the telemetry pump drains its queue before the law task runs) whatever
is due is served, and between arrivals the schedule's own wake-up serves a tick whose sample is late."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from etasmc_sitl.fleet.links import GROUND_ODOMETRY_BUDGET_HZ, link_budgets, telemetry_rate_hz
from etasmc_sitl.fleet.clock import CATCH_UP_PERIODS, TickSchedule, extrapolate
from etasmc_sitl.fleet.clock import VehicleClock

PERIOD = 0.02          # the paper mission's 50 Hz law
SAMPLE = 0.01          # ODOMETRY at twice the law's rate


def stamps(n: int, t0: float = 12.34, dt: float = SAMPLE) -> list[float]:
    """Vehicle time stamps as the shim sends them: a clock summed step by step in floating point, truncated
    to whole microseconds (ODOMETRY's time_usec)."""
    out, t = [], t0
    for _ in range(n):
        out.append(int(t * 1e6) * 1e-6)
        t += dt
    return out


def serve(sched: TickSchedule, arrivals: list[tuple[float, float]], speed: float = 1.0) -> list[dict]:
    """Every tick served for these (stamp, arrival wall) samples, in order, until the last arrival; the clock
    taken to run at `speed` (vehicle s per wall s)."""
    out = []
    for n, (stamp, wall) in enumerate(arrivals):
        last = n + 1 == len(arrivals)
        nxt = wall if last else arrivals[n + 1][1]
        if nxt == wall and not last:
            continue                          # the rest of this burst arrives before the law task runs
        while True:
            if sched.due(stamp):
                late, at = False, wall
            else:
                wake = sched.wake_wall_s(stamp, wall, speed)
                if wake is None or wake >= nxt:
                    break
                late, at = True, wake
            k_before = sched.k
            k, t_k, dt = sched.take(stamp, extrapolated=late)
            out.append({"k": k, "t_s": t_k, "dt_s": dt, "late": late, "wall_s": at, "newest_s": stamp,
                        "skipped": k - k_before})
    return out


def test_on_time_samples_tick_every_period_without_a_skip():
    """ODOMETRY at 100 Hz, stamps truncated to microseconds (some 1 us before the grid), arriving 2 ms
    after their time: every tick k at t0 + k * 20 ms, from its own sample, none skipped."""
    s = stamps(2001)
    arrivals = [(t, 100.0 + n * SAMPLE + 0.002) for n, t in enumerate(s)]
    sched = TickSchedule(s[0], PERIOD, SAMPLE)
    ticks = serve(sched, arrivals)
    assert [t["k"] for t in ticks] == list(range(1001))
    np.testing.assert_allclose([t["t_s"] for t in ticks], s[0] + PERIOD * np.arange(1001), atol=1e-12)
    np.testing.assert_allclose([t["dt_s"] for t in ticks], PERIOD)
    assert sched.counts() == {"served": 1001, "skipped": 0, "extrapolated": 0, "caught_up": 0}


def test_truncated_stamps_are_their_ticks_samples():
    sched = TickSchedule(1.0, PERIOD, SAMPLE)
    sched.take(1.0)
    assert sched.due(1.02 - 1e-6)                       # 1 us before t_1: t_1's sample
    assert not sched.due(1.01)                          # the sample between two ticks
    assert sched.tolerance_s == pytest.approx(0.0025) and sched.horizon_s == pytest.approx(0.02)


def test_a_lost_sample_is_extrapolated_not_a_skipped_tick():
    """ODOMETRY at the law's rate (a link that cannot carry twice it): every 7th sample lost. Its tick is
    served half a sample period after its time, on the previous sample, and the next tick is on time."""
    s = stamps(501, t0=3.0, dt=PERIOD)
    arrivals = [(t, 50.0 + n * PERIOD + 0.003) for n, t in enumerate(s) if n % 7 != 6]
    sched = TickSchedule(s[0], PERIOD, PERIOD)
    ticks = serve(sched, arrivals)
    assert [t["k"] for t in ticks] == list(range(501))
    late = [t for t in ticks if t["late"]]
    assert [t["k"] for t in late] == [k for k in range(501) if k % 7 == 6]
    for t in late:                       # on the previous sample, one period old
        assert t["t_s"] - t["newest_s"] == pytest.approx(PERIOD, abs=2e-6)
        expected_wall = 50.0 + (t["k"] - 1) * PERIOD + 0.003 + PERIOD + 0.5 * PERIOD
        assert t["wall_s"] == pytest.approx(expected_wall, abs=3e-6)   # stamps truncated to us
    assert sched.skipped == 0


def test_a_stall_longer_than_the_horizon_skips_and_serves_only_the_newest_tick():
    """The vehicle's samples stop for 60 ms (a simulator starved), then arrive together. The first late tick
    is served on the last sample extrapolated (10 ms, within the 20 ms horizon); the next is not (30 ms
    past it): it waits. When the burst is in, only the newest tick due is served (t0 + 140 ms, the burst's
    newest sample 10 ms after it): tick 6 is skipped, never sent late after tick 5."""
    s = stamps(30, t0=0.0)
    arrivals = [(t, 10.0 + n * SAMPLE + 0.001) for n, t in enumerate(s) if n < 10]
    arrivals += [(s[n], 10.0 + 0.155) for n in range(10, 16)]
    arrivals += [(s[n], 10.0 + n * SAMPLE + 0.001) for n in range(16, 30)]
    sched = TickSchedule(s[0], PERIOD, SAMPLE)
    ticks = serve(sched, arrivals)
    ks = [t["k"] for t in ticks]
    assert ks == [0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12, 13, 14]
    by_k = {t["k"]: t for t in ticks}
    assert by_k[5]["late"] and by_k[5]["t_s"] - by_k[5]["newest_s"] == pytest.approx(0.01, abs=2e-6)
    assert not by_k[7]["late"] and by_k[7]["skipped"] == 1 and by_k[7]["dt_s"] == pytest.approx(2 * PERIOD)
    assert by_k[7]["newest_s"] - by_k[7]["t_s"] == pytest.approx(0.01, abs=2e-6)     # moved back 10 ms
    assert sched.counts() == {"served": 14, "skipped": 1, "extrapolated": 1, "caught_up": 0}


def test_a_ground_station_behind_its_samples_serves_every_tick_in_order():
    """The ground station stalls for 50 ms (4 ms of wall time is a law period at speed 5): the vehicle's
    samples pile up and are handed over together. Within CATCH_UP_PERIODS of the newest sample every tick is
    served in order, each for its own time (the law task reads that time's sample from the history), counted
    as caught up; dt stays one period. A stall longer than that skips to the newest tick due."""
    c = CATCH_UP_PERIODS
    n_samples = 2 * (30 + 2 * c + 8)
    s = stamps(n_samples, t0=0.0)
    second, second_end = 40, 40 + 2 * (c + 4) + 1           # samples 40.. handed over at once: c + 4 periods
    arrivals = [(t, 10.0 + n * SAMPLE + 0.001) for n, t in enumerate(s) if n < 10]
    arrivals += [(s[n], 10.0 + 0.151) for n in range(10, 16)]        # 0.10-0.15 s handed over at once
    arrivals += [(s[n], 10.0 + n * SAMPLE + 0.001) for n in range(16, second)]
    arrivals += [(s[n], 10.0 + (second_end - 1) * SAMPLE + 0.001) for n in range(second, second_end)]
    arrivals += [(s[n], 10.0 + n * SAMPLE + 0.001) for n in range(second_end, n_samples)]
    sched = TickSchedule(s[0], PERIOD, SAMPLE, catch_up_s=c * PERIOD)
    ticks = serve(sched, arrivals)
    ks = [t["k"] for t in ticks]
    by_k = {t["k"]: t for t in ticks}
    # the first stall: none skipped, dt one period; tick 5 on the sample before its own, tick 6 caught up
    assert ks[:20] == list(range(20))
    assert all(t["dt_s"] == pytest.approx(PERIOD) for t in ticks[1:20])
    assert by_k[5]["late"]
    assert [k for k in range(6, 8) if by_k[k]["newest_s"] > by_k[k]["t_s"] + PERIOD / 2] == [6]
    # the second: tick 20 (its sample, 0.40 s, is in the burst) is served on the one before; tick 21 waits, and
    # when the burst is in it is more than c periods behind the newest sample: the newest tick due
    newest = s[second_end - 1]
    due = math.floor((newest + sched.tolerance_s) / PERIOD)
    assert by_k[20]["late"] and 21 not in by_k
    assert by_k[due]["skipped"] == due - 21 and by_k[due]["dt_s"] == pytest.approx((due - 20) * PERIOD)
    assert ks[ks.index(due):] == list(range(due, (n_samples - 1) // 2 + 1))
    assert sched.skipped == due - 21 and sched.caught_up == 1 and sched.extrapolated == 2


def test_a_tick_stands_in_for_one_missing_sample_only():
    """Tick 1 (t = 20 ms) on the sample before its own (10 ms): served when the clock, run on from that
    sample's arrival at the measured rate, is half a sample period past t_1; on an older sample, not at all."""
    sched = TickSchedule(0.0, PERIOD, SAMPLE)
    sched.take(0.0)
    assert sched.wake_wall_s(0.01, 5.0, 1.0) == pytest.approx(5.0 + 0.01 + 0.005)
    assert sched.wake_wall_s(0.01, 5.0, 5.0) == pytest.approx(5.0 + 0.015 / 5.0)   # speed 5
    assert sched.wake_wall_s(0.01, 5.0, 2.5) == pytest.approx(5.0 + 0.015 / 2.5)   # a simulator at 2.5x only
    assert sched.stand_in_s == pytest.approx(0.0125)
    assert sched.wake_wall_s(0.0074, 5.0, 1.0) is None                             # 12.6 ms: two samples missing
    assert sched.wake_wall_s(0.0, 5.0, 1.0) is None


def test_extrapolate_by_the_measured_velocity_within_the_horizon():
    p, v = np.array([1.0, 2.0, 0.5]), np.array([2.0, -1.0, 0.0])
    np.testing.assert_allclose(extrapolate(p, v, 0.01, 0.02), [1.02, 1.99, 0.5])
    np.testing.assert_allclose(extrapolate(p, v, -0.01, 0.02), [0.98, 2.01, 0.5])   # a newer sample, moved back
    np.testing.assert_allclose(extrapolate(p, v, 0.5, 0.02), [1.04, 1.98, 0.5])     # clipped to the horizon
    np.testing.assert_allclose(extrapolate(p, np.full(3, np.nan), 0.01, 0.02), p)  # no velocity measured yet
    np.testing.assert_allclose(extrapolate(p, v, math.nan, 0.02), p)
    # several samples at once, each its own dt (the tick moves its own and its neighbours' samples together)
    np.testing.assert_allclose(extrapolate(np.stack([p, p, p]), np.stack([v, v, np.full(3, np.nan)]),
                                           [0.01, -0.03, 0.01], 0.02), [[1.02, 1.99, 0.5], [0.96, 2.02, 0.5], p])


def test_vehicle_clock_puts_one_vehicle_clock_on_another_and_measures_its_rate():
    """Two vehicles booted 3.2 s apart, their samples delayed 1 ms plus up to 6 ms of jitter: the leads
    differ by the boot offset to within the jitter's floor; none before the first sample. The rate is the
    speed factor's, and a simulator running at half of it is measured so."""
    rng = np.random.default_rng(1)
    speed = 5.0
    a, b = VehicleClock(speed), VehicleClock(speed)
    assert math.isnan(a.lead_s) and math.isnan(a.rate)
    for n in range(400):
        wall = 100.0 + n * 0.002                         # 10 ms of vehicle time at speed 5
        t_a = 7.0 + n * 0.01
        a.add(t_a, wall + 0.001 + rng.uniform(0, 0.006))
        b.add(t_a + 3.2, wall + 0.001 + rng.uniform(0, 0.006))
    assert b.lead_s - a.lead_s == pytest.approx(3.2, abs=speed * 0.001)
    assert a.rate == pytest.approx(speed, rel=0.05)
    slow = VehicleClock(speed)
    for n in range(100):
        slow.add(n * 0.01, 100.0 + n * 0.004)             # 10 ms of vehicle time per 4 ms of wall: 2.5x
    assert slow.rate == pytest.approx(2.5)
    # a window: a late clock (a slower simulator) is followed, not the best sample for ever
    for n in range(400, 440):
        a.add(7.0 + n * 0.01 - 1.0, 100.0 + n * 0.002 + 0.001)
    assert a.lead_s == pytest.approx(7.0 - 1.0 - 100.0 * speed - 0.001 * speed, abs=1e-9)


def test_telemetry_rate_twice_the_law_when_every_link_carries_it():
    udp = ["udpin://0.0.0.0:14540", "udpin://0.0.0.0:14541", "udpin://0.0.0.0:14542"]
    assert telemetry_rate_hz(udp, 3, 50.0) == 100.0                     # not limited
    # a cheap Wi-Fi bridge (ESP8266 on TELEM at 921600 baud): each vehicle its own, 100 Hz fits
    assert telemetry_rate_hz(udp, 3, 50.0, 92_160) == 100.0
    assert all(b.ok for b in link_budgets(udp, 3, 100.0, 92_160))
    # three vehicles on one bridge: 100 Hz does not fit in half of it, 50 Hz does
    assert telemetry_rate_hz(udp[:1], 3, 50.0, 92_160) == 50.0
    assert link_budgets(udp[:1], 3, 50.0, 92_160)[0].ok
    # a 57600 baud radio carries neither: the law's rate, which the gate then refuses
    assert telemetry_rate_hz(["serial:///dev/null:57600"], 1, 50.0) == 50.0
    assert not link_budgets(["serial:///dev/null:57600"], 1, 50.0)[0].ok
    # a simulator faster than real time: three vehicles at 100 Hz x speed 2 are 600 samples per wall second,
    # within the ground station's budget; at speed 3, 900 are not (MAVSDK dropped callbacks once in CI): the
    # law's rate
    assert GROUND_ODOMETRY_BUDGET_HZ == 600.0
    assert telemetry_rate_hz(udp, 3, 50.0, speed=2.0) == 100.0
    assert telemetry_rate_hz(udp, 3, 50.0, speed=3.0) == 50.0
    assert telemetry_rate_hz(udp, 3, 50.0, speed=5.0) == 50.0


@settings(max_examples=60, deadline=None)
@given(delays=st.lists(st.floats(0.0, 0.05), min_size=200, max_size=200),
       lost=st.sets(st.integers(1, 199), max_size=40), speed=st.sampled_from([1.0, 5.0]),
       catch_up_periods=st.sampled_from([math.nan, 1.0, CATCH_UP_PERIODS]))
def test_schedule_properties_under_any_jitter(delays, lost, speed, catch_up_periods):
    """Whatever the delays (0-50 ms of wall time, so samples overtake each other's arrival slots and bunch) and
    lost samples: the ticks served are on the grid, increasing; dt is the time between them; served +
    skipped is every tick up to the last; a tick from data had its sample, an extrapolated one a sample
    within the horizon; a tick served while a later tick's sample is in (caught up) is at most `behind_s` before
    the newest sample, and counted."""
    s = stamps(200, t0=2.0)
    arrivals = sorted(((t, 10.0 + n * SAMPLE / speed + delays[n]) for n, t in enumerate(s) if n not in lost),
                      key=lambda a: a[1])
    newest, kept = -math.inf, []
    for stamp, wall in arrivals:                      # the law sees the newest stamp: older ones change nothing
        newest = max(newest, stamp)
        kept.append((newest, wall))
    # the law starts on the newest sample when it first runs (ticker.run: inputs.newest), i.e. after the first
    # burst of arrivals at one wall time (hypothesis found a start where a later sample tied the first one's arrival)
    first = next(n for n, (_, wall) in enumerate(kept) if n + 1 == len(kept) or kept[n + 1][1] != wall)
    kept = kept[first:]
    sched = TickSchedule(kept[0][0], PERIOD, SAMPLE, catch_up_s=catch_up_periods * PERIOD)
    ticks = serve(sched, kept, speed)
    ks = [t["k"] for t in ticks]
    assert ks == sorted(set(ks)) and ks[0] == 0
    for prev, t in zip(ticks, ticks[1:]):
        assert t["dt_s"] == pytest.approx((t["k"] - prev["k"]) * PERIOD)
    assert sched.served + sched.skipped == ks[-1] + 1
    for t in ticks:
        assert t["t_s"] == pytest.approx(kept[0][0] + t["k"] * PERIOD)
        if t["late"]:
            assert 0 < t["t_s"] - t["newest_s"] <= sched.stand_in_s + 1e-9
        else:
            assert t["newest_s"] >= t["t_s"] - sched.tolerance_s
        assert t["newest_s"] - t["t_s"] <= sched.behind_s + sched.tolerance_s + 1e-9
    caught = [t for t in ticks if t["newest_s"] >= t["t_s"] + PERIOD - sched.tolerance_s]
    assert sched.caught_up == len(caught)


# ------------------------------------------------------------------ vehicle-time deadlines
def _links(n: int):
    from etasmc_sitl.fleet.link.vehicles import VehicleLink
    links = [VehicleLink(sysid=i + 1, system=None, action=None, telemetry=None, offboard=None) for i in range(n)]
    for v in links:
        v.latest.time_s = 100.0
    return links


async def _advance(links, step_s: float, until) -> None:
    """The vehicles' clocks moved by `step_s` per event-loop turn (a simulator at any speed), until `until()`."""
    import asyncio
    while not until():
        for v in links:
            v.latest.time_s += step_s
        await asyncio.sleep(0)


@pytest.mark.asyncio
async def test_a_take_off_deadline_is_vehicle_time_not_a_wall_guess():
    """A simulator much slower than its speed factor still gets the vehicle time it was promised: the
    predicate that turns true after 3 s of vehicle time is awaited although that takes many wall polls."""
    import asyncio

    from etasmc_sitl.fleet.timebase import wait_until_vehicle_time
    links = _links(2)
    done = lambda: links[0].latest.time_s >= 103.0      # noqa: E731
    clock = asyncio.ensure_future(_advance(links, 0.001, done))
    await wait_until_vehicle_time(done, links, 5.0, "the climb", silence_wall_s=60.0, max_wall_s=60.0,
                                  poll_s=0.0)
    await clock


@pytest.mark.asyncio
async def test_a_vehicle_time_deadline_names_what_and_how_long():
    import asyncio

    from etasmc_sitl.errors import LinkError
    from etasmc_sitl.fleet.timebase import wait_until_vehicle_time
    links = _links(2)
    links[1].latest.time_s = None              # one vehicle never heard from: the other's clock counts
    stop = asyncio.Event()
    clock = asyncio.ensure_future(_advance(links[:1], 0.01, stop.is_set))
    with pytest.raises(LinkError, match=r"timed out after 2 s of vehicle time .* waiting for the climb"):
        await wait_until_vehicle_time(lambda: False, links, 2.0, "the climb", silence_wall_s=60.0,
                                      max_wall_s=60.0, poll_s=0.0)
    stop.set()
    await clock
    # no clock moves at all: silence ends the wait, and says so
    with pytest.raises(LinkError, match=r"no telemetry for 0.05 s \(wall\), 0 of 2 s of vehicle time into waiting"):
        await wait_until_vehicle_time(lambda: False, links, 2.0, "the climb", silence_wall_s=0.05,
                                      max_wall_s=60.0, poll_s=0.005)


def test_a_late_tick_reads_its_own_time_sample_from_the_history():
    """Latest.sample_at: the newest sample stamped at or before the tick's time (a stamp truncated 1 us early
    included), the oldest kept for a time before the history, none before the first sample; the history
    keeps HISTORY_SAMPLES."""
    from etasmc_sitl.fleet.link.telemetry import HISTORY_SAMPLES, Latest, Sample

    lt = Latest()
    assert lt.sample_at(1.0) is None
    for n in range(HISTORY_SAMPLES + 4):
        t = round(1.0 + n * SAMPLE, 6) - (1e-6 if n % 3 == 0 else 0.0)
        lt.history.append(Sample(t, np.array([n, 0.0, 0.0]), (1.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), 50.0 + n * SAMPLE))
    assert len(lt.history) == HISTORY_SAMPLES
    assert lt.sample_at(1.10, tolerance_s=0.25 * SAMPLE).pos_ned_m[0] == 10
    assert lt.sample_at(1.105, tolerance_s=0.25 * SAMPLE).pos_ned_m[0] == 10      # between two: the earlier
    assert lt.sample_at(1.12, tolerance_s=0.25 * SAMPLE).pos_ned_m[0] == 12       # stamped 1 us before: its own
    assert lt.sample_at(0.5).pos_ned_m[0] == 4                                    # before the history: the oldest
    assert lt.sample_at(9.0).pos_ned_m[0] == HISTORY_SAMPLES + 3                  # after: the newest
    np.testing.assert_allclose(lt.history[-1].vel_ned_m_s, [1.0, 0.0, 0.0])
