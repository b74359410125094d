"""Telemetry's schedule: the streams PX4 sends with their default rates, and when each is next due.

`StreamScheduler` holds each stream's interval (vehicle time; 0 = off, only on request) and when it
is next due, and the heartbeat's double rule: 1 Hz of vehicle time, and never more than 1 s of wall
time apart, so a ground station keeps the link at any speed factor. What each stream carries is its
encoder (`etasmc_sitl.shim.encoders.ENCODERS`).

A new interval takes effect at once, as PX4's (`src/modules/mavlink/mavlink_stream.cpp`: a stream is due
when the time since it was last sent reaches its interval, whatever the interval was when it was sent):
the next message is due one new interval after the last one sent, so a stream set to 1e30 us and then
back to its default is sent at the next update, not after the old interval.

The streams PX4 adds for a ground station (ALTITUDE, ATTITUDE_TARGET, POSITION_TARGET_LOCAL_NED,
ESTIMATOR_STATUS, VIBRATION, SERVO_OUTPUT_RAW, RC_CHANNELS) run at the rates of PX4's normal link mode
(`src/modules/mavlink/mavlink_main.cpp`, `configure_streams_to_default`, MAVLINK_MODE_NORMAL): the shim
sends one stream set to every peer (the simulator's API port is PX4's onboard link, its GCS port the
normal one), and the existing streams keep the rates the fleet's flights were recorded with. CURRENT_MODE
is sent on request or by SET_MESSAGE_INTERVAL only: its id (436) is outside MAVLink's common dialect,
which readers of the common set (pymavlink's) take for an unknown message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.shim.messages import (MAVLINK_MSG_ID_COMPONENT_INFORMATION,
                                       MAVLINK_MSG_ID_COMPONENT_METADATA, MAVLINK_MSG_ID_CURRENT_MODE,
                                       MAVLINK_MSG_ID_PROTOCOL_VERSION)

MAVLINK_MSG_ID_MISSION_CURRENT = mavlink.MAVLINK_MSG_ID_MISSION_CURRENT

MAX_MESSAGE_ID = (1 << 24) - 1   # MAVLink 2 message ids are 24-bit
HEARTBEAT_RATE_HZ = 1.0
HEARTBEAT_MAX_WALL_GAP_S = 1.0
MAX_STREAM_RATE_HZ = 250.0

# Streams this shim can send, with their default rates in Hz of vehicle time (0 = only on request).
DEFAULT_STREAM_RATES_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 1.0,             # PX4's normal link
    mavlink.MAVLINK_MSG_ID_ODOMETRY: 0.0,
    mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,              # PX4's default on a normal link
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,       # PX4's default on a normal link
    # PX4's normal-link (ground station) rates, mavlink_main.cpp MAVLINK_MODE_NORMAL
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 1.5,
    mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_VIBRATION: 0.1,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0,
    mavlink.MAVLINK_MSG_ID_RC_CHANNELS: 5.0,
    MAVLINK_MSG_ID_CURRENT_MODE: 0.0,                # on request / by interval: outside the common dialect
    MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,              # PX4's mission manager: 1 Hz and at every change
}
# what REQUEST_MESSAGE can ask for besides the streams (PX4 answers these: mavlink_receiver.cpp
# handle_request_message_command; AVAILABLE_MODES takes its mode index in param2)
ON_REQUEST_ONLY = (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mavlink.MAVLINK_MSG_ID_HEARTBEAT,
                   MAVLINK_MSG_ID_PROTOCOL_VERSION, mavlink.MAVLINK_MSG_ID_FLIGHT_INFORMATION,
                   mavlink.MAVLINK_MSG_ID_STORAGE_INFORMATION, MAVLINK_MSG_ID_COMPONENT_INFORMATION,
                   MAVLINK_MSG_ID_COMPONENT_METADATA)
# AVAILABLE_MODES (one message per mode, REQUEST_MESSAGE's param2) is answered by `commands.request_message`

# ================================================================== scheduling
@dataclass(slots=True)
class Stream:
    interval_s: float            # <= 0: off
    next_s: float = 0.0
    last_s: float = -math.inf    # when it was last sent (vehicle time)


class StreamScheduler:
    """Every stream's interval and next due time, in vehicle time; the heartbeat's rule."""

    def __init__(self, rates_hz: dict[int, float]) -> None:
        self.default_rates_hz = dict(rates_hz)
        self.streams: dict[int, Stream] = {}
        self._next_any_s = -math.inf          # no stream is due before this (vehicle time)
        for msg_id, hz in rates_hz.items():
            if not (isinstance(msg_id, int) and 0 <= msg_id <= MAX_MESSAGE_ID and math.isfinite(hz) and hz >= 0.0):
                raise ConfigError(f"stream rate {msg_id!r}: {hz!r} Hz; accepted a message id in 0..{MAX_MESSAGE_ID} "
                                  "and a rate >= 0 Hz")
            self.set_rate(msg_id, hz)
        self._hb_next_s = -math.inf
        self._hb_last_wall_s = -math.inf

    def set_rate(self, msg_id: int, hz: float) -> None:
        """A stream's rate, Hz of vehicle time (0 = off; at most MAX_STREAM_RATE_HZ), at once: the next message
        is due one new interval after the last one sent (now, if that is past), whatever the old interval."""
        hz = min(max(hz, 0.0), MAX_STREAM_RATE_HZ)
        interval = 1.0 / hz if hz > 0.0 else 0.0
        old = self.streams.get(msg_id)
        last = old.last_s if old else -math.inf
        self.streams[msg_id] = Stream(interval, last + interval if math.isfinite(last) else 0.0, last)
        self._next_any_s = -math.inf          # recomputed by the next `due`

    def heartbeat_due(self, now_s: float, wall_s: float) -> bool:
        """True (and the heartbeat counted as sent) at 1 Hz of vehicle time or after 1 s of wall time."""
        if now_s >= self._hb_next_s or wall_s - self._hb_last_wall_s >= HEARTBEAT_MAX_WALL_GAP_S:
            self._hb_last_wall_s = wall_s
            self._hb_next_s = now_s + 1.0 / HEARTBEAT_RATE_HZ
            return True
        return False

    def due(self, now_s: float) -> list[int]:
        """The streams due at `now_s`, in their order; each is then scheduled one interval on."""
        if now_s < self._next_any_s:          # most ticks: nothing is due
            return []
        out = []
        soonest = math.inf
        for msg_id, stream in self.streams.items():
            if stream.interval_s <= 0.0:
                continue
            if now_s >= stream.next_s:
                out.append(msg_id)
                stream.last_s = now_s
                nxt = stream.next_s + stream.interval_s
                stream.next_s = nxt if nxt > now_s else now_s + stream.interval_s
            if stream.next_s < soonest:
                soonest = stream.next_s
        self._next_any_s = soonest
        return out
