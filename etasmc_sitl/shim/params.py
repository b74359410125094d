"""The PARAM protocol's table: PX4 names, types, defaults, limits, and PX4's bytewise value encoding.

PX4 transports an INT32 parameter in PARAM_VALUE/PARAM_SET's float field by copying its four bytes
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), not by converting the number; REAL32 is a float.

A value is never clamped: one out of its range, not finite, not whole for an INT32, or sent with another
MAV_PARAM_TYPE than the parameter's, is refused with a ConfigError and the parameter keeps its value.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

from etasmc_sitl.errors import ConfigError


class ParamType(enum.Enum):
    INT32 = 6     # MAV_PARAM_TYPE_INT32
    REAL32 = 9    # MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    type: ParamType
    default: float
    min_value: float = -math.inf
    max_value: float = math.inf
    description: str = ""

    def __post_init__(self) -> None:
        if not (1 <= len(self.name) <= 16) or not self.name.isascii():
            raise ConfigError(f"parameter name {self.name!r} must be 1-16 ASCII characters")
        if not (self.min_value <= self.default <= self.max_value):
            raise ConfigError(f"default of {self.name} ({self.default!r}) outside [{self.min_value}, {self.max_value}]")
        if self.type is ParamType.INT32 and self.default != math.floor(self.default):
            raise ConfigError(f"default of {self.name} ({self.default!r}) must be a whole number (INT32)")


# Parameters the shim itself implements (commander / navigator side of PX4).
SHIM_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("COM_OF_LOSS_T", ParamType.REAL32, 1.0, 0.0, 60.0, "offboard loss timeout, s (vehicle time)"),
    ParamSpec("COM_OBL_RC_ACT", ParamType.INT32, 5, 0, 7, "offboard loss action: 4 Land, 5 Hold (0-2 -> Hold without RC)"),
    ParamSpec("COM_DISARM_LAND", ParamType.REAL32, 2.0, -1.0, 20.0, "auto-disarm after landing, s (<= 0 off)"),
    ParamSpec("COM_DISARM_PRFLT", ParamType.REAL32, 10.0, -1.0, 20.0, "auto-disarm if no takeoff after arming, s (<= 0 off)"),
    ParamSpec("MIS_TAKEOFF_ALT", ParamType.REAL32, 2.5, 0.0, 80.0, "takeoff altitude above home, m"),
    ParamSpec("SYS_FAILURE_EN", ParamType.INT32, 0, 0, 1, "enable MAV_CMD_INJECT_FAILURE"),
    ParamSpec("NAV_MC_ALT_RAD", ParamType.REAL32, 0.05, 0.01, 5.0, "takeoff complete this close to its altitude, m (PX4 default 0.8)"),
    # PX4 SITL's battery simulator (src/modules/simulation/battery_simulator/battery_simulator_params.c)
    ParamSpec("SIM_BAT_DRAIN", ParamType.REAL32, 60.0, 1.0, 86400.0, "simulated battery: full to empty while armed, s"),
    ParamSpec("SIM_BAT_MIN_PCT", ParamType.REAL32, 50.0, 0.0, 100.0, "simulated battery: lowest state of charge, %"),
)


def float_bytes_from_int(value: int) -> float:
    """INT32 -> the float whose four bytes are the int's (PX4 bytewise encoding)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def int_from_float_bytes(value: float) -> int:
    """Inverse of float_bytes_from_int."""
    return struct.unpack("<i", struct.pack("<f", float(value)))[0]


class ParamTable:
    """An ordered table of parameters with their current values. Index order is insertion order."""

    def __init__(self, specs: tuple[ParamSpec, ...] | list[ParamSpec]) -> None:
        self._specs: dict[str, ParamSpec] = {}
        for spec in specs:
            if spec.name in self._specs:
                raise ConfigError(f"parameter {spec.name} defined twice")
            self._specs[spec.name] = spec
        self._names = list(self._specs)
        self._values: dict[str, float] = {s.name: s.default for s in self._specs.values()}

    def __contains__(self, name: str) -> bool:
        return name in self._specs

    def __len__(self) -> int:
        return len(self._names)

    @property
    def names(self) -> list[str]:
        return list(self._names)

    def spec(self, name: str) -> ParamSpec:
        return self._specs[name]

    def index(self, name: str) -> int:
        return self._names.index(name)

    def name_at(self, index: int) -> str | None:
        return self._names[index] if 0 <= index < len(self._names) else None

    def get(self, name: str) -> float:
        return self._values[name]

    def check(self, name: str, value: float) -> float:
        """The value as it would be stored; raises ConfigError (name, value, accepted range) when refused."""
        spec = self._specs.get(name)
        if spec is None:
            raise ConfigError(f"unknown parameter {name!r}; known: {', '.join(self._names)}")
        accepted = f"accepted: {_range_text(spec)}"
        try:
            v = float(value)
        except (TypeError, ValueError, OverflowError):
            raise ConfigError(f"parameter {name}: value {value!r} is not a number; {accepted}") from None
        if not math.isfinite(v):
            raise ConfigError(f"parameter {name}: value {v!r} is not finite; {accepted}")
        if not spec.min_value <= v <= spec.max_value:
            raise ConfigError(f"parameter {name}: value {v!r} out of range; {accepted}")
        if spec.type is ParamType.INT32 and v != math.floor(v):
            raise ConfigError(f"parameter {name}: value {v!r} is not a whole number; {accepted}")
        return v

    def set(self, name: str, value: float) -> float:
        """Store a value (never clamped: see `check`, which raises for anything refused); returns it."""
        v = self.check(name, value)
        self._values[name] = v
        return v

    def wire_value(self, name: str) -> float:
        """The value as the PARAM_VALUE float field carries it."""
        spec = self._specs[name]
        v = self._values[name]
        return float_bytes_from_int(int(v)) if spec.type is ParamType.INT32 else v

    def from_wire(self, name: str, raw: float, param_type: int | None = None) -> float:
        """A PARAM_SET float field -> the number it means for this parameter. `param_type` is the
        message's MAV_PARAM_TYPE: another type than the parameter's is refused (ConfigError), as PX4 does."""
        spec = self._specs.get(name)
        if spec is None:
            raise ConfigError(f"unknown parameter {name!r}; known: {', '.join(self._names)}")
        if param_type is not None and int(param_type) != spec.type.value:
            raise ConfigError(f"parameter {name} is {spec.type.name} (MAV_PARAM_TYPE {spec.type.value}), "
                              f"PARAM_SET sent MAV_PARAM_TYPE {param_type}; accepted: {_range_text(spec)}")
        if spec.type is ParamType.INT32:
            try:
                return float(int_from_float_bytes(raw))
            except (OverflowError, struct.error, TypeError, ValueError):
                raise ConfigError(f"parameter {name}: {raw!r} is not a 32-bit float carrying an INT32; "
                                  f"accepted: {_range_text(spec)}") from None
        return float(raw)


def _range_text(spec: ParamSpec) -> str:
    kind = "a whole number" if spec.type is ParamType.INT32 else "a finite number"
    return f"{kind} in [{spec.min_value:g}, {spec.max_value:g}]"
