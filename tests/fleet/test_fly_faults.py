"""Faults: a mission that cannot fly is refused before anything arms; killing the simulator or Ctrl-C
mid-flight ends the run with a clear message, a landing attempt and a readable record."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from etasmc_sitl.cli import main
from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.simproc import running_sim
from etasmc_sitl.fleet.sitl import fly_all
from etasmc_sitl.runlog.flight import read_records

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "missions"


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
    assert not outcome.completed
    assert "does not match the vehicles" in outcome.reason and "[4]" in outcome.reason
    assert not armed, "a vehicle armed although the mission was refused"
    assert read_records(tmp_path / "run").empty


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(c) for c in text]
    return out


def _start_fly(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "etasmc_sitl.cli", "fly", str(MISSIONS / "paper_experiment_nowind.toml"),
                             "--speed", "4", "--algorithm", "proposed", "--out", str(out), "--no-progress"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:     # until the law has flushed its first records
        if list((out / "records.parquet").glob("part-*.parquet")) if (out / "records.parquet").exists() else []:
            return proc, out
        if proc.poll() is not None:
            raise AssertionError(f"fly ended early: {proc.communicate()}")
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("fly did not start flying within 60 s")


@pytest.mark.timeout(180)
def test_killing_the_simulator_mid_flight(tmp_path):
    proc, out = _start_fly(tmp_path)
    try:
        sims = _children(proc.pid)
        assert sims, "fly started no simulator"
        for pid in sims:
            os.kill(pid, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    assert "the simulator stopped" in stdout and "mid-flight" in stdout
    assert "landing every vehicle" in stderr            # the safety landing was attempted
    records = read_records(out)
    assert not records.empty and set(records.follower) == {1, 2, 3}
    assert len(pd.read_csv(out / "summary.csv")) == 3


@pytest.mark.timeout(180)
def test_ctrl_c_lands_and_keeps_the_record(tmp_path):
    proc, out = _start_fly(tmp_path)
    try:
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, (stdout, stderr)
    assert "interrupted" in stderr
    assert "landing every vehicle" in stderr
    records = read_records(out)
    assert not records.empty
    assert (out / "summary.csv").is_file() and (out / "outcome.json").is_file()


def _send_to_vehicle(port: int, msgs) -> None:
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for make in msgs:
            s.sendto(make(mav).pack(mav), ("127.0.0.1", port))
            time.sleep(0.05)


@pytest.mark.timeout(180)
def test_one_vehicle_going_silent_holds_its_listeners_and_lands_the_rest(tmp_path):
    """Vehicle 3's radio dies mid-flight (PX4's mavlink_signal failure). Followers 1 and 2 hear it: they
    fly on its last data for neighbour_timeout_s, then hold; vehicle 3's own silence then ends the run,
    with a message naming it, a landing attempt for the rest and the record kept."""
    from pymavlink.dialects.v20 import common as mavlink

    from etasmc_sitl.fleet.simproc import free_port_block

    base, _ = free_port_block(3)
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "etasmc_sitl.cli", "fly", str(MISSIONS / "paper_experiment_nowind.toml"),
                             "--speed", "4", "--algorithm", "proposed", "--out", str(out), "--no-progress",
                             "--base-port", str(base)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (out / "records.parquet").exists() or not list((out / "records.parquet").glob("part-*")):
            assert time.monotonic() < deadline and proc.poll() is None, "fly did not start flying"
            time.sleep(0.2)
        vehicle3 = base + 40 + 2
        _send_to_vehicle(vehicle3, [
            lambda m: m.param_set_encode(3, 1, b"SYS_FAILURE_EN", 1.0, mavlink.MAV_PARAM_TYPE_INT32),
            lambda m: m.command_long_encode(3, 1, mavlink.MAV_CMD_INJECT_FAILURE, 0,
                                            mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, mavlink.FAILURE_TYPE_OFF,
                                            0, 0, 0, 0, 0),
        ])
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, (stdout, stderr)
    assert "vehicle 3: no telemetry" in stdout
    assert "follower 1: neighbours [3] silent" in stderr and "follower 2: neighbours [3] silent" in stderr
    assert "landing every vehicle" in stderr
    assert not read_records(out).empty
