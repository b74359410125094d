"""The vehicle's logger and the log protocol, in process (a kinematic vehicle, datagrams in and out):
a ULog per flight from arming to disarming with PX4's topics, read back by pyulog and checked against the
MAVLink telemetry the same shim sent; LOG_REQUEST_LIST / LOG_REQUEST_DATA / LOG_REQUEST_END / LOG_ERASE."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from pyulog import ULog

from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.shim import Px4Shim
from etasmc_sitl.shim.flight_log import LOG_RATES_HZ, TOPICS
from etasmc_sitl.shim.log_handler import DATA_LEN

GCS = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
DT = 0.01


class Bench:
    """One shim stepped by hand; every message it sent is parsed and kept."""

    def __init__(self, log_dir: Path | None) -> None:
        self.shim = Px4Shim(KinematicVehicle(), sysid=1, log_dir=log_dir)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.sent: list = []
        self.wall = 0.0

    def _collect(self) -> list:
        msgs = []
        for data, _ in self.shim.drain():
            msgs += self.rx.parse_buffer(data) or []
        self.sent += msgs
        return msgs

    def send(self, msg) -> list:
        self.shim.receive(msg.pack(GCS), self.wall)
        return self._collect()

    def step(self, n: int = 1) -> list:
        out = []
        for _ in range(n):
            self.wall += DT
            self.shim.step(DT, self.wall)
            out += self._collect()
        return out

    def command(self, command: int, *p: float) -> None:
        params = list(p) + [0.0] * (7 - len(p))
        acks = [m for m in self.send(GCS.command_long_encode(1, 1, command, 0, *params)) if m.get_type() == "COMMAND_ACK"]
        assert acks and acks[-1].result == mavlink.MAV_RESULT_ACCEPTED, acks

    def fly(self) -> None:
        """Arm, take off, 2 s of offboard velocity, land, until auto-disarmed."""
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)     # as MAVSDK: MIS_TAKEOFF_ALT
        self.step(400)
        self.send(GCS.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x09C7,
                                                           0, 0, 0, 1.0, 0.5, 0.0, 0, 0, 0, 0.0, 0))
        self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
        for _ in range(40):                       # MAVSDK's 20 Hz stream, 2 s
            self.send(GCS.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x09C7,
                                                               0, 0, 0, 1.0, 0.5, 0.0, 0, 0, 0, 0.0, 0))
            self.step(5)
        self.command(mavlink.MAV_CMD_NAV_LAND, *[math.nan] * 7)
        for _ in range(2000):
            self.step()
            if not self.shim.armed:
                return
        raise AssertionError("not disarmed 20 s after land")


@pytest.fixture
def bench(tmp_path: Path):
    b = Bench(tmp_path / "logs")
    yield b
    b.shim.close()                                  # the file being written and the transfer's handle


@pytest.fixture
def flown(bench: Bench) -> tuple[Bench, ULog]:
    b = bench
    b.step(50)
    assert b.shim.flight_log.logs() == []          # nothing is logged before arming (SDLOG_MODE 0)
    b.fly()
    (log,) = b.shim.flight_log.logs()
    return b, ULog(str(log.path))


# what PX4 would not publish on this flight: no RC receiver (RCInput.cpp publishes input_rc only on a decoded
# frame), no stick input, no external vision (GNSS)
UNPUBLISHED = {"input_rc", "manual_control_setpoint", "vehicle_visual_odometry"}


def test_one_ulog_per_flight_with_every_px4_topic(flown) -> None:
    b, ulog = flown
    assert {d.name for d in ulog.data_list} == {f.name for f in TOPICS} - UNPUBLISHED
    assert set(ulog.message_formats) == {f.name for f in TOPICS}          # every format, as PX4's logger writes
    for d in ulog.data_list:
        fmt = next(f for f in TOPICS if f.name == d.name)
        names = {f.name if not f.length else f"{f.name}[0]" for f in fmt.fields}
        assert names <= set(d.data), d.name
    assert ulog.msg_info_dict["sys_name"] == "PX4" and ulog.msg_info_dict["time_boot_utc_us"] == b.shim.epoch_us
    assert ulog.initial_parameters["COM_OF_LOSS_T"] == 1.0 and ulog.initial_parameters["COM_OBL_RC_ACT"] == 5
    texts = [m.message for m in ulog.logged_messages]
    assert texts[0] == "Armed by external command" and "Disarmed" in texts[-1]
    status = ulog.get_dataset("vehicle_status").data
    # Hold (4) -> Takeoff (17) -> Hold -> Offboard (14) -> Land (18), armed, then the disarmed sample
    nav = [int(v) for i, v in enumerate(status["nav_state"]) if i == 0 or v != status["nav_state"][i - 1]]
    assert nav == [4, 17, 4, 14, 18], nav
    assert list(status["arming_state"][:-1]) == [2] * (len(status["arming_state"]) - 1)
    assert status["arming_state"][-1] == 1
    sp = ulog.get_dataset("trajectory_setpoint").data
    np.testing.assert_array_equal(sp["velocity[0]"], np.float32(1.0))
    np.testing.assert_array_equal(sp["velocity[1]"], np.float32(0.5))
    assert np.isnan(sp["position[0]"]).all()
    bat = ulog.get_dataset("battery_status").data
    assert (bat["voltage_v"] > 14.4).all() and (bat["remaining"] <= 1.0).all()
    # a second flight: a second file
    b.fly()
    assert len(b.shim.flight_log.logs()) == 2


def test_battery_warning_has_px4s_numbers_none_at_full_charge(flown) -> None:
    """battery_status.warning is uORB's (BatteryStatus.msg: WARNING_NONE 0), not MAVLink's charge state (OK 1)."""
    b, ulog = flown
    bat = ulog.get_dataset("battery_status").data
    assert (bat["remaining"] >= 0.5).all()           # SIM_BAT_MIN_PCT 50 %: never below any threshold
    assert list(np.unique(bat["warning"])) == [0]


def test_battery_warning_follows_the_charge_through_px4s_thresholds(tmp_path: Path) -> None:
    """Drained to empty on the ground, armed: the ULog's warning steps 0, 1, 2, 3 at BAT_LOW_THR 0.15,
    BAT_CRIT_THR 0.07, BAT_EMERGEN_THR 0.05; the MAVLink BATTERY_STATUS sent at the same vehicle times says
    the same warning in MAVLink's numbers (charge_state = warning + 1)."""
    b = Bench(tmp_path / "logs")
    try:
        b.shim.set_param("SIM_BAT_MIN_PCT", 0.0)
        b.shim.set_param("SIM_BAT_DRAIN", 20.0)             # full to empty in 20 s armed
        b.shim.set_param("COM_DISARM_PRFLT", -1.0)          # no auto-disarm on the ground
        b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        b.step(2200)
        b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        b.step(2)
        (log,) = b.shim.flight_log.logs()
        bat = ULog(str(log.path)).get_dataset("battery_status").data
    finally:
        b.shim.close()
    armed = bat["remaining"] < 1.0                            # the samples while draining (the last is disarmed)
    r, w = bat["remaining"][armed], bat["warning"][armed]
    want = np.select([r < 0.05, r < 0.07, r < 0.15], [3, 2, 1], 0)
    np.testing.assert_array_equal(w, want)
    assert set(w) == {0, 1, 2, 3}
    assert list(np.flatnonzero(np.diff(w.astype(int)) < 0)) == []     # it only rises while draining
    states = [(m.battery_remaining, m.charge_state) for m in b.sent if m.get_type() == "BATTERY_STATUS"]
    assert len(states) > 10 and {c for _, c in states} >= {1, 4}
    for remaining_pct, charge in states:
        if remaining_pct in (5, 7, 15):
            continue                                          # rounding to whole percent at a threshold
        frac = remaining_pct / 100.0
        assert charge == 1 + (3 if frac < 0.05 else 2 if frac < 0.07 else 1 if frac < 0.15 else 0), states


