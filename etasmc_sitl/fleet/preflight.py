"""The pre-arm gate: everything checked before any vehicle arms, and the table `--dry-run` prints.

Per vehicle: it is where its slot starts (within `[safety] max_start_distance_m` of its slot at the
leader's start, horizontally: a wrong reference point or a vehicle on the wrong mark is a flyaway),
disarmed and on the ground, healthy, its battery at least `min_battery_percent`, and the PX4
parameters the flight relies on read back from it and acceptable:

    COM_OF_LOSS_T   offboard loss timeout: > 3 setpoint periods, <= max_offboard_loss_s
    COM_OBL_RC_ACT  offboard loss action: not 6 (Terminate) or 7 (Disarm): a lost link must not drop it
    MPC_XY_VEL_MAX  >= max_speed_m_s (else PX4 clips the law's commands without telling it)
    COM_DISARM_LAND > 0 (the flight ends when every vehicle has landed and disarmed itself)
    MIS_TAKEOFF_ALT the mission's take-off altitude (set by the flight, read back)

and every link can carry the telemetry the flight asks for (`links.link_budgets`). With positions from
motion capture forwarded to PX4 (the paper's Vicon setup) also: EKF2_EV_CTRL fuses the external vision's
horizontal and vertical position, EKF2_HGT_REF is vision, and each vehicle's own position (what its
EKF made of the forwarded poses) is where its mocap body is: a body named for the wrong vehicle, or a
vehicle not using the poses, would fly the formation with swapped or stale positions. Every problem of
every vehicle is collected, so one refusal names all of them.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from etasmc_sitl.errors import EtasmcError, LinkError
from etasmc_sitl.fleet.link.commands import command
from etasmc_sitl.fleet.link.port import VehiclePort
from etasmc_sitl.fleet.links import USABLE_FRACTION, LinkBudget
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.runlog import dictionary

SETPOINT_PERIOD_S = 0.05                 # MAVSDK repeats offboard setpoints at 20 Hz
PARAM_READ_TIMEOUT_S = 3.0
UNSAFE_OFFBOARD_LOSS_ACTIONS = {6: "Terminate", 7: "Disarm"}
EV_POSITION_BITS = 0b11              # EKF2_EV_CTRL: bit 0 horizontal position, bit 1 vertical position
EKF2_HGT_REF_VISION = 3
BODY_VEHICLE_TOLERANCE_M = 0.3


class PreflightRefused(EtasmcError):
    """The gate found problems: nothing was armed."""

    def __init__(self, problems: list[str], table: str) -> None:
        super().__init__("refused before arming: " + "; ".join(problems))
        self.problems = problems
        self.table = table


@dataclass(frozen=True)
class ParamCheck:
    name: str
    kind: str                                        # "float" | "int" (MAVSDK's getter)
    problem: Callable[[float, Mission], str | None]  # None when acceptable


PARAM_CHECKS = (
    ParamCheck("COM_OF_LOSS_T", "float", lambda v, m: (
        None if 3 * SETPOINT_PERIOD_S < v <= m.safety.max_offboard_loss_s else
        f"COM_OF_LOSS_T = {v:g} s: accepted ({3 * SETPOINT_PERIOD_S:g}, {m.safety.max_offboard_loss_s:g}] s "
        "([safety] max_offboard_loss_s; PX4's default 1)")),
    ParamCheck("COM_OBL_RC_ACT", "int", lambda v, m: (
        f"COM_OBL_RC_ACT = {v:g} ({UNSAFE_OFFBOARD_LOSS_ACTIONS[int(v)]}): a lost link would drop the vehicle; "
        "use 5 (Hold) or 4 (Land)" if int(v) in UNSAFE_OFFBOARD_LOSS_ACTIONS else None)),
    ParamCheck("MPC_XY_VEL_MAX", "float", lambda v, m: (
        None if v >= m.safety.max_speed_m_s else
        f"MPC_XY_VEL_MAX = {v:g} m/s is below [safety] max_speed_m_s = {m.safety.max_speed_m_s:g}: PX4 would clip "
        "the law's commands; lower max_speed_m_s or raise MPC_XY_VEL_MAX")),
    ParamCheck("COM_DISARM_LAND", "float", lambda v, m: (
        None if v > 0 else f"COM_DISARM_LAND = {v:g}: PX4 would not disarm after landing (the flight waits for it); "
        "set it > 0 (PX4's default 2)")),
    ParamCheck("MIS_TAKEOFF_ALT", "float", lambda v, m: (
        None if abs(v - m.sequence.takeoff_alt_m) < 0.01 else
        f"MIS_TAKEOFF_ALT = {v:g} m, the mission takes off to {m.sequence.takeoff_alt_m:g} m (not set?)")),
)


@dataclass
class VehicleCheck:
    follower: int
    sysid: int
    position_m: tuple[float, float, float]        # paper frame
    slot_m: tuple[float, float]                   # the slot at the leader's start, paper frame x, y
    distance_to_slot_m: float
    battery_percent: float
    mode: str
    armed: bool
    in_air: bool
    health: str
    params: dict[str, float] = field(default_factory=dict)
    link: str = ""
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


MOCAP_PARAM_CHECKS = (
    ParamCheck("EKF2_EV_CTRL", "int", lambda v, m: (
        None if int(v) & EV_POSITION_BITS == EV_POSITION_BITS else
        f"EKF2_EV_CTRL = {v:g}: the external vision's horizontal and vertical position are not fused (bits 0 and 1, "
        "value 3 or more); the forwarded mocap poses would not be the vehicle's position")),
    ParamCheck("EKF2_HGT_REF", "int", lambda v, m: (
        None if int(v) == EKF2_HGT_REF_VISION else
        f"EKF2_HGT_REF = {v:g}: the height reference is not vision (3); indoors the barometer drifts from the mocap")),
)


def body_problems(body: str, body_pos_m, vehicle_pos_m) -> list[str]:
    """A mocap body not seen, or not where its vehicle says it is."""
    if not np.all(np.isfinite(body_pos_m)):
        return [f"its motion-capture body {body!r} is not in the frames (occluded, or named otherwise?)"]
    d = float(np.linalg.norm(np.asarray(body_pos_m) - np.asarray(vehicle_pos_m)))
    if not math.isfinite(d) or d > BODY_VEHICLE_TOLERANCE_M:
        return [f"it reports its position {d:.2f} m from its body {body!r} (accepted {BODY_VEHICLE_TOLERANCE_M:g} m): the "
                "wrong body for this vehicle, or the vehicle does not use the forwarded poses"]
    return []


def shared_link_problems(v: VehiclePort, links: list[VehiclePort]) -> list[str]:
    """Forwarded mocap poses need a link of the vehicle's own: VISION_POSITION_ESTIMATE and ODOMETRY have no
    target system, so MAVSDK sends them to every vehicle on the link, and each would take the others'
    bodies for its own position."""
    others = sorted(o.sysid for o in links if o is not v and o.url == v.url)
    if not others:
        return []
    return [f"it shares the link {v.url} with vehicle(s) {others}: the mocap poses forwarded to it would reach "
            "them too (VISION_POSITION_ESTIMATE has no target system) and each would take the others' bodies for "
            "its own position; give every vehicle its own link (one --connect URL each)"]


async def read_params(v: VehiclePort, *, mocap: bool = False) -> tuple[dict[str, float], list[str]]:
    """The gate's parameters, read back from the vehicle (a lost answer is asked again); with `mocap`, the
    external-vision ones too."""
    values, problems = {}, []
    for check in PARAM_CHECKS + (MOCAP_PARAM_CHECKS if mocap else ()):
        try:
            values[check.name] = float(await command(lambda c=check: v.get_param(c.name, c.kind), PARAM_READ_TIMEOUT_S,
                                                     f"vehicle {v.sysid}: read {check.name}"))
        except LinkError as exc:
            problems.append(f"cannot read {check.name}: {exc}")
    return values, problems


def check_vehicle(mission: Mission, i: int, v: VehiclePort, position_m: np.ndarray,
                  params: dict[str, float], param_problems: list[str], link: LinkBudget | None) -> VehicleCheck:
    """Every check of one vehicle (follower i, 0-based) from what it reported."""
    lt = v.latest
    start = np.asarray(mission.sequence.leader_start, float)
    slot = start[:2] - np.asarray(mission.formation.delta[i], float)[:2]
    dist = float(np.hypot(*(np.asarray(position_m[:2]) - slot)))
    c = VehicleCheck(i + 1, v.sysid, tuple(float(x) for x in position_m), (float(slot[0]), float(slot[1])), dist,
                     lt.battery_percent, lt.flight_mode, lt.armed, lt.in_air, lt.health_detail, params,
                     link.describe() if link else "")
    s = mission.safety
    p = c.problems
    if not math.isfinite(dist) or dist > s.max_start_distance_m:
        p.append(f"{dist:.1f} m from its slot ({slot[0]:.2f}, {slot[1]:.2f}) at the leader's start (accepted: "
                 f"[safety] max_start_distance_m = {s.max_start_distance_m:g}); a wrong [frame] reference or the "
                 "wrong vehicle on this mark?")
    if lt.armed:
        p.append("already armed")
    if lt.in_air:
        p.append("already in the air")
    if not lt.health_ok:
        said = f"; it said: {' | '.join(lt.status_texts[-3:])}" if lt.status_texts else ""
        p.append(f"not healthy ({lt.health_detail}){said}")
    if not (math.isfinite(lt.battery_percent) and lt.battery_percent >= s.min_battery_percent):
        p.append(f"battery {lt.battery_percent:.0f} % (accepted: >= [safety] min_battery_percent = "
                 f"{s.min_battery_percent:g} %)")
    p.extend(param_problems)
    for check in PARAM_CHECKS + MOCAP_PARAM_CHECKS:
        if check.name in params:
            problem = check.problem(params[check.name], mission)
            if problem:
                p.append(problem)
    if link is not None and not link.ok:
        p.append(f"link {link.describe()}: more than {100 * USABLE_FRACTION:.0f} % of what it carries (the telemetry the law "
                 "needs does not fit: use a faster link, fewer vehicles per link, or a lower telemetry rate)")
    return c


TABLE_COLUMNS = dictionary.columns(dictionary.PREFLIGHT)   # preflight-ALG.csv, units in docs/records.md


def table_rows(checks: list[VehicleCheck]) -> list[dict[str, Any]]:
    rows = []
    for c in checks:
        r = {"follower": c.follower, "sysid": c.sysid, "pos_x_m": c.position_m[0], "pos_y_m": c.position_m[1],
             "pos_z_m": c.position_m[2], "slot_pos_x_m": c.slot_m[0], "slot_pos_y_m": c.slot_m[1],
             "distance_to_slot_m": c.distance_to_slot_m, "battery_percent": c.battery_percent, "mode": c.mode,
             "armed": c.armed, **{k: c.params.get(k, math.nan) for k in (pc.name for pc in PARAM_CHECKS)},
             "link": c.link, "verdict": "ok" if c.ok else "; ".join(c.problems)}
        rows.append(r)
    return rows


def format_table(checks: list[VehicleCheck]) -> str:
    """A fixed-width table, one row per vehicle, then each vehicle's problems."""
    head = ("follower", "sysid", "x m", "y m", "z m", "to slot m", "battery %", "mode", "armed",
            *(pc.name for pc in PARAM_CHECKS), "verdict")
    rows = []
    for c in checks:
        rows.append((str(c.follower), str(c.sysid), *(f"{x:.2f}" for x in c.position_m), f"{c.distance_to_slot_m:.2f}",
                     f"{c.battery_percent:.0f}", c.mode, "yes" if c.armed else "no",
                     *(f"{c.params[n]:g}" if n in c.params else "?" for n in (pc.name for pc in PARAM_CHECKS)),
                     "ok" if c.ok else f"{len(c.problems)} problem(s)"))
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(x.rjust(w) for x, w in zip(r, widths)) for r in rows]
    links = sorted({c.link for c in checks if c.link})
    lines += [f"link {s}" for s in links]
    for c in checks:
        lines += [f"follower {c.follower} (sysid {c.sysid}): {problem}" for problem in c.problems]
    return "\n".join(lines)


def write_csv(checks: list[VehicleCheck], path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=TABLE_COLUMNS)
        w.writeheader()
        w.writerows(table_rows(checks))
