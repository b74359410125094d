"""Hostile datagrams over real UDP against `etasmc-sitl sim` (kinematic aircraft) while a vehicle flies in
OFFBOARD: it keeps flying in OFFBOARD, keeps its heartbeat and its streams, refuses every malformed
value without changing a parameter, answers every hostile command exactly once, and still acknowledges
a valid command afterwards. (The byte-level properties are in tests/shim/test_shim_fuzz.py.)"""

from __future__ import annotations

import math
import random
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc
from sim_harness import RawClient, running_sim

from etasmc_sitl.shim.params import float_bytes_from_int, int_from_float_bytes

pytestmark = pytest.mark.timeout(90)

NAN, INF = math.nan, math.inf
HOLD = (4 << 16) | (3 << 24)
OFFBOARD = 6 << 16
VEL_MASK = 0x09C7
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
LPOS = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


def _raw_v2(msg_id: int, payload: bytes, crc_extra: int, seq: int) -> bytes:
    header = bytes([len(payload), 0, 0, seq & 0xFF, 250, 190]) + msg_id.to_bytes(3, "little")
    crc = x25crc(header + payload)
    crc.accumulate(bytes([crc_extra]))
    return b"\xfd" + header + payload + crc.crc.to_bytes(2, "little")


def _setpoint(c: RawClient, vn: float = 0.0, **fields: float):
    f = dict.fromkeys(("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate"), 0.0)
    f["vx"] = vn
    f.update(fields)
    return c.mav.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, VEL_MASK, *f.values())


def _hostile(c: RawClient, rng: random.Random) -> tuple[list[bytes], int]:
    """A few hundred hostile datagrams, and how many of them are COMMAND_LONGs for us (one ACK each)."""
    m, mav = mavlink, c.mav
    good = [mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1).pack(mav),
            mav.command_long_encode(1, 1, m.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav),
            _setpoint(c, 5.0).pack(mav)]
    commands = [
        (m.MAV_CMD_SET_MESSAGE_INTERVAL, (LPOS, NAN)), (m.MAV_CMD_SET_MESSAGE_INTERVAL, (LPOS, INF)),
        (m.MAV_CMD_SET_MESSAGE_INTERVAL, (LPOS, -5.0)), (m.MAV_CMD_SET_MESSAGE_INTERVAL, (NAN, 1e5)),
        (m.MAV_CMD_REQUEST_MESSAGE, (NAN,)), (m.MAV_CMD_REQUEST_MESSAGE, (-INF,)),
        (m.MAV_CMD_COMPONENT_ARM_DISARM, (NAN,)), (m.MAV_CMD_COMPONENT_ARM_DISARM, (2.0,)),
        (m.MAV_CMD_COMPONENT_ARM_DISARM, (-1.0,)), (m.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, NAN)),
        (m.MAV_CMD_DO_SET_MODE, (NAN, 4, 6)), (m.MAV_CMD_DO_SET_MODE, (1, 4.5, 6)),
        (m.MAV_CMD_NAV_TAKEOFF, (NAN,) * 6 + (INF,)), (m.MAV_CMD_INJECT_FAILURE, (NAN, NAN, NAN)),
        (m.MAV_CMD_DO_SET_SERVO, (NAN, INF)),
    ]
    params = [(b"COM_OBL_RC_ACT", NAN, m.MAV_PARAM_TYPE_INT32), (b"COM_OBL_RC_ACT", 7.0, m.MAV_PARAM_TYPE_REAL32),
              (b"COM_OF_LOSS_T", NAN, m.MAV_PARAM_TYPE_REAL32), (b"COM_OF_LOSS_T", -INF, m.MAV_PARAM_TYPE_REAL32),
              (b"MPC_XY_VEL_MAX", 1e30, m.MAV_PARAM_TYPE_REAL32), (b"SYS_FAILURE_EN", 1.0, m.MAV_PARAM_TYPE_INT32)]
    ignorable = [i for i, cls in sorted(m.mavlink_map.items()) if 100 < i < 240 and not cls.msgname.startswith(
        ("MISSION", "FILE", "COMMAND", "PARAM", "SET_", "HEARTBEAT", "PING", "TIMESYNC"))]
    out: list[bytes] = []
    n_commands = 0
    for i in range(400):
        kind = i % 10
        if kind == 0:
            out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
        elif kind == 1:                                   # a good frame, one payload/CRC byte flipped
            frame = bytearray(rng.choice(good))
            frame[rng.randrange(10, len(frame))] ^= 1 << rng.randrange(8)
            out.append(bytes(frame))
        elif kind == 2:                                   # cut short (never whole: LAND would be obeyed)
            frame = rng.choice(good)
            out.append(frame[: rng.randrange(1, len(frame))])
        elif kind == 3:                                   # a malformed value of a command we know
            command, p = rng.choice(commands)
            p = tuple(p) + (0.0,) * (7 - len(p))
            msg = mav.command_long_encode(1, 1, command, 0, *p)
            out.append(msg.pack(mav, force_mavlink1=rng.random() < 0.5))
            n_commands += 1
        elif kind == 4:                                   # a setpoint with a non-finite used field
            field = rng.choice(["vx", "vy", "vz", "yaw"])
            out.append(_setpoint(c, **{field: rng.choice([NAN, INF, -INF])}).pack(mav))
        elif kind == 5:
            name, value, ptype = rng.choice(params)
            out.append(mav.param_set_encode(1, 1, name, value, ptype).pack(mav))
        elif kind == 6:                                   # FTP and mission requests
            payload = [rng.randrange(256) for _ in range(251)]
            out.append(rng.choice([mav.file_transfer_protocol_encode(0, 1, 1, payload),
                                   mav.mission_request_list_encode(1, 1, rng.randrange(256)),
                                   mav.mission_count_encode(1, 1, rng.randrange(65536), rng.randrange(3)),
                                   mav.mission_clear_all_encode(1, 1, 255)]).pack(mav))
        elif kind == 7:                                   # an id outside the dialect (its CRC is uncheckable)
            out.append(_raw_v2(rng.randrange(20000, 1 << 24), bytes(rng.randrange(256) for _ in range(20)), 0, i))
        elif kind == 8:                                   # well-formed messages the shim does not handle
            msg_id = ignorable[(i // 10) % len(ignorable)]
            out.append(_raw_v2(msg_id, b"\x00", m.mavlink_map[msg_id].crc_extra, i))
        else:                                             # random bytes behind a MAVLink 2 start marker
            out.append(b"\xfd" + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280))))
    return out, n_commands