def test_timestamps_are_microseconds_since_boot_and_rates_are_px4s(flown) -> None:
    b, ulog = flown
    end_us = b.shim.time_since_boot_s() * 1e6
    duration_s = (ulog.last_timestamp - ulog.start_timestamp) / 1e6
    assert 0 < ulog.start_timestamp < ulog.last_timestamp <= end_us + 1
    for topic in {d.name for d in ulog.data_list} - {"vehicle_status", "failsafe_flags"}:
        t = ulog.get_dataset(topic).data["timestamp"].astype(np.int64)
        assert (np.diff(t) > 0).all(), topic
        # one sample per period (10 ms ticks) over the time it is published (the setpoints only while flying),
        # plus the one at disarming
        span_s = (t[-1] - t[0]) / 1e6
        assert abs(len(t) - span_s * LOG_RATES_HZ[topic]) <= 2, (topic, len(t), span_s)
        if topic not in ("vehicle_local_position_setpoint", "vehicle_attitude_setpoint", "trajectory_setpoint"):
            assert span_s >= duration_s - 0.02, (topic, span_s, duration_s)       # within a tick or two


def test_local_position_agrees_with_the_telemetry_the_vehicle_sent(flown) -> None:
    """Cross-check of two outputs of one vehicle: the ULog's vehicle_local_position and LOCAL_POSITION_NED
    (time_boot_ms) at the same instants."""
    b, ulog = flown
    lp = ulog.get_dataset("vehicle_local_position").data
    tick = lambda t_s: round(t_s / DT)      # noqa: E731 - the 10 ms tick an instant belongs to
    by_tick = {tick(int(t) / 1e6): i for i, t in enumerate(lp["timestamp"])}
    pairs = [(m, by_tick[tick(m.time_boot_ms / 1e3)]) for m in b.sent if m.get_type() == "LOCAL_POSITION_NED"
             and tick(m.time_boot_ms / 1e3) in by_tick]
    assert len(pairs) > 50
    for m, i in pairs:
        np.testing.assert_allclose([lp[k][i] for k in ("x", "y", "z", "vx", "vy", "vz")],
                                   [m.x, m.y, m.z, m.vx, m.vy, m.vz], atol=1e-6)
    assert lp["z"].min() < -1.9                   # the 2 m take-off is in it


