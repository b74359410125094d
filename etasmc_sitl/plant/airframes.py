"""The airframes JSBSim can fly here, and what the inner loop must know about each.

* "qav250": ours, `aircraft/qav250/qav250.xml` (found by `etasmc_sitl.resources.data_dir`, in a checkout
  or installed with the package; motor tables, lag, rotor drag all in the file; the
  thrust and torque tables and the rotor geometry are read back from it so the mixer inverts the
  very table JSBSim uses).
* "F450": JSBSim's bundled quadrotor, loaded from `jsbsim.get_default_root_dir()`. Its files are
  used as they are; a wrapper model written to a temporary directory at load time includes them by
  absolute path and adds the same rotor drag as the QAV250's (the bundled F450 has only a tiny
  quadratic body drag, so wind would barely move it). Its static thrust curve and torque ratio were
  measured on jsbsim 1.3.3 with `forces/hold-down` set (2 s at each command, steady state).

Both use PX4's quad-X order: 0 front-right, 1 aft-left, 2 front-left, 3 aft-right, yaw sign
+1, +1, -1, -1 (raising motors 0 and 1 yaws nose-right).
"""

from __future__ import annotations

import logging
import re
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import jsbsim

from etasmc_sitl.errors import ConfigError, PlantError
from etasmc_sitl.resources import data_dir

_log = logging.getLogger(__name__)

AIRCRAFT_NAMES = ("qav250", "F450")
YAW_SIGNS = (1.0, 1.0, -1.0, -1.0)


@dataclass(frozen=True, slots=True)
class Airframe:
    """What the mixer and the loops need to know about one airframe (SI, body FRD)."""

    name: str
    motor_xy_frd_m: tuple[tuple[float, float], ...]     # rotor positions from the CG, body x fwd, y right
    thrust_table_u: tuple[float, ...]                   # command breakpoints, 0..1
    thrust_table_n: tuple[float, ...]                   # static thrust per motor at those commands
    torque_ratio_m: float                               # yaw reaction torque / thrust
    cmd_properties: tuple[str, ...]                     # JSBSim properties taking the 4 commands
    rest_height_m: float                                # CG height above ground when resting on the gear
    idle_cmd: float                                     # motor command when armed on the ground
    rotor_drag_coef_s_m: float                          # c in D = -c T_total v_air (rotor plane)
    drag_x_property: str                                # rotor drag, body x, newtons
    drag_y_property: str

    def __post_init__(self) -> None:
        if len(self.motor_xy_frd_m) != 4 or len(self.cmd_properties) != 4:
            raise PlantError(f"airframe {self.name}: a quad needs 4 motors")
        u, t = self.thrust_table_u, self.thrust_table_n
        if len(u) != len(t) or len(u) < 2 or u[0] != 0.0 or u[-1] != 1.0:
            raise PlantError(f"airframe {self.name}: thrust table must run from u = 0 to 1")
        if any(b <= a for a, b in zip(t, t[1:])):
            raise PlantError(f"airframe {self.name}: thrust must increase with command")

    @property
    def max_thrust_n(self) -> float:
        return self.thrust_table_n[-1]


