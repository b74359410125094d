"""The pre-arm gate, the in-flight geofence and divergence watchdog, a pilot taking over, and identity
(`--sysids` order): each flown through real MAVSDK against the simulator process."""

from __future__ import annotations

import math
import re
import socket

import pandas as pd
import pytest
from fly_helpers import FlyProcess, edited_mission, int_wire, law_phase_started, long_form_up, outcomes, stop_record

from etasmc_sitl.cli import main
from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.simproc import running_sim
from etasmc_sitl.fleet.sitl import fly_all, write_spawn
from etasmc_sitl.runlog.flight import read_records

GCS_SYSID = 245                    # MAVSDK's ground station
PILOT_SYSID = 250                  # the pilot's own ground station (QGroundControl, a radio)
ARM = 400                          # MAV_CMD_COMPONENT_ARM_DISARM


def _kinematic(d: dict) -> None:
    d["sim"]["aircraft"] = "kinematic"


def _mav(sysid: int = PILOT_SYSID):
    from pymavlink.dialects.v20 import common as mavlink

    return mavlink, mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)


def _send(port: int, *encoded) -> None:
    mavlink, mav = _mav()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for make in encoded:
            s.sendto(make(mavlink, mav).pack(mav), ("127.0.0.1", port))


def _vehicle_port(ready: dict, instance: int) -> int:
    return ready["vehicles"][instance]["vehicle_port"]


# ------------------------------------------------------------------ the pre-arm gate
@pytest.mark.timeout(120)
def test_vehicles_far_from_their_slots_are_refused_before_arming(tmp_path, capsys):
    """The mission's reference point is 420 m north of where the vehicles really are (`fly --connect`, as
    to real vehicles): refused before anything arms, naming the distance, exit code 2; nothing flew."""
    true_mission = load_mission(edited_mission(tmp_path, _kinematic, name="true.toml"))
    spawn = write_spawn(true_mission, tmp_path / "spawn.toml")
    shifted = edited_mission(tmp_path, lambda d: (_kinematic(d), d["frame"].update(
        reference_lat_deg=d["frame"]["reference_lat_deg"] + 420.0 / 111_195.0)), name="shifted.toml")
    with running_sim(["--aircraft", "kinematic", "--speed", "2", "--spawn", str(spawn)], 3, tmp_path / "sim.log") as sim:
        code = main(["fly", str(shifted), "--algorithm", "proposed", "--connect", *sim.urls, "--no-progress",
                     "--out", str(tmp_path / "run")])
    captured = capsys.readouterr()
    assert code == 2, captured
    assert "etasmc-sitl fly: error: proposed: refused before arming" in captured.err
    (o,) = outcomes(tmp_path / "run")
    assert o["refused"] and not o["completed"] and o["phase"] == "gate"
    assert re.search(r"follower 1 \(sysid 1\): 4(19|20|21)\.\d m from its slot", o["reason"]), o["reason"]
    assert "pre-arm checks" in captured.out          # the table is shown with the refusal
    for v in sim.stopped["per_vehicle"]:
        assert not any(c["command"] == ARM for c in v["command_log"]), f"vehicle {v['sysid']} was asked to arm"
        assert not v["armed"]
    table = (tmp_path / "run" / "preflight-proposed.csv").read_text()
    assert "distance_to_slot_m" in table.splitlines()[0]


