"""The parameter server: PX4's PARAM protocol (PARAM_REQUEST_LIST / _READ, PARAM_SET) over one table.

The table (`etasmc_sitl.shim.params.ParamTable`) holds the commander's own parameters (`SHIM_PARAMS`),
then every parameter the vehicle has (`Vehicle.params`, their definitions from
`etasmc_sitl.plant.params.PARAMS`, written through to the vehicle on every change), then MAV_SYS_ID
(read only). A PARAM_SET refused (by the table or by the vehicle) is answered with the value still
held, as PX4 does; a value is never clamped. INT32 values travel bytewise, as PX4's.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.errors import EtasmcError
from etasmc_sitl.plant.interface import Vehicle
from etasmc_sitl.plant.params import ParamSpec, ParamType
from etasmc_sitl.shim.badinput import BadInput
from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim.params import MAV_PARAM_TYPE, SHIM_PARAMS, ParamTable, vehicle_param_spec


class ParamServer:
    """The table of one vehicle's parameters and the vehicle behind it."""

    def __init__(self, vehicle: Vehicle, sysid: int) -> None:
        self._vehicle = vehicle
        values = {str(k): float(v) for k, v in vehicle.params.items()}
        self._vehicle_names = frozenset(values)
        specs: list[ParamSpec] = list(SHIM_PARAMS)
        own = {s.name for s in specs}
        specs += [vehicle_param_spec(name, value) for name, value in values.items() if name not in own]
        specs.append(ParamSpec("MAV_SYS_ID", ParamType.INT32, sysid, 1, 254, "", "system id (read only here)"))
        self.table = ParamTable(specs)
        for name in own & self._vehicle_names:     # shared ones (MIS_TAKEOFF_ALT): the vehicle's value
            self.table.set(name, values[name])

    def set(self, name: str, value: float) -> float:
        """Set a parameter (the vehicle's own ones are written through); returns the stored value.
        Refused -> ConfigError (the table's range) or the vehicle's EtasmcError; nothing changes then."""
        v = self.table.check(name, value)
        if name in self._vehicle_names:
            self._vehicle.set_param(name, v)      # the plant's limits win: raises, nothing stored
        return self.table.set(name, v)


# ================================================================== the PARAM protocol
def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


def param_value_message(table: ParamTable, name: str) -> Any:
    return mavlink.MAVLink_param_value_message(name.encode(), table.wire_value(name), MAV_PARAM_TYPE[table.spec(name).type],
                                               len(table), table.index(name))


def on_param_request_list(shim: ShimContext, msg: Any) -> None:
    if not shim.addressed_to_me(msg.target_system, msg.target_component):
        return
    for name in shim.params.names:
        shim.queue(param_value_message(shim.params, name))


def on_param_request_read(shim: ShimContext, msg: Any) -> None:
    if not shim.addressed_to_me(msg.target_system, msg.target_component):
        return
    table = shim.params
    name = table.name_at(msg.param_index) if msg.param_index >= 0 else _param_name(msg.param_id)
    if name is None or name not in table:
        shim.counters.rx_ignored += 1
        shim.bad_input.report(BadInput.UNKNOWN_PARAM, shim.wall_s,
                              f"PARAM_REQUEST_READ {_param_name(msg.param_id)!r} index {msg.param_index}")
        return
    shim.queue(param_value_message(table, name))


def on_param_set(shim: ShimContext, msg: Any) -> None:
    """PARAM_SET: stored only when in range, finite, of the parameter's MAV_PARAM_TYPE (and accepted
    by the vehicle); the PARAM_VALUE answer always carries the value now held, so a refusal is echoed
    with the old value (how PX4 and QGroundControl see one). Never clamped."""
    if not shim.addressed_to_me(msg.target_system, msg.target_component):
        return
    table = shim.params
    name = _param_name(msg.param_id)
    if name not in table:
        shim.counters.rx_ignored += 1
        if shim.bad_input.report(BadInput.UNKNOWN_PARAM, shim.wall_s, f"PARAM_SET {name!r}"):
            shim.statustext(mavlink.MAV_SEVERITY_WARNING, f"unknown param: {name}")
        return
    refusal = None
    if name == "MAV_SYS_ID":
        refusal = "parameter MAV_SYS_ID is read only here"
    else:
        try:
            shim.set_param(name, table.from_wire(name, msg.param_value, msg.param_type))
        except EtasmcError as exc:
            refusal = str(exc)
    shim.queue(param_value_message(table, name))
    if refusal is not None:
        shim.refuse(BadInput.PARAM_VALUE, refusal, f"Param {name} refused: {refusal}")