def test_hostile_datagrams_while_flying_offboard():
    rng = random.Random(20261215)
    with running_sim(1, "--speed", "2") as sim, RawClient(sim.vehicle_port(0)) as c:
        c.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        m = mavlink
        c.send(c.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 1.0, m.MAV_PARAM_TYPE_REAL32))
        c.wait_for(lambda x: x.get_type() == "PARAM_VALUE" and x.param_id == "MIS_TAKEOFF_ALT", 3.0, "param echo")
        assert c.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
        assert c.command(m.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN).result == m.MAV_RESULT_ACCEPTED
        c.wait_for(lambda x: x.get_type() == "HEARTBEAT" and x.custom_mode == HOLD and x.base_mode & ARMED,
                   20.0, "armed Hold after takeoff")
        acks = 0

        def streaming(predicate, timeout_s: float, what: str):
            """Wait for a message while streaming a valid setpoint per datagram received (telemetry is
            tens of datagrams per second: far more often than COM_OF_LOSS_T needs); counts COMMAND_ACKs."""
            nonlocal acks
            for msgs in c.datagrams(timeout_s):
                c.send(_setpoint(c))
                for x in msgs:
                    acks += x.get_type() == "COMMAND_ACK"
                    if predicate(x):
                        return x
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")

        # OFFBOARD, streaming all along: asked again if the vehicle fell back (a loaded machine can leave a gap
        # longer than COM_OF_LOSS_T between two setpoints); the hostile commands' ACKs are counted from there
        for _ in range(5):
            c.send(_setpoint(c))
            c.send(c.mav.command_long_encode(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))
            try:
                streaming(lambda x: x.get_type() == "HEARTBEAT" and x.custom_mode == OFFBOARD, 5.0,
                          "OFFBOARD heartbeat")
                break
            except AssertionError:
                continue
        else:
            raise AssertionError("the vehicle never reported OFFBOARD in 5 attempts")
        acks = 0

        datagrams, n_commands = _hostile(c, rng)
        for i, data in enumerate(datagrams):
            c.send_raw(data)
            if i % 10 == 9:
                c.send(_setpoint(c))          # the real stream goes on among the garbage
        c.send(_setpoint(c))
        acks = 0                              # no other command is outstanding from here on
        streaming(lambda x: acks >= n_commands, 15.0, f"{n_commands} COMMAND_ACKs of the hostile commands")
        # still flying in OFFBOARD, armed, heartbeat and streams alive
        hb = streaming(lambda x: x.get_type() == "HEARTBEAT", 5.0, "heartbeat after the garbage")
        assert hb.custom_mode == OFFBOARD and hb.base_mode & ARMED
        pos = streaming(lambda x: x.get_type() == "LOCAL_POSITION_NED", 3.0, "LOCAL_POSITION_NED")
        assert all(math.isfinite(v) for v in (pos.x, pos.y, pos.z)) and -1.3 < pos.z < -0.7
        assert acks == n_commands, "a hostile command was answered more than once"
        # no parameter changed
        for name, expect in ((b"COM_OBL_RC_ACT", 5), (b"COM_OF_LOSS_T", 1.0), (b"MPC_XY_VEL_MAX", 12.0),
                             (b"SYS_FAILURE_EN", 0)):
            c.send(c.mav.param_request_read_encode(1, 1, name, -1))
            pv = streaming(lambda x, n=name.decode(): x.get_type() == "PARAM_VALUE" and x.param_id == n, 3.0,
                           f"PARAM_VALUE {name!r}")
            value = int_from_float_bytes(pv.param_value) if pv.param_type == m.MAV_PARAM_TYPE_INT32 else pv.param_value
            assert value == expect, (name, value)
        # and a valid command is still acknowledged
        ack = c.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == m.MAV_RESULT_ACCEPTED
        # a valid PARAM_SET still works
        c.send(c.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", float_bytes_from_int(4), m.MAV_PARAM_TYPE_INT32))
        pv = streaming(lambda x: x.get_type() == "PARAM_VALUE" and x.param_id == "COM_OBL_RC_ACT", 3.0, "echo")
        assert int_from_float_bytes(pv.param_value) == 4
    stopped = sim.stopped
    assert stopped is not None
    counters = stopped["counters"]
    assert counters["handler_errors"] == 0
    assert counters["rx_bad"] >= 200 and counters["rx_refused"] >= 100
    assert len(stopped["ignored_types"]) <= 33