def _entries(b: Bench, start: int = 0, end: int = 0xFFFF) -> list:
    b.send(GCS.log_request_list_encode(1, 1, start, end))
    return [m for m in b.step(3) if m.get_type() == "LOG_ENTRY"]


def _data(b: Bench, log_id: int, ofs: int, count: int) -> list:
    b.send(GCS.log_request_data_encode(1, 1, log_id, ofs, count))
    out = []
    for _ in range(1000):
        new = [m for m in b.step() if m.get_type() == "LOG_DATA"]
        out += new
        if not new and out:
            return out
    raise AssertionError("LOG_DATA did not stop")


def test_log_protocol_lists_serves_and_erases(flown) -> None:
    b, _ = flown
    b.fly()
    logs = b.shim.flight_log.logs()
    entries = _entries(b)
    assert [(e.id, e.num_logs, e.last_log_num, e.size, e.time_utc) for e in entries] == \
        [(i, 2, 1, log.size_bytes, log.time_utc_s) for i, log in enumerate(logs)]
    assert entries[0].time_utc >= b.shim.epoch_us // 1_000_000
    assert [e.id for e in _entries(b, 1, 1)] == [1]
    # a whole file, in 90-byte packets, byte-identical; the last one shorter
    data = _data(b, 0, 0, 0xFFFFFFFF)
    assert [d.ofs for d in data] == list(range(0, logs[0].size_bytes, DATA_LEN))
    assert all(d.count == DATA_LEN for d in data[:-1]) and 0 < data[-1].count <= DATA_LEN
    assert b"".join(bytes(d.data[:d.count]) for d in data) == logs[0].path.read_bytes()
    # a range (a ground station's re-request) and a range past the end
    part = _data(b, 1, 180, 200)
    assert [(d.ofs, d.count) for d in part] == [(180, 90), (270, 90), (360, 20)]
    assert bytes(part[-1].data[:20]) == logs[1].path.read_bytes()[360:380]
    assert [(d.ofs, d.count) for d in _data(b, 1, logs[1].size_bytes, 90)] == [(logs[1].size_bytes, 0)]
    # after LOG_REQUEST_END nothing is served until the next listing; LOG_ERASE leaves no log
    b.send(GCS.log_request_end_encode(1, 1))
    b.send(GCS.log_request_data_encode(1, 1, 0, 0, 90))
    assert not [m for m in b.step(3) if m.get_type() == "LOG_DATA"]
    b.send(GCS.log_erase_encode(1, 1))
    assert b.shim.flight_log.logs() == []
    (none,) = _entries(b)
    assert (none.id, none.num_logs) == (0, 0)


def test_the_log_being_written_is_listed_with_its_size_now_and_survives_erase(bench: Bench) -> None:
    b = bench
    b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    b.step(100)
    (first,) = _entries(b)
    assert first.num_logs == 1 and first.size > 0
    b.step(100)
    (later,) = _entries(b)
    assert later.size > first.size                 # it grows while armed, as PX4 lists it (stat)
    data = _data(b, 0, 0, later.size)
    current = b.shim.flight_log.current
    assert b"".join(bytes(d.data[:d.count]) for d in data) == current.read_bytes()[:later.size]
    assert ULog(str(current)).get_dataset("vehicle_status").data["arming_state"][0] == 2   # readable while written
    b.send(GCS.log_erase_encode(1, 1))
    assert [log.path for log in b.shim.flight_log.logs()] == [current]


def test_a_vehicle_without_a_logger_answers_no_logs() -> None:
    b = Bench(None)
    (e,) = _entries(b)
    assert (e.id, e.num_logs, e.size) == (0, 0, 0)
    b.send(GCS.log_request_data_encode(1, 1, 0, 0, 90))
    assert not [m for m in b.step(3) if m.get_type() == "LOG_DATA"]