def _qav250_airframe() -> Airframe:
    path = data_dir("aircraft") / "qav250" / "qav250.xml"
    root = ET.parse(path).getroot()
    def table(name: str) -> list[float]:
        el = root.find(f".//fcs_function[@name='{name}']//tableData")
        if el is None or el.text is None:
            raise PlantError(f"{path}: no table {name}")
        return [float(x) for x in el.text.split()]

    nums = table("fcs/motor-thrust-n-0")
    torque = table("fcs/motor-torque-nm-0")
    if torque[0::2] != nums[0::2]:
        raise PlantError(f"{path}: thrust and torque tables must share their command rows")
    # the mixer's yaw model is torque = ratio x thrust: the table's mean ratio
    ratios = [q / t for q, t in zip(torque[1::2], nums[1::2]) if t > 0.0]
    torque_ratio = sum(ratios) / len(ratios)
    props = {p.text.strip(): float(p.get("value", "nan")) for p in root.iter("property")
             if p.text and p.get("value") is not None}
    motors = []
    for i in range(4):
        loc = root.find(f".//external_reactions/force[@name='thrust-{i}']/location")
        if loc is None:
            raise PlantError(f"{path}: no thrust-{i} force")
        xs, ys = float(loc.findtext("x")), float(loc.findtext("y"))
        motors.append((-xs, ys))   # structural x is aft
    contacts = [float(c.find("location").findtext("z")) for c in root.iter("contact")]
    return Airframe(
        name="qav250",
        motor_xy_frd_m=tuple(motors),
        thrust_table_u=tuple(nums[0::2]),
        thrust_table_n=tuple(nums[1::2]),
        torque_ratio_m=torque_ratio,
        cmd_properties=tuple(f"fcs/motor-cmd-norm-{i}" for i in range(4)),
        rest_height_m=-min(contacts),
        idle_cmd=0.05,
        rotor_drag_coef_s_m=props["aero/rotor-drag-coef-s_m"],
        drag_x_property="aero/rotor-drag-x-n",
        drag_y_property="aero/rotor-drag-y-n",
    )


_F450_ARM_M = 0.1651
# Static thrust per motor (N) versus command, measured (see the module docstring).
_F450_THRUST_N = (0.0, 0.2409, 0.928, 1.9758, 3.3229, 4.9235, 6.7425, 8.7522, 10.9302, 13.2583, 15.7213)


def _f450_airframe() -> Airframe:
    a = _F450_ARM_M
    return Airframe(
        name="F450",
        motor_xy_frd_m=((a, a), (-a, -a), (a, -a), (-a, a)),
        thrust_table_u=tuple(i / 10 for i in range(11)),
        thrust_table_n=_F450_THRUST_N,
        torque_ratio_m=0.0196,      # moments/n-prop-lbsft over the thrust difference, measured
        cmd_properties=("fcs/cmdFR_ext_nd", "fcs/cmdAL_ext_nd", "fcs/cmdFL_ext_nd", "fcs/cmdAR_ext_nd"),
        rest_height_m=0.1524,       # its Gear.xml contacts, 0.1524 m below the CG
        idle_cmd=0.05,
        # Same per-thrust coefficient as the QAV250 (rotor drag per newton of thrust depends weakly
        # on rotor size): k = 0.0306 x 13.7 N = 0.42 N/(m/s) at hover for the 1.4 kg F450.
        rotor_drag_coef_s_m=0.0306,
        drag_x_property="aero/rotor-drag-x-n",
        drag_y_property="aero/rotor-drag-y-n",
    )


def airframe(name: str) -> Airframe:
    """The airframe description for an accepted aircraft name, else ConfigError."""
    if name == "qav250":
        return _qav250_airframe()
    if name == "F450":
        return _f450_airframe()
    raise ConfigError(f"unknown aircraft {name!r}; accepted: {', '.join(AIRCRAFT_NAMES)}")


