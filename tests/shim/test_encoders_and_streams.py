"""The stream scheduler and the encoder table (etasmc_sitl.shim.streams), without a link."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.shim import Px4Shim
from etasmc_sitl.shim.encoders import ENCODERS, heartbeat
from etasmc_sitl.shim.modes import FlightMode
from etasmc_sitl.shim.streams import DEFAULT_STREAM_RATES_HZ, MAX_STREAM_RATE_HZ, ON_REQUEST_ONLY, StreamScheduler

LPOS = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


def _count(s: StreamScheduler, msg_id: int, seconds: float, t0: float = 0.0) -> int:
    return sum(msg_id in s.due(t0 + i * 0.01) for i in range(round(seconds / 0.01)))


# the setpoints' streams: PX4 sends them while its controllers have one (armed, flying)
ONLY_WHILE_FLYING = {mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED}


def test_every_stream_and_every_requestable_message_has_an_encoder():
    assert set(DEFAULT_STREAM_RATES_HZ) | set(ON_REQUEST_ONLY) <= set(ENCODERS)
    shim = Px4Shim(KinematicVehicle(), sysid=7)
    st = shim.commander.state
    for msg_id, encode in ENCODERS.items():
        msg = encode(shim, st)
        if msg is None:
            assert msg_id in ONLY_WHILE_FLYING
            continue
        assert msg.get_msgId() == msg_id
        msg.pack(mavlink.MAVLink(None))                     # packs: every field has a value of its type
    shim.commander.arm()
    shim.commander.takeoff(1.0)
    for msg_id in ONLY_WHILE_FLYING:
        msg = ENCODERS[msg_id](shim, shim.commander.state)
        assert msg.get_msgId() == msg_id
        msg.pack(mavlink.MAVLink(None))


def test_rates_in_vehicle_time_off_default_and_capped():
    s = StreamScheduler(DEFAULT_STREAM_RATES_HZ)
    assert _count(s, LPOS, 1.0) == 30
    s.set_rate(LPOS, 0.0)
    assert _count(s, LPOS, 1.0, 1.0) == 0
    s.set_rate(LPOS, 1000.0)
    assert s.streams[LPOS].interval_s == pytest.approx(1.0 / MAX_STREAM_RATE_HZ)
    assert s.streams[mavlink.MAVLINK_MSG_ID_ODOMETRY].interval_s == 0.0          # on request only by default
    with pytest.raises(ConfigError, match="stream rate 33: -1 Hz"):
        StreamScheduler({33: -1})


def test_heartbeat_once_per_vehicle_second_and_at_least_once_per_wall_second():
    s = StreamScheduler({})
    assert s.heartbeat_due(0.0, 0.0) and not s.heartbeat_due(0.5, 0.5) and s.heartbeat_due(1.0, 0.6)
    # a slow simulator: 0.1 s of vehicle time took 1 s of wall time
    assert s.heartbeat_due(1.1, 1.6)


def test_heartbeat_encodes_px4s_mode_and_arming():
    st = KinematicVehicle().state()
    hb = heartbeat(FlightMode.OFFBOARD, st)
    assert hb.custom_mode == 6 << 16 and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mavlink.MAV_STATE_STANDBY and not math.isnan(hb.base_mode)
