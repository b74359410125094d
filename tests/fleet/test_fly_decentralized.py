"""`fly --decentralized` end to end: one `etasmc-sitl follower` process per follower, each with its own MAVSDK
link to its own vehicle, the states over Zenoh on loopback, the ground station starting, watching and landing.
Real processes, real MAVSDK, real Zenoh, the simulator as a child process.

A flight here is five processes (the simulator, the ground station, three followers). The flights of the law fly
lockstep (every follower process and the ground station are participants: a stall of the host delays the flight
without changing it), at speed max. The tests of processes killed fly real time at speed 1: at speed 4 a follower
stalled for 250 ms of wall time missed PX4's COM_OF_LOSS_T (1 s of vehicle time) and its neighbours' 1 s timeout
on a loaded CI run."""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
from pathlib import Path

import pytest
from fly_helpers import FlyProcess, alive, edited_mission, fly_lockstep_at_speeds, outcomes, stop_record, wait_for

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.onboard import check_decentralized
from etasmc_sitl.fleet.sitl import fly_all
from etasmc_sitl.runlog.flight import read_events, read_records


def _quick(d: dict) -> None:
    """The paper's graph on the kinematic stand-in, no wind, a short sequence."""
    d["sim"]["aircraft"] = "kinematic"
    d["sim"]["wind"] = ""
    d["sequence"].update(form_up_s=2.0, hover_s=1.0)


def journal(out: Path, algorithm: str = "proposed") -> list[dict]:
    path = out / f"decentral-{algorithm}.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.endswith("}")]


@pytest.mark.timeout(300)
def test_event_broadcast_over_an_impaired_mesh_flies_lockstep_repeats_at_another_speed_and_every_message_is_accounted_for(tmp_path):
    """Event-triggered broadcast, 10 % of the middleware's messages lost and 5 +- 2 ms of latency on every link
    into a follower, in lockstep (every follower process and the ground station participants): at speed max and
    at speed 3 the flight completes, lands, and gives every follower the same events and errors to the last bit,
    the same messages lost on every link (the draws keyed by sender and number, in vehicle time); follower 2, whom
    no one hears (the paper's graph), sends no state; the others send fewer than one a tick; each follower's
    received plus dropped states are exactly what its neighbours sent; the followers reach each other directly
    (each has the other two and the ground station as peers); the records and the summary say the same."""
    def edit(d: dict) -> None:
        _quick(d)
        d["communication"] = {"mode": "event", "c0_m": 0.02}
        d["mesh"] = {"loss": 0.1, "latency_ms": 5.0, "jitter_ms": 2.0, "seed": 3}

    mission = load_mission(edited_mission(tmp_path, edit))
    meshes = []

    def accounted(_stop: dict, o: dict) -> None:
        assert all(o["landed"].values()) and sorted(o["landed"]) == ["1", "2", "3"]
        assert {f: p["returncode"] for f, p in o["processes"].items()} == {"1": 0, "2": 0, "3": 0}
        mesh = o["mesh"]
        states_sent = {f: mesh[f]["sent"].get("state", {"messages": 0})["messages"] for f in mesh}
        for f in mesh:
            got = mesh[f]["received"].get("state", {"messages": 0})["messages"] + mesh[f]["dropped"].get("state", 0)
            # every state reaches every other peer (a follower that does not hear it drops it unread)
            assert got == sum(states_sent[g] for g in mesh if g != f), (f, got, states_sent)
            assert mesh[f]["peers"] == 3, mesh[f]
        assert sum(m["dropped"].get("state", 0) for m in mesh.values()) > 0
        meshes.append({f: (m["sent"], m["received"], m["dropped"]) for f, m in mesh.items()})

    summaries = fly_lockstep_at_speeds(mission, tmp_path, check=accounted, decentralized=True)
    assert meshes[0] == meshes[1]                        # the same messages sent, received and lost at both speeds

    out = tmp_path / "run-inf"
    (o,) = outcomes(out)
    records = read_records(out)
    ticks = records.groupby("follower").size()
    sent = records.groupby("follower")["broadcast"].sum()
    assert sent[2] == 0 and o["broadcasts"]["2"] == 0
    for f in (1, 3):
        assert 0 < sent[f] < ticks[f] and o["broadcasts"][str(f)] == sent[f]
    assert summaries[0]["broadcasts"].to_dict() == {1: sent[1], 2: 0, 3: sent[3]}
    events = read_events(out)
    assert events.groupby("follower").size().to_dict() == {f: o["events"][str(f)] for f in (1, 2, 3)}


