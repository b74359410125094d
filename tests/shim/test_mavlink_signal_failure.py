"""PX4's `mavlink_signal` failure (MAV_CMD_INJECT_FAILURE, FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL): the vehicle
acknowledges, then sends nothing at all until the failure is cleared, like a radio that died."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink
from shim_bench import Bench, of_type

from etasmc_sitl.shim.params import float_bytes_from_int, int_from_float_bytes

A = mavlink.MAV_RESULT_ACCEPTED


def test_signal_off_silences_everything_after_the_ack():
    b = Bench()
    b.run(0.5)
    (echo,) = of_type(b.set_param("SYS_FAILURE_EN", float_bytes_from_int(1), mavlink.MAV_PARAM_TYPE_INT32),
                      "PARAM_VALUE")
    assert int_from_float_bytes(echo.param_value) == 1
    ack = b.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL,
                    mavlink.FAILURE_TYPE_OFF)
    assert ack.result == A
    assert b.run(3.0) == []                           # no heartbeat, no telemetry for 3 s
    # still listening: the failure can be cleared, and the vehicle speaks again
    b.send(b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_INJECT_FAILURE, 0,
                                     mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, mavlink.FAILURE_TYPE_OK,
                                     0, 0, 0, 0, 0))
    out = b.run(1.5)
    assert of_type(out, "HEARTBEAT") and of_type(out, "LOCAL_POSITION_NED")


def test_signal_failure_needs_sys_failure_en():
    b = Bench()
    ack = b.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL,
                    mavlink.FAILURE_TYPE_OFF)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert of_type(b.run(1.5), "HEARTBEAT")
