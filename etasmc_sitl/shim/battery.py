"""A simulated 4S LiPo with the semantics of PX4 SITL's own battery simulator.

Source: PX4-Autopilot `src/modules/simulation/battery_simulator/BatterySimulator.cpp` (time-based
mode) and `battery_simulator_params.c`:

* while armed, the state of charge falls linearly, by 1 / SIM_BAT_DRAIN per second (SIM_BAT_DRAIN,
  default 60 s, range 1..86400 s, is the time from full to empty), and never below SIM_BAT_MIN_PCT
  (default 50 %, range 0..100 %), so with the defaults it reaches its floor after 30 s and stays there;
* when disarmed the pack is full again at once (PX4 SITL "refills" on disarm);
* the pack voltage is interpolated linearly between the empty and the full cell voltage
  (BAT1_V_EMPTY 3.6 V and BAT1_V_CHARGED 4.05 V, `src/lib/battery/module.yaml`) times the cell count
  (PX4 SITL sets BAT1_N_CELLS 4 in `ROMFS/px4fmu_common/init.d-posix/rcS`); there is no current sensor
  (current -1);
* MAV_CMD_INJECT_FAILURE, FAILURE_UNIT_SYSTEM_BATTERY, FAILURE_TYPE_OFF forces the empty voltage
  (instance 0 only, as PX4; FAILURE_TYPE_OK clears it).

PX4's battery library turns that voltage back into the remaining charge (so remaining = state of
charge here, as no current means no load compensation) and into a warning level from BAT_LOW_THR
(0.15), BAT_CRIT_THR (0.07) and BAT_EMERGEN_THR (0.05). Any warning fails PX4's arming check
("Low battery level"). The failsafe that PX4 takes on a low battery in flight (COM_LOW_BAT_ACT) is
not modelled.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.errors import ConfigError


class ChargeState(enum.Enum):
    """PX4's battery warning, as MAV_BATTERY_CHARGE_STATE (MAVLink's numbers: OK is 1)."""

    OK = mavlink.MAV_BATTERY_CHARGE_STATE_OK
    LOW = mavlink.MAV_BATTERY_CHARGE_STATE_LOW
    CRITICAL = mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
    EMERGENCY = mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY


class BatteryWarning(enum.IntEnum):
    """The same warning in PX4's own numbers, uORB battery_status.warning (PX4-Autopilot
    msg/versioned/BatteryStatus.msg: WARNING_NONE 0, BATTERY_WARNING_LOW 1, _CRITICAL 2, _EMERGENCY 3):
    what a ULog holds. MAVLink's charge state is this plus one (PX4's mavlink BATTERY_STATUS stream adds it)."""

    NONE = 0
    LOW = 1
    CRITICAL = 2
    EMERGENCY = 3


PX4_WARNING = {ChargeState.OK: BatteryWarning.NONE, ChargeState.LOW: BatteryWarning.LOW,
               ChargeState.CRITICAL: BatteryWarning.CRITICAL, ChargeState.EMERGENCY: BatteryWarning.EMERGENCY}


@dataclass(frozen=True, slots=True)
class BatteryPack:
    """The pack and PX4's thresholds (PX4 parameter names in the comments)."""

    cells: int = 4                      # BAT1_N_CELLS (PX4 SITL)
    empty_cell_v: float = 3.6           # BAT1_V_EMPTY
    charged_cell_v: float = 4.05        # BAT1_V_CHARGED
    low_fraction: float = 0.15          # BAT_LOW_THR
    critical_fraction: float = 0.07     # BAT_CRIT_THR
    emergency_fraction: float = 0.05    # BAT_EMERGEN_THR

    def __post_init__(self) -> None:
        if not (isinstance(self.cells, int) and 1 <= self.cells <= 10):
            raise ConfigError(f"battery cells must be a whole number in 1..10, got {self.cells!r}")
        if not (0.0 < self.empty_cell_v < self.charged_cell_v <= 5.0):
            raise ConfigError(f"battery cell voltages must satisfy 0 < empty < charged <= 5 V, got "
                              f"{self.empty_cell_v!r}, {self.charged_cell_v!r}")
        if not (0.0 <= self.emergency_fraction <= self.critical_fraction <= self.low_fraction < 1.0):
            raise ConfigError("battery thresholds must satisfy 0 <= emergency <= critical <= low < 1, got "
                              f"{self.emergency_fraction!r}, {self.critical_fraction!r}, {self.low_fraction!r}")


class SimulatedBattery:
    """State of charge on the vehicle clock; `update` once per commander tick."""

    def __init__(self, pack: BatteryPack = BatteryPack()) -> None:
        self.pack = pack
        self.forced_empty = False
        self._soc = 1.0
        self._last_s: float | None = None

    def update(self, now_s: float, armed: bool, drain_s: float, min_pct: float) -> None:
        """Advance to vehicle time `now_s` (SIM_BAT_DRAIN `drain_s`, SIM_BAT_MIN_PCT `min_pct`)."""
        if armed:
            if self._last_s is not None and now_s > self._last_s and drain_s > 0.0:
                self._soc -= (now_s - self._last_s) / drain_s
            self._last_s = now_s
        else:
            self._soc = 1.0
            self._last_s = None
        floor = min(max(min_pct / 100.0, 0.0), 1.0) if math.isfinite(min_pct) else 0.0
        self._soc = min(max(self._soc, floor), 1.0)

    @property
    def remaining_fraction(self) -> float:
        """Remaining charge, 0..1, as PX4's battery library estimates it from the voltage."""
        return 0.0 if self.forced_empty else self._soc

    @property
    def cell_voltage_v(self) -> float:
        p = self.pack
        return p.empty_cell_v + self.remaining_fraction * (p.charged_cell_v - p.empty_cell_v)

    @property
    def voltage_v(self) -> float:
        return self.pack.cells * self.cell_voltage_v

    @property
    def charge_state(self) -> ChargeState:
        r, p = self.remaining_fraction, self.pack
        if r < p.emergency_fraction:
            return ChargeState.EMERGENCY
        if r < p.critical_fraction:
            return ChargeState.CRITICAL
        if r < p.low_fraction:
            return ChargeState.LOW
        return ChargeState.OK

    @property
    def px4_warning(self) -> BatteryWarning:
        """The warning as uORB battery_status.warning has it (0 none, 1 low, 2 critical, 3 emergency)."""
        return PX4_WARNING[self.charge_state]

    @property
    def warning(self) -> bool:
        """PX4 fails its arming check on any battery warning."""
        return self.charge_state is not ChargeState.OK