@pytest.mark.timeout(300)
def test_alg37_with_continuous_communication_sends_its_state_every_tick(tmp_path):
    """The baseline flown decentralized, continuous: every tick of a follower someone hears is a broadcast, and
    its neighbours received every one (no impairment, loopback)."""
    mission = load_mission(edited_mission(tmp_path, _quick))        # [communication] defaults to continuous
    out = tmp_path / "run"
    fly_all(mission, ["alg37"], out, speed=math.inf, progress=False, logs=False, tlog=False, decentralized=True)
    (o,) = outcomes(out)
    assert o["completed"], o["reason"]
    records = read_records(out)
    for f, heard in ((1, True), (2, False), (3, True)):
        r = records[records["follower"] == f]
        assert len(r) > 100 and bool(r["broadcast"].all()) is heard and bool(r["broadcast"].any()) is heard
    sent = {f: o["mesh"][f]["sent"]["state"]["messages"] for f in ("1", "3")}
    assert o["mesh"]["2"]["received"]["state"]["messages"] == sent["1"] + sent["3"]
    assert o["mesh"]["1"]["received"]["state"]["messages"] == sent["3"]
    assert o["mesh"]["1"]["dropped"] == {} and o["mesh"]["2"]["dropped"] == {}


@pytest.mark.timeout(420)
@pytest.mark.parametrize("clock", ["realtime", pytest.param("lockstep", marks=pytest.mark.slow)])
def test_a_follower_process_killed_mid_flight_fails_over_its_neighbour_holds_and_the_rest_land(tmp_path, clock):
    """Follower 1's process is killed (SIGKILL) in its law phase. Its vehicle, without setpoints, is taken by PX4's
    offboard-loss failsafe (the simulator records it), then the ground station lands it over a link of its own.
    Follower 2, who hears 1, flies on on 1's last state for [safety] neighbour_timeout_s, then holds and lands;
    follower 3, who hears only the leader, flies on until the ground station's land command (Ctrl-C). In lockstep
    (slow set) the killed process is a silent participant: after [sim] lockstep_silence_s of wall time the
    simulator leaves lockstep, and the rest happens in real time, as in the real-time flight."""
    def edit(d: dict) -> None:
        _quick(d)
        d["sequence"]["form_up_s"] = 600.0          # the flight cannot end by itself while the test acts
        d["communication"] = {"mode": "event", "c0_m": 0.02}
        # a neighbour is stale after two status periods plus 0.2 s of wall time (0.4 s at speed 1): on for 1.6 s more
        d["safety"] = {"neighbour_timeout_s": 2.0}

    path = edited_mission(tmp_path, edit)
    out = tmp_path / "run"
    # what is tested is PX4's failsafe and the neighbours' timeout on a process gone: real time (in lockstep,
    # once the simulator has left it for the silent process)
    p = FlyProcess([str(path), "--decentralized", *(["--realtime"] if clock == "realtime" else []), "--algorithm",
                    "proposed", "--speed", "1", "--no-progress", "--no-logs", "--out", str(out)])
    try:
        def status(f: int, phase: str):
            return next((e for e in journal(out) if e["kind"] == "status" and e["follower"] == f
                         and e["phase"] == phase), None)

        p.wait_until(lambda: status(1, "law") and status(2, "law"), 180, "followers 1 and 2 in their law phase")
        # and follower 2 has ticked on follower 1's broadcasts: its records are on disk
        p.wait_until(lambda: any((out / "records.parquet").glob("part-proposed-f2-*.parquet")), 120,
                     "follower 2's first records")
        pid = next(e["pid"] for e in journal(out) if e["kind"] == "process" and e["follower"] == 1)
        os.kill(pid, signal.SIGKILL)
        p.wait_until(lambda: any(e["kind"] == "exit" and e["follower"] == 2 for e in journal(out)), 120,
                     "follower 2's process to end (held, landed)")
        p.wait_until(lambda: any(e["kind"] == "ground_landing" for e in journal(out)), 120,
                     "the ground station's landing of follower 1's vehicle")
        assert alive(p.proc.pid)
        assert status(3, "law") and not any(e["kind"] == "exit" and e["follower"] == 3 for e in journal(out))
        p.proc.send_signal(signal.SIGINT)
        code = p.finish(180)
    finally:
        p.kill()
    assert code == 130, p.err[-3000:]

    (o,) = outcomes(out)
    assert not o["completed"]
    assert o["processes"]["1"]["signal"] == "SIGKILL" and o["processes"]["1"]["phase"] == "law"
    landing = o["processes"]["1"]["ground_landing"]
    assert landing["failsafe_mode"] == "HOLD" and landing["sent"] and landing["landed"], landing
    assert "follower 1: its process ended (SIGKILL)" in o["reason"], o["reason"]
    assert "held" in o["reason"] and "follower 2" in o["reason"], o["reason"]
    assert all(o["landed"].values()), o["landed"]

    f2 = json.loads((out / "followers" / "proposed-f2.json").read_text())
    f3 = json.loads((out / "followers" / "proposed-f3.json").read_text())
    assert "held" in f2["reason"] and f2["landed"]["2"], f2["reason"]
    assert f3["interrupted"] == "the ground station's land command" and f3["landed"]["3"], f3

    stop = stop_record(out)
    v1 = next(v for v in stop["per_vehicle"] if v["sysid"] == 1)
    assert v1["offboard_losses"], v1                        # PX4's failsafe took it before the ground station
    assert not v1["armed"] and v1["landed"], v1
    if clock == "lockstep":
        assert o["clock"].startswith("lockstep, then realtime from") and "f1 silent" in o["clock"], o["clock"]
        assert "f1 silent" in stop["lockstep"]["left"]["reason"], stop["lockstep"]

    # follower 2 flew on follower 1's last state for the timeout, then stopped ticking (it held)
    rec = read_records(out)
    r2 = rec[rec["follower"] == 2]
    stale = r2[r2["stale_neighbours"] > 0]
    assert len(stale) > 0
    # ... for the timeout less the stale limit (1.6 s here), within the wall time's jitter; never longer than it
    assert 0.5 < stale["t_s"].max() - stale["t_s"].min() < 2.0
    assert rec[rec["follower"] == 3]["t_s"].max() > r2["t_s"].max()    # follower 3 flew on after 2 held


