"""End to end over an impaired link (the paper's cheap Wi-Fi): the JSBSim QAV250s behind the PX4 shim, real
MAVSDK, 100 ms one-way latency and 5 % datagram loss each way, at speed 1 (latency is the network's: wall
time). The flight gets through take-off, offboard, the law phase and landing; benchmarks/faults.py runs the
whole impairment matrix with several seeds."""

from __future__ import annotations

import json

import pytest
from fly_helpers import edited_mission, fly_lockstep_at_speeds

from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.sitl import fly_all
from etasmc_sitl.runlog.flight import read_records


@pytest.mark.timeout(240)
def test_latency_and_loss_do_not_stop_the_sequence_in_real_time(tmp_path):
    """The rehearsal of a bad link (fly --realtime): the impairment on the wall clock, as the network's."""
    mission = load_mission(edited_mission(tmp_path, lambda d: (
        d["sim"].update(latency_ms=100.0, loss=0.05),
        d["sequence"].update(form_up_s=3.0, hover_s=2.0))))
    # no ULogs: their download over this link took 40 % of the test's wall time, and is not what is rehearsed here
    result = fly_all(mission, ["proposed"], tmp_path / "run", speed=1.0, progress=False, lockstep=False, logs=False)
    (o,) = result.outcomes
    assert o.completed, o.reason
    assert o.clock == "realtime"
    assert all(o.landed.values()), o.final
    rec = read_records(tmp_path / "run")
    assert rec.groupby("follower")["t_s"].max().min() >= mission.sequence.law_duration_s - 0.1
    # the impairment was really applied: datagrams were dropped both ways
    stop = json.loads((tmp_path / "run" / "sim-proposed.json").read_text())
    assert stop["dropped"] > 0


@pytest.mark.timeout(240)
def test_a_lossy_jittery_links_impairment_in_lockstep_is_vehicle_time_and_the_flight_repeats_at_another_speed(
        tmp_path):
    """Issue 22, item 2: over a link with latency, jitter and loss the flight flies lockstep (each message's draw
    keyed by the seed, its content without wall-clock stamps and its vehicle time; MAVSDK's setpoint repetition
    modelled in vehicle time, the ground station's own repetition on a timer of the vehicles' clock), and at speed
    max and at speed 3 it gives every follower the same events and errors to the last bit; the simulator never left
    lockstep for real time, and the link did lose messages."""
    mission = load_mission(edited_mission(tmp_path, lambda d: (
        d["sim"].update(latency_ms=50.0, jitter_ms=10.0, loss=0.05),
        d["sequence"].update(form_up_s=3.0, hover_s=2.0))))
    def lossy(stop: dict) -> None:
        assert stop["dropped"] > 100, stop["dropped"]                        # 5 % of the link's messages

    fly_lockstep_at_speeds(mission, tmp_path, check=lossy)


def test_an_impaired_link_flies_lockstep_and_real_vehicles_real_time(tmp_path):
    from etasmc_sitl.fleet.sitl import clock_of

    for change in ({"loss": 0.05}, {"jitter_ms": 10.0}, {}):
        mission = load_mission(edited_mission(tmp_path, lambda d, c=change: d["sim"].update(latency_ms=50.0, **c)))
        assert clock_of(mission, None, False, None) == "lockstep"
        assert clock_of(mission, None, False, False) == "realtime"          # --realtime
        assert clock_of(mission, ["udpin://0.0.0.0:14540"], False, None) == "realtime"
    assert clock_of(mission, None, True, None) == "lockstep"                # decentralized too
    assert clock_of(mission, None, True, False) == "realtime"
