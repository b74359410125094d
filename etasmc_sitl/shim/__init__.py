"""PX4 behaviour over MAVLink (pymavlink dialect): modes, arming, offboard, failsafe, telemetry, params.

Socket-free: `Px4Shim` takes datagrams in and gives datagrams out, driven by the vehicle's clock; it
assembles PX4's collaborators (commander, receiver, commands, parameter server, streams; see `px4`).
"""

from etasmc_sitl.plant.params import ParamSpec, ParamType
from etasmc_sitl.shim.badinput import BadInput
from etasmc_sitl.shim.battery import BatteryPack, ChargeState, SimulatedBattery
from etasmc_sitl.shim.commander import Commander, Sensor
from etasmc_sitl.shim.geo import GeoReference
from etasmc_sitl.shim.modes import FlightMode, LandedState, OffboardLossAction
from etasmc_sitl.shim.params import SHIM_PARAMS, ParamTable
from etasmc_sitl.shim.px4 import Px4Shim, ShimCounters
from etasmc_sitl.shim.streams import DEFAULT_STREAM_RATES_HZ

__all__ = [
    "BadInput",
    "BatteryPack",
    "ChargeState",
    "Commander",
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