@pytest.mark.asyncio
@pytest.mark.timeout(300)
async def test_the_ground_station_killed_leaves_every_follower_to_hold_and_land_on_its_own(tmp_path):
    """The ground station (fly --decentralized --connect, the simulator started here) is killed (SIGKILL) once
    every follower flies its law: the followers run on (their own sessions), lose the leader for [safety]
    neighbour_timeout_s, hold and land their vehicles, and write their outcomes; every vehicle ends on the ground,
    disarmed."""
    from etasmc_sitl.fleet.simproc import Simulator
    from etasmc_sitl.fleet.sitl import sim_args

    def edit(d: dict) -> None:
        _quick(d)
        d["sequence"]["form_up_s"] = 600.0

    path = edited_mission(tmp_path, edit)
    out = tmp_path / "run"
    pids: list[int] = []
    args = sim_args(load_mission(path), tmp_path, 1.0, "proposed")        # as fly starts it (spawn points)
    async with Simulator(args, 3, tmp_path / "sim.log") as sim:
        p = FlyProcess([str(path), "--decentralized", "--connect", *sim.urls, "--algorithm", "proposed",
                        "--no-progress", "--no-logs", "--out", str(out)])
        try:
            def all_in_law() -> bool:
                law = {e["follower"] for e in journal(out) if e["kind"] == "status" and e["phase"] == "law"}
                return law == {1, 2, 3}

            await asyncio.to_thread(p.wait_until, all_in_law, 180, "every follower in its law phase")
            pids = [e["pid"] for e in journal(out) if e["kind"] == "process"]
            p.kill()                                           # SIGKILL: no land command, no goodbye
            await asyncio.to_thread(wait_for, lambda: all((out / "followers" / f"proposed-f{f}.json").is_file()
                                                          for f in (1, 2, 3)), 120, "every follower's outcome")
            await asyncio.to_thread(wait_for, lambda: not any(alive(q) for q in pids), 30, "the followers to exit")
        finally:
            p.kill()
            for q in pids:
                if alive(q):
                    os.kill(q, signal.SIGKILL)
    for f in (1, 2, 3):
        o = json.loads((out / "followers" / f"proposed-f{f}.json").read_text())
        assert not o["completed"] and "the virtual leader (the ground station) silent" in o["reason"], o["reason"]
        assert o["landed"][str(f)], o
    for v in sim.stopped["per_vehicle"]:
        assert not v["armed"] and v["landed"], v


