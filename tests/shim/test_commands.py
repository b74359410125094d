"""The table of command handlers (etasmc_sitl.shim.commands): what it holds, how parameters are read."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.shim.commander import Outcome
from etasmc_sitl.shim.commands import COMMAND_HANDLERS, MAV_RESULT, BadParam, whole


def test_the_table_holds_the_commands_px4_answers_here():
    assert set(COMMAND_HANDLERS) == {
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND,
        mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE,
        mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION,
        mavlink.MAV_CMD_GET_HOME_POSITION, mavlink.MAV_CMD_INJECT_FAILURE,
        # the navigator's (issue 24): missions, Return, speed, and the sensors' calibration
        mavlink.MAV_CMD_MISSION_START, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        mavlink.MAV_CMD_DO_PAUSE_CONTINUE, mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_CMD_PREFLIGHT_CALIBRATION,
        mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_CMD_DO_ORBIT, mavlink.MAV_CMD_DO_SET_HOME}


def test_every_outcome_has_its_mav_result():
    assert MAV_RESULT == {Outcome.ACCEPTED: mavlink.MAV_RESULT_ACCEPTED,
                          Outcome.TEMPORARILY_REJECTED: mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                          Outcome.DENIED: mavlink.MAV_RESULT_DENIED, Outcome.FAILED: mavlink.MAV_RESULT_FAILED}


def test_whole_parameters_as_px4_casts_them():
    p = (3.0, 255.0, -1.0, 2.5, math.nan, math.inf, 0.0)
    assert whole(p, 0, 0, 255, "x") == 3 and whole(p, 1, 0, 255, "x") == 255 and whole(p, 6, 0, 1, "x") == 0
    for i, detail in ((2, r"param3 \(mode\) = -1.0, accepted a whole number in 0..255"),
                      (3, r"param4 \(mode\) = 2.5"), (4, r"param5 \(mode\) = nan"), (5, r"param6 \(mode\) = inf")):
        with pytest.raises(BadParam, match=detail):
            whole(p, i, 0, 255, "mode")