_F450_DRAG_XML = """
  <system name="rotor drag (etasmc_sitl)">
    <property value="{c}"> aero/rotor-drag-coef-s_m </property>
    <channel name="rotor drag">
      <fcs_function name="fcs/thrust-total-n">
        <function>
          <product>
            <value> 4.448222 </value>
            <sum>
              <property> propulsion/engine[0]/thrust-lbs </property>
              <property> propulsion/engine[1]/thrust-lbs </property>
              <property> propulsion/engine[2]/thrust-lbs </property>
              <property> propulsion/engine[3]/thrust-lbs </property>
            </sum>
          </product>
        </function>
      </fcs_function>
      <fcs_function name="aero/rotor-drag-x-n">
        <function> <product> <value> -0.3048 </value> <property> aero/rotor-drag-coef-s_m </property>
          <property> fcs/thrust-total-n </property> <property> velocities/u-aero-fps </property> </product> </function>
      </fcs_function>
      <fcs_function name="aero/rotor-drag-y-n">
        <function> <product> <value> -0.3048 </value> <property> aero/rotor-drag-coef-s_m </property>
          <property> fcs/thrust-total-n </property> <property> velocities/v-aero-fps </property> </product> </function>
      </fcs_function>
    </channel>
  </system>
  <external_reactions>
    <force name="rotor-drag-x" frame="BODY">
      <function> <product> <value> 0.224809 </value> <property> aero/rotor-drag-x-n </property> </product> </function>
      <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <direction> <x> 1 </x> <y> 0 </y> <z> 0 </z> </direction>
    </force>
    <force name="rotor-drag-y" frame="BODY">
      <function> <product> <value> 0.224809 </value> <property> aero/rotor-drag-y-n </property> </product> </function>
      <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <direction> <x> 0 </x> <y> 1 </y> <z> 0 </z> </direction>
    </force>
  </external_reactions>
"""


class _JsbsimLog(jsbsim.FGLogger):
    """Routes JSBSim's console output to `logging`: fatal errors as warnings, the rest at debug
    (the bundled F450 always reports sensor properties it cannot tie, harmlessly)."""

    def __init__(self) -> None:
        super().__init__()
        self._parts: list[str] = []
        self._level = None

    def set_level(self, level) -> None:
        self._parts = []
        self._level = level

    def file_location(self, filename, line) -> None:
        self._parts.append(f"{filename}:{line}: ")

    def message(self, message) -> None:
        self._parts.append(message)

    def format(self, format) -> None:
        pass

    def flush(self) -> None:
        text = "".join(self._parts).strip()
        self._parts = []
        if not text:
            return
        name = getattr(self._level, "name", "")
        if name == "FATAL":
            _log.warning("jsbsim: %s", text)
        else:
            _log.debug("jsbsim: %s", text)


_LOGGER_INSTALLED: list[_JsbsimLog] = []


def _install_logger() -> None:
    if not _LOGGER_INSTALLED:
        lg = _JsbsimLog()
        jsbsim.set_logger(lg)
        _LOGGER_INSTALLED.append(lg)


def load_fdm(frame: Airframe, dt_s: float) -> jsbsim.FGFDMExec:
    """A fresh FGFDMExec with the airframe loaded and dt set (initial conditions not yet run)."""
    _install_logger()
    root = Path(jsbsim.get_default_root_dir())
    fdm = jsbsim.FGFDMExec(str(root))
    fdm.set_debug_level(0)
    engine, systems = str(root / "engine"), str(root / "systems")
    if frame.name == "qav250":
        ok = fdm.load_model_with_paths("qav250", str(data_dir("aircraft")), engine, systems)
    elif frame.name == "F450":
        src_dir = root / "aircraft" / "F450"
        text = (src_dir / "F450.xml").read_text(encoding="utf-8")

        def absolute(m: re.Match) -> str:
            f = src_dir / m.group(1)
            return f'file="{f}"' if f.exists() else m.group(0)   # Sensor*.xml come from systems/

        text = re.sub(r'file="([^"]+)"', absolute, text)
        text = text.replace("</fdm_config>", _F450_DRAG_XML.format(c=frame.rotor_drag_coef_s_m) + "</fdm_config>")
        with tempfile.TemporaryDirectory(prefix="etasmc_f450_") as tmp:
            (Path(tmp) / "F450").mkdir()
            (Path(tmp) / "F450" / "F450.xml").write_text(text, encoding="utf-8")
            ok = fdm.load_model_with_paths("F450", tmp, engine, systems)
    else:  # pragma: no cover - airframe() guards the names
        raise ConfigError(f"unknown aircraft {frame.name!r}")
    if not ok:
        raise PlantError(f"JSBSim could not load aircraft {frame.name!r}")
    fdm.set_dt(dt_s)
    return fdm
