"""Lockstep's fail-safe, end to end: a ground station that stalls (SIGSTOP, as a hung process or a debugger would)
must not freeze the vehicles. After `[sim] lockstep_silence_s` of wall time the simulator leaves lockstep and runs
in real time, so PX4's offboard-loss failsafe acts as it would on a real vehicle; the ground station, woken, hears
that lockstep is over and flies on in real time, saying so. The vehicles' modes are read where QGroundControl
would read them: the GCS link (`fly --gcs-port`)."""

from __future__ import annotations

import os
import signal
import socket

import pytest
from fly_helpers import FlyProcess, children, edited_mission, law_phase_started, long_form_up, outcomes, stop_record, \
    wait_for

OFFBOARD_MAIN_MODE = 6          # PX4's custom_mode: main mode in bits 16..23 (px4_custom_mode.h)


def _modes(sock: socket.socket, modes: dict[int, int]) -> dict[int, int]:
    """Drain the GCS link's heartbeats into {sysid: PX4 main mode}."""
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    while True:
        try:
            data = sock.recv(65535)
        except BlockingIOError:
            return modes
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                modes[msg.get_srcSystem()] = (msg.custom_mode >> 16) & 0xFF


@pytest.mark.timeout(180)
def test_a_stalled_ground_station_is_left_behind_and_px4_fails_safe(tmp_path):
    def edit(d):
        long_form_up(d)
        d["sim"]["lockstep_silence_s"] = 1.0
    mission = edited_mission(tmp_path, edit)
    out = tmp_path / "run"
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    fly = FlyProcess([str(mission), "--speed", "max", "--algorithm", "proposed", "--out", str(out), "--no-progress",
                      "--no-logs", "--aircraft", "kinematic", "--gcs-port", str(gcs.getsockname()[1])])
    log = out / "sim-proposed.log"
    modes: dict[int, int] = {}
    try:
        fly.wait_until(lambda: law_phase_started(out), 90, "the law phase")
        assert set(_modes(gcs, modes).values()) == {OFFBOARD_MAIN_MODE}, modes   # QGroundControl's view
        os.kill(fly.proc.pid, signal.SIGSTOP)
        try:
            wait_for(lambda: "lockstep ends" in log.read_text(), 60, "the simulator to leave lockstep")
            wait_for(lambda: len(_modes(gcs, modes)) == 3 and OFFBOARD_MAIN_MODE not in modes.values(), 60,
                     "every vehicle's failsafe out of Offboard")
        finally:
            os.kill(fly.proc.pid, signal.SIGCONT)
        fly.wait_line("lockstep: the simulator ended it", 60)
        code = fly.finish()
    finally:
        fly.kill()
        gcs.close()
    assert "ground silent for more than 1 s of wall time" in log.read_text()
    rec = stop_record(out)
    assert rec["lockstep"]["left"]["reason"] == "ground silent for more than 1 s of wall time", rec["lockstep"]
    left_s = rec["lockstep"]["left"]["vehicle_time_s"]
    for v in rec["per_vehicle"]:      # PX4's failsafe acted on the silence, after lockstep ended
        assert v["offboard_losses"], f"vehicle {v['sysid']}: no offboard loss: {v}"
        assert v["offboard_losses"][0]["time_s"] >= left_s, v["offboard_losses"]
    (o,) = outcomes(out)
    assert o["clock"].startswith("lockstep, then realtime from"), o["clock"]
    assert not o["completed"] and code != 0, (code, fly.err[-3000:], fly.out)