@pytest.mark.timeout(120)
def test_dry_run_prints_what_it_checked(tmp_path, capsys):
    mission = edited_mission(tmp_path, _kinematic)
    assert main(["fly", str(mission), "--dry-run", "--algorithm", "proposed", "--speed", "2", "--no-progress",
                 "--out", str(tmp_path / "run"), "--sysids", "2,3,1"]) == 0
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if line.strip().startswith("follower"))
    for col in ("sysid", "to slot m", "battery %", "mode", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_XY_VEL_MAX"):
        assert col in header, col
    rows = [line.split() for line in out.splitlines() if line.strip()[:1].isdigit() and len(line.split()) > 10]
    assert [(r[0], r[1]) for r in rows] == [("1", "2"), ("2", "3"), ("3", "1")]      # follower -> sysid
    assert "link udpin://" in out and "dry run" in out
    assert read_records(tmp_path / "run").empty          # nothing flew


@pytest.mark.timeout(120)
@pytest.mark.parametrize("param, wire, match", [
    ("COM_OBL_RC_ACT", 7, "COM_OBL_RC_ACT = 7 \\(Disarm\\)"),
    ("MPC_XY_VEL_MAX", 1.0, "MPC_XY_VEL_MAX = 1 m/s is below"),
])
def test_unsafe_px4_parameters_are_refused(tmp_path, param, wire, match):
    mission = load_mission(edited_mission(tmp_path, _kinematic))
    with running_sim(["--aircraft", "kinematic", "--speed", "2"], 3, tmp_path / "sim.log") as sim:
        def ptype(mavlink):
            return mavlink.MAV_PARAM_TYPE_INT32 if isinstance(wire, int) else mavlink.MAV_PARAM_TYPE_REAL32
        value = int_wire(wire) if isinstance(wire, int) else wire
        _send(_vehicle_port(sim.ready, 1),
              lambda mavlink, m: m.param_set_encode(2, 1, param.encode(), value, ptype(mavlink)))
        result = fly_all(mission, ["proposed"], tmp_path / "run", connect=sim.urls, progress=False)
    (o,) = result.outcomes
    assert o.refused, o.reason
    assert re.search(f"follower 2 \\(sysid 2\\): {match}", o.reason), o.reason
    assert not any(v["armed"] for v in sim.stopped["per_vehicle"])


@pytest.mark.timeout(120)
def test_an_empty_battery_is_refused(tmp_path):
    mission = load_mission(edited_mission(tmp_path, _kinematic))
    with running_sim(["--aircraft", "kinematic", "--speed", "2"], 3, tmp_path / "sim.log") as sim:
        _send(_vehicle_port(sim.ready, 2),
              lambda mavlink, m: m.param_set_encode(3, 1, b"SYS_FAILURE_EN", int_wire(1), mavlink.MAV_PARAM_TYPE_INT32),
              lambda mavlink, m: m.command_long_encode(3, 1, mavlink.MAV_CMD_INJECT_FAILURE, 0,
                                                       mavlink.FAILURE_UNIT_SYSTEM_BATTERY, mavlink.FAILURE_TYPE_OFF,
                                                       0, 0, 0, 0, 0))
        result = fly_all(mission, ["proposed"], tmp_path / "run", connect=sim.urls, progress=False)
    (o,) = result.outcomes
    assert o.refused and "follower 3 (sysid 3): battery 0 %" in o.reason, o.reason


# ------------------------------------------------------------------ in flight
@pytest.mark.timeout(180)
def test_the_geofence_ends_the_law_phase_and_lands(tmp_path):
    """A box that the leader's path leaves (x <= 0.5 while the path ends at 1.5): the formation follows it
    out, the flight stops there and every vehicle lands."""
    mission = edited_mission(tmp_path, lambda d: (_kinematic(d), d.setdefault("safety", {}).update(
        geofence_box=[[-6.0, 0.5], [-4.0, 4.0], [-1.0, 3.0]])))
    result = fly_all(load_mission(mission), ["proposed"], tmp_path / "run", speed=3.0, progress=False)
    (o,) = result.outcomes
    assert not o.completed and o.phase == "law"
    assert o.reason.startswith("geofence: follower") and "outside [safety] geofence_box" in o.reason
    assert all(o.landed.values()), o.landed
    rec = read_records(tmp_path / "run")
    assert rec["t_s"].max() < load_mission(mission).sequence.law_duration_s - 1.0   # it did end early


@pytest.mark.timeout(180)
def test_the_divergence_watchdog_ends_the_law_phase_and_lands(tmp_path):
    """Each follower starts 0.7-0.9 m from its slot; a watchdog set at 0.05 m for 0.5 s trips at once."""
    mission = edited_mission(tmp_path, lambda d: (_kinematic(d), d.setdefault("safety", {}).update(
        max_error_m=0.05, divergence_time_s=0.5)))
    result = fly_all(load_mission(mission), ["proposed"], tmp_path / "run", speed=3.0, progress=False)
    (o,) = result.outcomes
    assert not o.completed and o.reason.startswith("divergence: follower"), o.reason
    assert "more than 0.05 m from its slot for 0.5 s" in o.reason
    assert all(o.landed.values())


def _takeover(tmp_path, policy: str):
    """Fly with a long hover; once the law runs, the pilot of vehicle 2 switches it to Hold from their own
    ground station, as QGroundControl would. Returns the run folder and the stop record."""
    from etasmc_sitl.fleet.simproc import free_port_block

    def edit(d):
        _kinematic(d)
        long_form_up(d, 10.0 if policy == "continue" else 600.0)
        d.setdefault("safety", {})["takeover_policy"] = policy
    mission = edited_mission(tmp_path, edit)
    base, _ = free_port_block(3)
    out = tmp_path / "run"
    fly = FlyProcess([str(mission), "--speed", "2", "--algorithm", "proposed", "--out", str(out), "--no-progress",
                      "--base-port", str(base)])
    try:
        # MAVSDK ignores heartbeats without OFFBOARD for 3 s (wall) after offboard start (its start-up
        # grace, OffboardImpl::process_heartbeat): a pilot acting within that is still sent setpoints by
        # it for that long. The test's pilot acts after it: 7 s of law at speed 2 is 3.5 s of wall time.
        fly.wait_until(lambda: law_phase_started(out) and read_records(out)["t_s"].max() >= 7.0, 90,
                       "7 s of the law phase")
        _send(base + 40 + 1, lambda mavlink, m: m.command_long_encode(
            2, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3, 0, 0, 0, 0))
        fly.wait_line("taken over by its pilot", 60)
        # "hold": the others land and the run ends with vehicle 2 still in the pilot's hands (in the air);
        # "continue": the others fly the law phase to its end first
        code = fly.finish(120)
    finally:
        fly.kill()
    return fly, code, out


def _pilot_command(rec: dict) -> dict:
    """Vehicle 2's command log entry of the pilot's mode change (its vehicle and wall time)."""
    v2 = rec["per_vehicle"][1]
    return min((c for c in v2["command_log"] if c["src_system"] == PILOT_SYSID), key=lambda c: c["time_s"])


def _assert_no_command_after_the_pilot(rec: dict) -> None:
    v2 = rec["per_vehicle"][1]
    pilot = _pilot_command(rec)
    late = [c for c in v2["command_log"] if c["src_system"] == GCS_SYSID and c["time_s"] >= pilot["time_s"]]
    assert not late, f"the ground station commanded vehicle 2 after its pilot took over: {late}"
    # MAVSDK stops repeating setpoints at the first heartbeat without OFFBOARD, which the shim sends at the
    # mode change (and at 1 Hz of wall time after it). But a setpoint the law sent in the milliseconds between
    # MAVSDK hearing that heartbeat and the ground station's telemetry reporting the mode restarts MAVSDK's
    # repetition, which then ignores heartbeats for its 3 s start-up grace (docs/flight.md): seen once on a
    # quiet machine, 3.3 s. PX4 (and the shim) ignore offboard setpoints outside OFFBOARD. The bound: that
    # grace plus two heartbeat periods of wall time.
    for s in v2["setpoint_sources"]:
        if s["src_system"] == GCS_SYSID:
            assert s["last_wall_s"] < pilot["wall_s"] + 5.0, (s, pilot)


@pytest.mark.timeout(240)
def test_a_pilot_taking_over_gets_no_command_and_the_others_hold_and_land(tmp_path):
    fly, code, out = _takeover(tmp_path, "hold")
    assert code == 1, fly.err + fly.out
    (o,) = outcomes(out)
    assert o["taken_over"] == [2] and "taken over" in o["reason"] and "takeover_policy = 'hold'" in o["reason"]
    assert o["landed"]["1"] and o["landed"]["3"] and not o["landed"]["2"]
    rec = stop_record(out)
    _assert_no_command_after_the_pilot(rec)
    assert rec["per_vehicle"][1]["mode"] == "AUTO_LOITER" and rec["per_vehicle"][1]["armed"]


@pytest.mark.timeout(240)
def test_a_pilot_taking_over_with_policy_continue(tmp_path):
    fly, code, out = _takeover(tmp_path, "continue")
    assert code == 1, fly.err + fly.out      # not "completed": a vehicle left the formation
    (o,) = outcomes(out)
    assert o["taken_over"] == [2] and "taken over: follower 2 (sysid 2, HOLD)" in o["reason"]
    rec = read_records(out)
    duration = load_mission(out / "mission.toml").sequence.law_duration_s
    for f in (1, 3):            # the others flew the whole law phase
        assert rec[rec.follower == f]["t_s"].max() >= duration - 0.1
    assert rec[rec.follower == 2]["t_s"].max() < duration - 1.0
    _assert_no_command_after_the_pilot(stop_record(out))


# ------------------------------------------------------------------ identity
@pytest.mark.timeout(180)
def test_sysids_order_is_honoured_and_recorded(tmp_path):
    mission = load_mission(edited_mission(tmp_path, lambda d: (_kinematic(d), d["sequence"].update(
        form_up_s=3.0, hover_s=1.0))))
    result = fly_all(mission, ["proposed"], tmp_path / "run", speed=3.0, sysids=[3, 1, 2], progress=False)
    (o,) = result.outcomes
    assert o.completed, o.reason
    assert o.sysids == {1: 3, 2: 1, 3: 2}
    rec = read_records(tmp_path / "run")
    assert rec.groupby("follower")["sysid"].unique().map(list).to_dict() == {1: [3], 2: [1], 3: [2]}
    # follower 1 flew from its own spawn point (the vehicle with sysid 3 stood there)
    first = rec[rec.follower == 1].iloc[0]
    assert math.hypot(first.pos_x_m - mission.sim.spawn[0][0], first.pos_y_m - mission.sim.spawn[0][1]) < 0.3
    # the simulator's truth knows system ids only; fly gave it the same followers
    truth = pd.read_csv(tmp_path / "run" / "truth-proposed.csv")
    assert truth.groupby("sysid")["follower"].unique().map(list).to_dict() == {3: [1], 1: [2], 2: [3]}
    for name in ("summary.csv", "events.csv"):
        df = pd.read_csv(tmp_path / "run" / name)
        assert dict(zip(df.follower, df.sysid)) == {1: 3, 2: 1, 3: 2}, name
