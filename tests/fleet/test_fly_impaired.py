"""End to end over an impaired link (the paper's cheap Wi-Fi): the JSBSim QAV250s behind the PX4 shim, real
MAVSDK, 100 ms one-way latency and 5 % datagram loss each way, at speed 1 (latency is the network's: wall
time). The flight gets through take-off, offboard, the law phase and landing; benchmarks/faults.py runs the
whole impairment matrix with several seeds."""

from __future__ import annotations

import json

import pytest
from fly_helpers import edited_mission

from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.sitl import fly_all
from etasmc_sitl.runlog.flight import read_records


@pytest.mark.timeout(240)
def test_latency_and_loss_do_not_stop_the_sequence(tmp_path):
    mission = load_mission(edited_mission(tmp_path, lambda d: (
        d["sim"].update(latency_ms=100.0, loss=0.05),
        d["sequence"].update(form_up_s=3.0, hover_s=2.0))))
    result = fly_all(mission, ["proposed"], tmp_path / "run", speed=1.0, progress=False)
    (o,) = result.outcomes
    assert o.completed, o.reason
    assert all(o.landed.values()), o.final
    rec = read_records(tmp_path / "run")
    assert rec.groupby("follower")["t_s"].max().min() >= mission.sequence.law_duration_s - 0.1
    # the impairment was really applied: datagrams were dropped both ways
    stop = json.loads((tmp_path / "run" / "sim-proposed.json").read_text())
    assert stop["dropped"] > 0
