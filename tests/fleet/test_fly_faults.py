"""Faults: a mission that cannot fly is refused before anything arms; a signal mid-flight lands every
vehicle, waits for touchdown and disarm, stops the simulator after that and keeps a complete record;
the simulator never outlives `fly`; a dead simulator or a silent vehicle ends the run with a clear
message. Every signal is sent at a known phase (the law's first records on disk, a line on stderr),
into flights that cannot end on their own first (the leader hovers for 600 s)."""

from __future__ import annotations

import json
import os
import signal
import socket
import time
from pathlib import Path

import pandas as pd
import pytest
from fly_helpers import (MISSIONS, FlyProcess, alive, children, edited_mission, int_wire, law_phase_started,
                         long_form_up, outcomes, stop_record, wait_for)

from etasmc_sitl.cli import main
from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.simproc import running_sim
from etasmc_sitl.fleet.sitl import fly_all
from etasmc_sitl.runlog.flight import read_records


def test_unknown_key_refused_before_anything_starts(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((MISSIONS / "paper_experiment_nowind.toml").read_text() + "\nsped = 3\n")
    assert main(["fly", str(bad), "--out", str(tmp_path / "run")]) == 2
    assert "unknown key 'sped'" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_graph_without_spanning_tree_refused(tmp_path, capsys):
    text = (MISSIONS / "paper_experiment_nowind.toml").read_text().replace("leader = [1, 1, 1]", "leader = [0, 0, 0]")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    assert main(["fly", str(bad), "--out", str(tmp_path / "run")]) == 2
    assert "the leader does not reach followers [1, 2, 3]" in capsys.readouterr().err


def _heartbeats_armed(sock: socket.socket) -> bool:
    """Drain the GCS heartbeats the simulator sent; True if any says armed."""
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    armed = False
    sock.setblocking(False)
    while True:
        try:
            data = sock.recv(65535)
        except BlockingIOError:
            return armed
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() == "HEARTBEAT" and msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                armed = True


@pytest.mark.timeout(120)
def test_follower_count_mismatch_refused_before_arming(tmp_path):
    mission = load_mission(MISSIONS / "paper_experiment_nowind.toml")      # 3 followers
    with running_sim(["--aircraft", "kinematic", "--speed", "2"], 4, tmp_path / "sim.log") as sim:
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs.bind(("127.0.0.1", sim.ready["gcs_port"]))
        try:
            result = fly_all(mission, ["proposed"], tmp_path / "run", connect=sim.urls, progress=False)
            time.sleep(1.5)
            armed = _heartbeats_armed(gcs)
        finally:
            gcs.close()
    (outcome,) = result.outcomes
    assert not outcome.completed and outcome.refused
    assert "does not match the vehicles" in outcome.reason and "[4]" in outcome.reason
    assert not armed, "a vehicle armed although the mission was refused"
    assert read_records(tmp_path / "run").empty


def _long_flight(tmp_path: Path, aircraft: str = "kinematic", speed: str = "3", edit=None) -> tuple[FlyProcess, Path]:
    def change(d):
        long_form_up(d)
        if edit:
            edit(d)
    mission = edited_mission(tmp_path, change)
    out = tmp_path / "run"
    fly = FlyProcess([str(mission), "--speed", speed, "--algorithm", "proposed", "--out", str(out), "--no-progress",
                      "--aircraft", aircraft])
    return fly, out


def _assert_landed_before_the_simulator_stopped(out: Path, algorithm: str = "proposed") -> None:
    rec = stop_record(out, algorithm)
    for v in rec["per_vehicle"]:
        assert v["landed"] and not v["armed"], f"vehicle {v['sysid']} at the simulator's stop: {v}"


@pytest.mark.timeout(180)
@pytest.mark.parametrize("sig, code, aircraft", [(signal.SIGINT, 130, "qav250"), (signal.SIGTERM, 143, "kinematic"),
                                                 (signal.SIGHUP, 129, "kinematic")])
def test_a_signal_in_the_law_phase_lands_everyone_then_stops(tmp_path, sig, code, aircraft):
    fly, out = _long_flight(tmp_path, aircraft)
    try:
        fly.wait_until(lambda: law_phase_started(out), 90, "the law phase")
        sims = children(fly.proc.pid)
        assert len(sims) == 1, f"expected one simulator child, found {sims}"
        fly.proc.send_signal(sig)
        assert fly.finish() == code, fly.err + fly.out
    finally:
        fly.kill()
    name = sig.name
    assert f"interrupted by {name}" in fly.err
    assert "landing every vehicle" in fly.err
    (o,) = outcomes(out)
    assert o["interrupted"] == name and o["phase"] == "law" and not o["completed"]
    assert f"interrupted by {name} during law" in o["reason"]
    assert o["landed"] == {"1": True, "2": True, "3": True}, o
    assert o["time_to_land_s"] > 0
    _assert_landed_before_the_simulator_stopped(out)
    assert stop_record(out)["signal"] == "SIGINT"       # stopped by fly, after the landing
    assert not read_records(out).empty
    assert len(pd.read_csv(out / "summary.csv")) == 3
    assert not alive(sims[0]), "the simulator outlived fly"


@pytest.mark.timeout(180)
def test_a_second_ctrl_c_during_the_landing_says_what_it_skips(tmp_path):
    # a 5 m take-off at speed 1: the landing takes several seconds, in which the second signal arrives
    def high(d):
        d["sequence"]["takeoff_alt_m"] = 5.0
        d["sequence"]["leader_start"][2] = d["sequence"]["leader_end"][2] = 5.0
        d.setdefault("safety", {})["geofence_max_alt_m"] = 10.0
    fly, out = _long_flight(tmp_path, speed="1", edit=high)
    try:
        fly.wait_until(lambda: law_phase_started(out), 90, "the law phase")
        sims = children(fly.proc.pid)
        fly.proc.send_signal(signal.SIGINT)
        fly.wait_line("landing every vehicle", 30)
        fly.proc.send_signal(signal.SIGINT)
        assert fly.finish() == 130, fly.err + fly.out
    finally:
        fly.kill()
    assert "second interrupt: not waiting for vehicles" in fly.err
    (o,) = outcomes(out)
    assert o["interrupted"] == "SIGINT" and "second interrupt" in o["reason"]
    assert not alive(sims[0])


@pytest.mark.timeout(180)
def test_the_simulator_does_not_outlive_a_killed_fly(tmp_path):
    fly, out = _long_flight(tmp_path)
    try:
        fly.wait_until(lambda: law_phase_started(out), 90, "the law phase")
        (sim,) = children(fly.proc.pid)
        fly.proc.kill()                              # no handler runs: the simulator must notice by itself
        fly.finish()
    finally:
        fly.kill()
    wait_for(lambda: not alive(sim), 30, f"the orphaned simulator (pid {sim}) to stop")
    # what was recorded stays readable: the outcome as it stood, the records, the simulator's own stop record
    (o,) = outcomes(out)
    assert o["phase"] == "law" and not o["completed"]
    assert set(read_records(out).follower) == {1, 2, 3}
    assert stop_record(out)["per_vehicle"], stop_record(out)


@pytest.mark.timeout(180)
def test_killing_the_simulator_mid_flight(tmp_path):
    fly, out = _long_flight(tmp_path)
    try:
        fly.wait_until(lambda: law_phase_started(out), 90, "the law phase")
        for pid in children(fly.proc.pid):
            os.kill(pid, signal.SIGKILL)
        assert fly.finish() == 1, fly.err + fly.out
    finally:
        fly.kill()
    assert "the simulator stopped" in fly.out and "mid-flight" in fly.out
    assert "landing every vehicle" in fly.err            # the landing was attempted
    records = read_records(out)
    assert not records.empty and set(records.follower) == {1, 2, 3}
    assert len(pd.read_csv(out / "summary.csv")) == 3
    (o,) = outcomes(out)
    assert not o["completed"] and o["phase"] == "law"


def _send_to_vehicle(port: int, msgs) -> None:
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for make in msgs:
            s.sendto(make(mav).pack(mav), ("127.0.0.1", port))


@pytest.mark.timeout(180)
def test_one_vehicle_going_silent_holds_its_listeners_and_lands_the_rest(tmp_path):
    """Vehicle 3's radio dies mid-flight (PX4's mavlink_signal failure). Followers 1 and 2 hear it: they
    fly on its last data for neighbour_timeout_s, then hold; vehicle 3's own silence then ends the run,
    with a message naming it, a landing attempt for the rest and the record kept."""
    from pymavlink.dialects.v20 import common as mavlink

    from etasmc_sitl.fleet.simproc import free_port_block

    base, _ = free_port_block(3)
    mission = edited_mission(tmp_path, long_form_up)
    out = tmp_path / "run"
    fly = FlyProcess([str(mission), "--speed", "3", "--algorithm", "proposed", "--out", str(out), "--no-progress",
                      "--aircraft", "kinematic", "--base-port", str(base)])
    try:
        fly.wait_until(lambda: law_phase_started(out), 90, "the law phase")
        vehicle3 = base + 40 + 2
        _send_to_vehicle(vehicle3, [
            lambda m: m.param_set_encode(3, 1, b"SYS_FAILURE_EN", int_wire(1), mavlink.MAV_PARAM_TYPE_INT32)])
        # the parameter is acknowledged by its PARAM_VALUE; the failure command only after it (same socket
        # order, and the link keeps order)
        _send_to_vehicle(vehicle3, [
            lambda m: m.command_long_encode(3, 1, mavlink.MAV_CMD_INJECT_FAILURE, 0,
                                            mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, mavlink.FAILURE_TYPE_OFF,
                                            0, 0, 0, 0, 0)])
        assert fly.finish() == 1, fly.err + fly.out
    finally:
        fly.kill()
    assert "vehicle 3: no telemetry" in fly.out
    assert "follower 1: neighbours [3] silent" in fly.err and "follower 2: neighbours [3] silent" in fly.err
    assert "landing every vehicle" in fly.err
    assert not read_records(out).empty
    (o,) = outcomes(out)
    assert "vehicles [3] fell silent: landing not confirmed" in o["reason"]
    assert o["landed"]["1"] and o["landed"]["2"]


def test_outcome_json_is_valid_json_without_nan(tmp_path):
    """outcome.json is standard JSON (NaN written as null) for other tools."""
    from etasmc_sitl.fleet.outcome import FlightOutcome
    from etasmc_sitl.fleet.sitl import _write_outcomes

    _write_outcomes(tmp_path, [FlightOutcome("proposed", False, "x")])
    text = (tmp_path / "outcome.json").read_text()
    assert "NaN" not in text and json.loads(text)[0]["time_to_land_s"] is None