@pytest.mark.timeout(180)
def test_a_vehicle_far_from_its_slot_is_refused_by_its_own_follower_and_nothing_arms(tmp_path):
    """Follower 2's vehicle stands 5 m from its slot: its follower's pre-arm gate refuses it, the ground station
    sees a follower end before every follower is ready and lands the others (none armed yet): exit 2, the reason
    names the vehicle and the distance, and no vehicle received an arm command."""
    def edit(d: dict) -> None:
        _quick(d)
        d["sim"]["spawn"][1] = [d["sim"]["spawn"][1][0] + 5.0, d["sim"]["spawn"][1][1]]

    out = tmp_path / "run"
    p = FlyProcess([str(edited_mission(tmp_path, edit)), "--decentralized", "--algorithm", "proposed",
                    "--no-progress", "--no-logs", "--out", str(out)])
    assert p.finish(150) == 2, p.err[-3000:]
    (o,) = outcomes(out)
    assert o["refused"] and not o["completed"]
    assert "follower 2 (sysid 2)" in o["reason"] and "from its slot" in o["reason"], o["reason"]
    for v in stop_record(out)["per_vehicle"]:
        assert not v["armed"] and all(c["command"] != 400 for c in v["command_log"]), v      # MAV_CMD_COMPONENT_ARM_DISARM


def test_a_decentralized_flight_refuses_what_it_cannot_do(tmp_path):
    mocap = load_mission(edited_mission(tmp_path, _quick, base="paper_experiment_mocap"))
    with pytest.raises(ConfigError, match="positions"):
        check_decentralized(mocap)

    def by_follower(d: dict) -> None:
        d["frame"] = {"mode": "home_offsets", "reference_follower": 1}

    with pytest.raises(ConfigError, match="reference"):
        check_decentralized(load_mission(edited_mission(tmp_path, by_follower, name="r.toml")))

    def bad(d: dict) -> None:
        d["mesh"] = {"loss": 1.5}

    with pytest.raises(ConfigError, match=r"\[mesh\] loss"):
        load_mission(edited_mission(tmp_path, bad, name="b.toml"))


def test_fly_says_communication_is_for_decentralized_flights(tmp_path):
    p = FlyProcess([str(edited_mission(tmp_path, _quick)), "--communication", "event", "--out", str(tmp_path / "r")])
    assert p.finish(60) == 2
    assert "--communication is for --decentralized" in p.err
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())
