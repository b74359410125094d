"""PX4 behaviour over MAVLink (pymavlink dialect): modes, arming, offboard, failsafe, telemetry, params.

Socket-free: `Px4Shim` takes datagrams in and gives datagrams out, driven by the vehicle's clock.
"""

from etasmc_sitl.shim.badinput import BadInput
from etasmc_sitl.shim.battery import BatteryPack, ChargeState, SimulatedBattery
from etasmc_sitl.shim.geo import GeoReference
from etasmc_sitl.shim.modes import FlightMode, LandedState, OffboardLossAction
from etasmc_sitl.shim.params import SHIM_PARAMS, ParamSpec, ParamTable, ParamType
from etasmc_sitl.shim.px4 import DEFAULT_STREAM_RATES_HZ, Px4Shim, Sensor, ShimCounters

__all__ = [
    "BadInput",
    "BatteryPack",
    "ChargeState",
    "DEFAULT_STREAM_RATES_HZ",
    "FlightMode",
    "GeoReference",
    "LandedState",
    "OffboardLossAction",
    "ParamSpec",
    "ParamTable",
    "ParamType",
    "Px4Shim",
    "SHIM_PARAMS",
    "Sensor",
    "ShimCounters",
    "SimulatedBattery",
]
