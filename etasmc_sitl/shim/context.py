"""What a message handler and a stream encoder may use of the shim: the seam between `Px4Shim` (the
assembly, `etasmc_sitl.shim.px4`) and its collaborators' MAVLink code, so that they need not import it.

`Px4Shim` is the one implementation; a handler is `(ShimContext, message) -> None`, an encoder
`(ShimContext, VehicleState) -> message`.
"""

from __future__ import annotations

from typing import Any, Protocol

from etasmc_sitl.plant.interface import VehicleState
from etasmc_sitl.shim.badinput import BadInput, BadInputLog
from etasmc_sitl.shim.battery import SimulatedBattery
from etasmc_sitl.shim.commander import Commander
from etasmc_sitl.shim.modes import FlightMode
from etasmc_sitl.shim.params import ParamTable
from etasmc_sitl.shim.streams import StreamScheduler
from etasmc_sitl.shim.vision import LocalFrame, VisionAiding


class ShimContext(Protocol):
    sysid: int
    wall_s: float                     # wall time of the datagram or update being handled
    epoch_us: int                     # the vehicle clock's UNIX epoch (SYSTEM_TIME)
    counters: Any                     # ShimCounters
    bad_input: BadInputLog
    battery: SimulatedBattery
    commander: Commander
    streams: StreamScheduler
    vision: VisionAiding              # EKF2's aiding (external vision without GNSS)
    flight_log: Any                   # shim.flight_log.FlightLogger, or None (no logging)
    log_server: Any                   # shim.log_handler.LogServer
    ftp: Any                          # shim.ftp.FtpServer
    plans: Any                        # shim.plan.Plans: the mission, geofence and rally plans
    navigator: Any                    # shim.navigator.Navigator
    mission_manager: Any              # shim.missions.MissionManager: the mission protocol's transfer

    @property
    def local_origin_plant_ned_m(self) -> tuple[float, float, float]: ...

    @property
    def vision_mode(self) -> bool: ...

    def local_frame(self) -> LocalFrame: ...

    def local_position_valid(self) -> bool: ...

    def has_global_position(self) -> bool: ...

    def ignore(self, msg: Any) -> None: ...

    @property
    def mode(self) -> FlightMode: ...

    @property
    def time_s(self) -> float: ...

    @property
    def params(self) -> ParamTable: ...

    def set_param(self, name: str, value: float) -> float: ...

    def addressed_to_me(self, target_system: int, target_component: int | None = None) -> bool: ...

    def queue(self, msg: Any, heartbeat: bool = False) -> None: ...

    def send_message(self, msg_id: int) -> None: ...

    def statustext(self, severity: int, text: str) -> None: ...

    def refuse(self, kind: BadInput, detail: str, text: str | None = None, severity: int = ...) -> None: ...

    def flush_commander(self) -> None: ...

    def log_command(self, command: int, src_sys: int, src_comp: int, result: int) -> None: ...

    def note_setpoint_source(self, src_sys: int, src_comp: int) -> None: ...

    def fail_link(self, failed: bool) -> None: ...

    def time_since_boot_s(self, st: VehicleState | None = None) -> float: ...

    def local_position_ned_m(self, st: VehicleState | None = None) -> tuple[float, float, float]: ...

    def global_position(self, st: VehicleState) -> tuple[float, float, float]: ...

    def home_global(self) -> tuple[float, float, float]: ...

    def origin_global(self) -> tuple[float, float, float]: ...

    @property
    def boot_s(self) -> float: ...

    def to_plant(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]: ...

    def home_alt_amsl_m(self) -> float: ...

    def set_home_plant(self, plant_ned_m: tuple[float, float, float]) -> None: ...

    def throttle_fraction(self, st: VehicleState) -> float: ...
