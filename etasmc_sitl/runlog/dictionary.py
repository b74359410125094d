"""The data dictionary of every run-folder file: each column's unit, frame and meaning, per file. The one
source of truth: the writers check what they write against it (an unknown column raises `RecordError`) and
attach it to parquet files as field metadata; `docs/records.md` is generated from it
(`python -m etasmc_sitl.runlog.dictionary`, `--check` to compare); the readers rename the columns of run
folders written before the names below (`RENAMED`, one table) so old runs still read.

The naming rule (NAMING_RULE, also at the top of docs/records.md):
- a dimensional column ends in its unit: `_m`, `_m_s` (m/s), `_s`, `_1_s` (1/s), `_1_m_s` (1/(m s)), `_n`
  (newton): the first token is the numerator (`1` if none), the others divide it (UNIT_SUFFIX);
- a vector component says its frame before the unit: paper frame `_x/_y/_z` (x east, y north, z up), NED
  `_north/_east/_down`;
- labels, flags, counts and pure numbers carry no unit;
- a column that repeats a parameter keeps the parameter's own name (a scenario or mission key such as `tau`,
  `beta`, `alg37_D`, a PX4 parameter such as `COM_OF_LOSS_T`), so a row matches the file that set it; its
  unit is in the dictionary (`Column.parameter`);
- one quantity has one name in every file; the paper's symbols (xt, S, K0..K2, rho, dh, q, G, e) are kept
  as the stem where the paper names the quantity, with the equation in the description.

Standard library only: the simulator (which writes the truth CSV) imports it without pandas or pyarrow.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from etasmc_sitl.errors import RecordError

NAMING_RULE = """\
- A dimensional column ends in its unit: `_m`, `_m_s` (m/s), `_s`, `_1_s` (1/s), `_1_m_s` (1/(m s)), `_n`
  (newton). The first token is the numerator (`1` when there is none), the tokens after it divide it.
- A vector component names its frame before the unit: the paper frame as `_x`, `_y`, `_z` (x east, y north,
  z up), NED as `_north`, `_east`, `_down`.
- Labels, flags, counts and pure numbers carry no unit (unit `-` below).
- A column that repeats a parameter keeps the parameter's own name, so that a row matches the file that set
  it: a scenario or study key (`tau`, `beta`, `amplitude`, `alg37_D`, ...; `max_abs_d` is the scenario's
  max |d|) or a PX4 parameter (`COM_OF_LOSS_T`, ...). Its unit is in the tables below (column "parameter").
- One quantity has one name in every file. The paper's symbols (xt, S, K0..K2, rho, dh, q, G, e) stay the
  stem where the paper names the quantity; the description gives the equation.
- A row about a vehicle has both `sysid` (its MAVLink system id) and `follower` (its index in the paper's
  formation, 1..N). The numerical study simulates followers, not vehicles: its files have `follower` only."""

UNIT_SUFFIX = {"m": "_m", "m/s": "_m_s", "s": "_s", "1/s": "_1_s", "1/(m s)": "_1_m_s", "N": "_n",
               "1/m": "_1_m", "rad/s": "_rad_s", "Hz": "_hz", "ms": "_ms", "%": "_percent"}
NO_UNIT = "-"
PAPER, NED = "paper", "NED"
AXES = {PAPER: ("x", "y", "z"), NED: ("north", "east", "down")}


@dataclass(frozen=True)
class Column:
    name: str
    unit: str            # a key of UNIT_SUFFIX, or NO_UNIT
    frame: str           # PAPER, NED or ""
    description: str
    parameter: bool = False   # repeats a parameter under its own name: no unit suffix (NAMING_RULE)


@dataclass(frozen=True)
class RunFile:
    name: str            # the file's name in the run folder
    written_by: str
    description: str
    columns: tuple[str, ...]


def _vec(stem: str, unit: str, frame: str, what: str) -> list[Column]:
    return [Column(f"{stem}_{a}{UNIT_SUFFIX[unit]}", unit, frame, f"{what}, {a} component")
            for a in AXES[frame]]


_ALL: list[Column] = [
    Column("algorithm", NO_UNIT, "", "the law flown or simulated: proposed, alg37 or alg27"),
    Column("follower", NO_UNIT, "", "the follower's index in the paper's formation, 1..N"),
    Column("sysid", NO_UNIT, "", "the vehicle's MAVLink system id"),
    Column("instance", NO_UNIT, "", "the simulator's vehicle instance, 0..N-1 (system id = instance + 1)"),
    Column("position_source", NO_UNIT, "",
           "where the law's positions came from: px4 (vehicle telemetry), mocap (motion capture) or ulog "
           "(the vehicle's own log, `etasmc-sitl ulog`)"),
    Column("mode", NO_UNIT, "", "the vehicle's PX4 flight mode"),
    Column("t_s", "s", "", "mission time: 0 at the law's start (numerical study: simulation time)"),
    Column("vehicle_time_s", "s", "",
           "the time the law's tick is for, t0 + k / rate_hz, on the clock it ticks on: the vehicle's time since "
           "boot, or the motion-capture system's (position_source); in the truth CSV the simulator's vehicle "
           "time since boot"),
    *_vec("pos", "m", PAPER, "the follower's position x_i (in flight records: at the tick's time, the newest "
                             "sample moved by its measured velocity)"),
    *_vec("vel", "m/s", PAPER, "the follower's velocity as measured"),
    *_vec("leader_pos", "m", PAPER, "the virtual leader's position x0"),
    *_vec("leader_vel", "m/s", PAPER, "the virtual leader's velocity u0"),
    *_vec("slot_pos", "m", PAPER, "the follower's slot at the leader's start, x0(0) - delta_i")[:2],
    *_vec("xt", "m", PAPER, "the relative state xt_i = x_i - x0 + delta_i (36); |xt_i| is the consensus error"),
    *_vec("S", "m", PAPER, "the integral sliding surface S_i (8); NaN for alg27"),
    Column("rho_m_s", "m/s", "",
           "the switching gain rho_i = K0 + K1 |xt| + K2 |xt|^2 + tau (10); K1 for alg37, 0 for alg27"),
    Column("K0_m_s", "m/s", "", "the adaptive gain K_0 of (11); NaN for the baselines"),
    Column("K1_1_s", "1/s", "", "the adaptive gain K_1 of (11); NaN for the baselines"),
    Column("K2_1_m_s", "1/(m s)", "", "the adaptive gain K_2 of (11); NaN for the baselines"),
    *_vec("dh", "m/s", PAPER, "the disturbance observer's estimate dh_i (4)-(5); NaN for the baselines"),
    Column("G", NO_UNIT, "",
           "the observer's adaptive gain G (5), a pure number as the paper uses it (c1..c4 carry no units); "
           "NaN for the baselines"),
    *_vec("q", "m/s", PAPER, "the consensus term q_i (7) (q^eta enters the control (13) as a velocity)"),
    *_vec("ideal", "m/s", PAPER, "the ideal relative control ut_i (13), before the trigger"),
    *_vec("applied", "m/s", PAPER, "the relative control held since the last event"),
    *_vec("cmd", "m/s", PAPER,
          "the velocity command u_i = ut_i + u0 sent at an event and held between events, after saturation"),
    *_vec("cmd", "m/s", NED, "the velocity command as sent to PX4 (MAVSDK's VelocityNedYaw)"),
    *_vec("d", "m/s", PAPER, "the disturbance d(t) applied in the numerical study, the same for every follower"),
    Column("event", NO_UNIT, "", "true when the trigger fired at this sample (a new command was sent)"),
    Column("broadcast", NO_UNIT, "",
           "true when the follower sent its state to the followers that hear it at this sample ([communication])"),
    Column("e_norm_m_s", "m/s", "",
           "the trigger's measurement error |held - ideal| before the event decision (14)-(16); NaN in ULog "
           "records"),
    Column("threshold_m_s", "m/s", "", "the trigger's threshold the event decision compared |e| with: tau "
           "(proposed), rho_b (alg37), (eps / n^((1-beta)/2))^(1/beta) |q|^(alpha/beta) (alg27)"),
    Column("saturated", NO_UNIT, "", "true when the law asked for more than [safety] max_speed_m_s"),
    Column("stale_neighbours", NO_UNIT, "", "how many neighbours' positions were older than two telemetry periods plus 0.2 s of wall time"),
    Column("ground_latency_wall_s", "s", "", "wall time from the position's arrival to the setpoint handed to MAVSDK"),
    *_vec("pos", "m", NED, "the vehicle's true position in the simulator's world NED frame"),
    *_vec("vel", "m/s", NED, "the vehicle's true velocity"),
    *_vec("wind", "m/s", NED, "the wind at the vehicle"),
    *_vec("wind_force", "N", NED, "the drag force the wind put on the vehicle"),
    *_vec("point", "m", PAPER, "a point of the wind map's grid"),      # wind-ALG.csv (runlog.windmap)
    *_vec("wind", "m/s", PAPER, "the wind (air-mass velocity) at the point, at vehicle time 0"),
    Column("wind_speed_m_s", "m/s", "", "the wind's speed |wind| at the point"),
    # statistics (summary.csv, table1.csv, zeno.csv)
    Column("events", NO_UNIT, "", "how many events the follower's trigger fired"),
    Column("setpoint_messages", NO_UNIT, "",
           "velocity setpoint messages that reached the vehicle (counted by the simulator; else MAVSDK's estimate)"),
    Column("max_inter_event_s", "s", "", "the longest time between two consecutive events"),
    Column("min_inter_event_s", "s", "", "the shortest time between two consecutive events"),
    Column("min_inter_event_after_transient_s", "s", "",
           "the shortest inter-event time among gaps that end after the start-up transient (2 s)"),
    Column("mean_consensus_error_m", "m", "", "the mean over the samples of |xt_i|: Table 1's mean consensus error"),
    Column("max_consensus_error_m", "m", "", "the largest |xt_i|"),
    Column("fan_zone_mean_error_m", "m", "",
           "the mean |xt_i| while the follower was inside the mission's fan_zone (paper-frame x-y box)"),
    Column("inter_event_bound_s", "s", "",
           "Theorem 2's lower bound on the inter-event time (the smallest over the events); proposed law only"),
    Column("min_gap_samples_after_transient", NO_UNIT, "",
           "min_inter_event_after_transient_s in integration steps (-1 when there is no such gap)"),
    Column("events_before_transient", NO_UNIT, "", "events during the start-up transient (2 s)"),
    Column("gaps_below_their_bound", NO_UNIT, "", "inter-event times shorter than Theorem 2's bound at their event"),
    # the followers' messages to their neighbours (table1.csv, broadcast.csv; [communication], laws.broadcast)
    Column("broadcasts", NO_UNIT, "",
           "messages with the follower's state sent to the followers that hear it (continuous: one a sample; "
           "event: when its broadcast trigger fired); 0 for a follower no one hears"),
    Column("communication", NO_UNIT, "", "[communication] mode: continuous or event", parameter=True),
    Column("heard", NO_UNIT, "", "true when some follower hears this one (its broadcasts are counted)"),
    Column("min_inter_broadcast_s", "s", "", "the shortest time between two consecutive broadcasts"),
    Column("max_inter_broadcast_s", "s", "", "the longest time between two consecutive broadcasts"),
    Column("zeno_bound_s", "s", "",
           "the broadcast trigger's lower bound on the inter-broadcast time, c0 / max |dxt_i/dt| (event mode with "
           "c0 > 0; NaN otherwise)"),
    Column("broadcast_rate_1_s", "1/s", "", "broadcasts per second of the run"),
    # the pre-arm gate (preflight-ALG.csv)
    Column("distance_to_slot_m", "m", "", "horizontal distance from the vehicle to its slot at the leader's start"),
    Column("battery_percent", "%", "", "the battery's remaining charge as the vehicle reports it"),
    Column("armed", NO_UNIT, "", "true when the vehicle reported itself armed"),
    Column("link", NO_UNIT, "", "the link's budget: what the vehicles on it need against what it carries"),
    Column("verdict", NO_UNIT, "", "ok, or the problems that refuse the flight, '; '-separated"),
    Column("COM_OF_LOSS_T", "s", "", "PX4: offboard loss timeout", parameter=True),
    Column("COM_OBL_RC_ACT", NO_UNIT, "", "PX4: the action on offboard loss (an enum)", parameter=True),
    Column("MPC_XY_VEL_MAX", "m/s", "", "PX4: horizontal velocity limit", parameter=True),
    Column("COM_DISARM_LAND", "s", "", "PX4: time to disarm after landing", parameter=True),
    Column("MIS_TAKEOFF_ALT", "m", "", "PX4: take-off altitude", parameter=True),
    # the observer's tracking (observer.csv)
    Column("observer", NO_UNIT, "", "the proposed law's observer variant: paper (as printed), off or floor",
           parameter=True),
    Column("mean_abs_d_m_s", "m/s", "", "the mean |d| after the transient (2 s)"),
    Column("mean_abs_d_minus_dh_m_s", "m/s", "", "the mean |d - dh_i| after the transient: the observer's error"),
    Column("rms_abs_d_minus_dh_m_s", "m/s", "", "the RMS of |d - dh_i| after the transient"),
    Column("max_abs_d_minus_dh_m_s", "m/s", "", "the largest |d - dh_i| after the transient"),
    *[Column(f"corr_d_dh_{a}", NO_UNIT, "", f"the correlation of dh_i with d on the paper frame's {a} axis after "
             "the transient (NaN when either is constant)") for a in "xyz"],
    # sweep rows and sensitivity tables: the scenario's parameters (their scenario-file names) and outcomes
    Column("chunk", NO_UNIT, "", "the sweep chunk that produced the row (its part file's key)"),
    Column("scenario", NO_UNIT, "", "the scenario's index in the study"),
    Column("seed", NO_UNIT, "", "the scenario's random seed", parameter=True),
    Column("n_followers", NO_UNIT, "", "how many followers the scenario has", parameter=True),
    Column("edges", NO_UNIT, "", "edges of the follower graph", parameter=True),
    Column("leader_links", NO_UNIT, "", "followers that hear the leader", parameter=True),
    Column("extra_edges", NO_UNIT, "", "edges added to the spanning tree", parameter=True),
    Column("initial_distance_m", "m", "", "the followers' initial distance from their slots"),
    Column("tau", "m/s", "", "the proposed law's trigger threshold tau (14)", parameter=True),
    Column("beta", "1/m", "", "the proposed law's tanh slope beta: tanh(beta S)", parameter=True),
    Column("switching", NO_UNIT, "", "the proposed law's switching function: tanh or sign", parameter=True),
    Column("amplitude", "m/s", "", "the disturbance's amplitude scale", parameter=True),
    Column("w1_rad_s", "rad/s", "", "the disturbance's first angular frequency"),
    Column("w2_rad_s", "rad/s", "", "the disturbance's second angular frequency"),
    Column("max_abs_d", "m/s", "", "the scenario's max |d| over the run (what Alg 37's D must cover)", parameter=True),
    Column("alg37_D", "m/s", "", "Alg 37's stated disturbance bound D", parameter=True),
    Column("alg37_D_factor", NO_UNIT, "", "Alg 37's D as a multiple of max_abs_d", parameter=True),
    Column("alg37_k1_factor", NO_UNIT, "", "Alg 37's K1 as a multiple of D", parameter=True),
    Column("alg37_rho_b_fraction", NO_UNIT, "", "Alg 37's trigger threshold rho_b as a fraction of K1 - D",
           parameter=True),
    Column("alg37_K1", "m/s", "", "Alg 37's switching gain K1", parameter=True),
    Column("alg37_rho_b", "m/s", "", "Alg 37's trigger threshold rho_b", parameter=True),
    Column("alg27_eps", "m/s", "", "Alg 27's trigger threshold eps", parameter=True),
    Column("cell", NO_UNIT, "", "the SITL study's grid cell", parameter=True),
    Column("repeat", NO_UNIT, "", "the repeat of the cell", parameter=True),
    Column("wind", NO_UNIT, "", "the wind table flown", parameter=True),
    Column("spawn_distance_m", "m", "", "the followers' spawn distance from their slots"),
    Column("rate_hz", "Hz", "", "the law's rate"),
    Column("loss", NO_UNIT, "", "the link's packet-loss probability (0..1)", parameter=True),
    Column("latency_ms", "ms", "", "the link's one-way latency"),
    Column("speed", NO_UNIT, "", "the simulator's speed factor (vehicle s per wall s)", parameter=True),
    Column("aircraft", NO_UNIT, "", "the simulator's aircraft model", parameter=True),
    Column("completed", NO_UNIT, "", "true when the flight went through every phase"),
    Column("reason", NO_UNIT, "", "why a flight did not complete (empty when it did)"),
    Column("attempts", NO_UNIT, "", "how many times the flight was tried"),
    Column("flight_wall_s", "s", "", "the flight's wall time"),
    Column("flight_dir", NO_UNIT, "", "the flight's run folder, relative to the sweep's"),
    # the sensitivity study's tables (etasmc-sitl sensitivity)
    Column("total_events", NO_UNIT, "", "events summed over the followers"),
    Column("mean_consensus_error_after_5s_m", "m", "",
           "the mean of |xt_i| over the samples from t = 5 s on (for a scenario: the mean over its followers)"),
    Column("worst_follower_error_m", "m", "", "the largest follower's mean consensus error in the scenario"),
    Column("alg37_beta", "1/m", "", "Alg 37's tanh slope beta", parameter=True),
    Column("law", NO_UNIT, "",
           "the law a run belongs to in the comparison: proposed (observer as the scenario sets it), "
           "proposed_floor (the tracking observer, a named variant), alg37, alg27"),
    Column("source", NO_UNIT, "", "the part of the study the run comes from: a, a', b or c"),
    Column("D_is_stated_bound", NO_UNIT, "", "true for the bound stated from the form of (37)"),
    Column("D_bounds_d", NO_UNIT, "", "true when D >= the true max |d| (an honest Alg 37 design)"),
    Column("K1_above_max_abs_d", NO_UNIT, "", "true when Alg 37's K1 exceeds the true max |d|"),
    Column("pareto_optimal", NO_UNIT, "",
           "no run of the paper's three laws has both fewer-or-equal events and a lower-or-equal error"),
    Column("front_of_law", NO_UNIT, "", "on the events-error front of its own law's runs"),
    Column("measure", NO_UNIT, "", "the error measure of the row: a column name of the runs"),
    Column("event_budget", NO_UNIT, "", "the most events (all followers) a run may fire to count in the row"),
    *[c for law in ("proposed", "alg37", "alg27", "proposed_floor") for c in (
        Column(f"{law}_best_error_m", "m", "", f"the smallest error (the row's measure) of {law} within the budget"),
        Column(f"{law}_events", NO_UNIT, "", f"the events of that run of {law} (-1: no run within the budget)"),
        Column(f"{law}_design", NO_UNIT, "", f"that run's knobs ({law})"))],
    Column("proposed_over_alg37", NO_UNIT, "", "proposed_best_error_m / alg37_best_error_m"),
    Column("event_rate_1_s", "1/s", "", "events per second of the run"),
    Column("fraction_of_samples_with_event", NO_UNIT, "", "events / samples"),
    Column("events_in_run", NO_UNIT, "", "follower 1's events over the whole run"),
    Column("run", NO_UNIT, "", "the flight run folder's name (`compare` of several runs)"),
    Column("design", NO_UNIT, "", "Alg 37's design point: 'stated D' (Table 1) or 'D = max |d|' (the true max)"),
    # a flight's observer against the wind-induced disturbance (observer_tracking-ALG.csv, runlog.observer)
    *_vec("d_wind", "m/s", PAPER,
          "the wind-induced disturbance: the ground velocity the wind put on the vehicle through its velocity loop "
          "(the wind at it superposed through the identified wind-step response; runlog.observer)"),
    *_vec("rms_d_minus_dh", "m/s", PAPER, "the RMS of d_wind - dh over the law's ticks"),
    *_vec("rms_d", "m/s", PAPER, "the RMS of d_wind over the law's ticks (the residual's scale)"),
]
COLUMNS: dict[str, Column] = {c.name: c for c in _ALL}
assert len(COLUMNS) == len(_ALL), "a column is defined twice"

_RECORDS_COMMON = ("algorithm", "follower", "sysid", "t_s", "vehicle_time_s", "position_source",
                   "pos_x_m", "pos_y_m", "pos_z_m", "vel_x_m_s", "vel_y_m_s", "vel_z_m_s",
                   "leader_pos_x_m", "leader_pos_y_m", "leader_pos_z_m",
                   "leader_vel_x_m_s", "leader_vel_y_m_s", "leader_vel_z_m_s", "xt_x_m", "xt_y_m", "xt_z_m")
_LAW = ("S_x_m", "S_y_m", "S_z_m", "K0_m_s", "K1_1_s", "K2_1_m_s", "dh_x_m_s", "dh_y_m_s", "dh_z_m_s",
        "q_x_m_s", "q_y_m_s", "q_z_m_s", "ideal_x_m_s", "ideal_y_m_s", "ideal_z_m_s",
        "applied_x_m_s", "applied_y_m_s", "applied_z_m_s")
_CMD = ("cmd_x_m_s", "cmd_y_m_s", "cmd_z_m_s")
_STATS = ("events", "max_inter_event_s", "min_inter_event_s", "mean_consensus_error_m")

RECORDS, ULOG_RECORDS, EVENTS, SUMMARY = "records.parquet", "records.parquet (ulog)", "events.csv", "summary.csv"
TIMESERIES, TABLE1, ZENO, TRUTH = "timeseries.parquet", "table1.csv", "zeno.csv", "truth-ALG.csv"
PREFLIGHT, OBSERVER, ALG37_DESIGNS = "preflight-ALG.csv", "observer.csv", "alg37_designs.csv"
BROADCAST, WIND_MAP = "broadcast.csv", "wind-ALG.csv"
OBSERVER_TRACKING = "observer_tracking.csv"
SWEEP_ROWS, SWEEP_SITL_ROWS = "rows/part-CHUNK.parquet (numerical)", "rows/part-CHUNK.parquet (sitl)"
SWEEP_PARAMS = ("scenario", "seed", "n_followers", "edges", "leader_links", "extra_edges", "initial_distance_m",
                 "tau", "beta", "amplitude", "w1_rad_s", "w2_rad_s", "max_abs_d", "alg37_D", "alg37_D_factor",
                 "alg37_k1_factor", "alg37_rho_b_fraction", "alg37_K1", "alg37_rho_b", "alg27_eps")
SWEEP_STATS = ("events", "min_inter_event_s", "max_inter_event_s", "min_inter_event_after_transient_s",
                "mean_consensus_error_m", "max_consensus_error_m")
SITL_PARAMS = ("scenario", "seed", "cell", "repeat", "n_followers", "wind", "spawn_distance_m", "alg37_D",
                "rate_hz", "tau", "loss", "latency_ms", "speed", "aircraft")
SITL_OUTCOME = ("completed", "reason", "attempts", "flight_wall_s", "flight_dir")
SITL_STATS = ("events", "setpoint_messages", "max_inter_event_s", "min_inter_event_s",
               "mean_consensus_error_m", "max_consensus_error_m", "fan_zone_mean_error_m")

FILES: dict[str, RunFile] = {f.name: f for f in (
    RunFile(RECORDS, "`etasmc-sitl fly` (runlog.flight.FlightRecorder)",
            "one row per law tick of each follower (a parquet dataset: one part file per flush)",
            _RECORDS_COMMON + _LAW + _CMD + ("rho_m_s", "event", "e_norm_m_s", "threshold_m_s", "saturated",
                                             "stale_neighbours", "ground_latency_wall_s", "broadcast")),
    RunFile(ULOG_RECORDS, "`etasmc-sitl ulog` (runlog.ulog): records.parquet of a run folder made from PX4 ULogs",
            "one row per vehicle_local_position sample while in OFFBOARD; the law's internals are absent",
            _RECORDS_COMMON + _CMD + ("event", "e_norm_m_s")),
    RunFile(EVENTS, "`etasmc-sitl fly`; `etasmc-sitl ulog` (runlog.ulog)", "one line per event: a setpoint sent "
            "(fly, flushed at once), a setpoint change the vehicle received (ulog)",
            ("algorithm", "follower", "sysid", "t_s", "vehicle_time_s", *_CMD, "cmd_north_m_s", "cmd_east_m_s", "cmd_down_m_s")),
    RunFile(SUMMARY, "`etasmc-sitl fly` and `etasmc-sitl ulog` (runlog.flight.flight_summary)",
            "Table 1's statistics of a flight, per algorithm and follower",
            ("algorithm", "follower", "sysid", "position_source", "events", "setpoint_messages", "max_inter_event_s",
             "min_inter_event_s", "mean_consensus_error_m", "max_consensus_error_m", "fan_zone_mean_error_m",
             "broadcasts")),
    RunFile(TRUTH, "`etasmc-sitl sim --truth` (sim.server); `fly` adds `follower` once the simulator has stopped",
            "the simulator's ground truth, one line per vehicle every 1/truth_rate_hz of vehicle time, in the "
            "simulator's world NED frame (its origin is the simulator's reference, not the mission's paper origin)",
            ("vehicle_time_s", "instance", "sysid", "follower", "pos_north_m", "pos_east_m", "pos_down_m",
             "vel_north_m_s", "vel_east_m_s", "vel_down_m_s", "wind_north_m_s", "wind_east_m_s", "wind_down_m_s",
             "wind_force_north_n", "wind_force_east_n", "wind_force_down_n", "mode")),
    RunFile(WIND_MAP, "`etasmc-sitl sim --wind-map` (runlog.windmap), asked for by `fly` with a wind table",
            "the simulator's wind on a grid at the flight's height, paper frame (origin: the simulator's reference), "
            "written once when the simulator opens: x fastest, then y, then z",
            ("point_x_m", "point_y_m", "point_z_m", "wind_x_m_s", "wind_y_m_s", "wind_z_m_s", "wind_speed_m_s")),
    RunFile(TIMESERIES, "`etasmc-sitl table1` (runlog.records.write_timeseries)",
            "every sample of the numerical study, one row per (algorithm, sample, follower); signals float32",
            ("algorithm", "follower", "t_s", "pos_x_m", "pos_y_m", "pos_z_m", "xt_x_m", "xt_y_m", "xt_z_m",
             "S_x_m", "S_y_m", "S_z_m", "rho_m_s", "K0_m_s", "K1_1_s", "K2_1_m_s", "dh_x_m_s", "dh_y_m_s", "dh_z_m_s",
             "G", "q_x_m_s", "q_y_m_s", "q_z_m_s", "ideal_x_m_s", "ideal_y_m_s", "ideal_z_m_s",
             "applied_x_m_s", "applied_y_m_s", "applied_z_m_s", "event", "e_norm_m_s", "threshold_m_s", "broadcast",
             "leader_pos_x_m", "leader_pos_y_m", "leader_pos_z_m", "d_x_m_s", "d_y_m_s", "d_z_m_s")),
    RunFile(TABLE1, "`etasmc-sitl table1` (runlog.study.write_tables)", "Table 1, one row per (algorithm, follower)",
            ("algorithm", "follower", *_STATS, "inter_event_bound_s", "broadcasts")),
    RunFile(ZENO, "`etasmc-sitl table1` (runlog.study.write_tables)",
            "Theorem 2's bound per follower of the proposed law against the measured inter-event times",
            ("follower", "inter_event_bound_s", "min_inter_event_s", "min_inter_event_after_transient_s",
             "min_gap_samples_after_transient", "events_before_transient", "gaps_below_their_bound")),
    RunFile(OBSERVER, "`etasmc-sitl table1` (runlog.study.write_tables)",
            "how well the proposed law's disturbance observer (4)-(5) tracks d, per follower, after the transient",
            ("follower", "observer", "mean_abs_d_m_s", "mean_abs_d_minus_dh_m_s", "rms_abs_d_minus_dh_m_s",
             "max_abs_d_minus_dh_m_s", "corr_d_dh_x", "corr_d_dh_y", "corr_d_dh_z")),
    RunFile(ALG37_DESIGNS, "`etasmc-sitl table1` (runlog.study.write_tables)",
            "Alg 37 at two design points by its rule: the stated D (Table 1's run) and D = the true max |d|",
            ("design", "follower", "alg37_D", "alg37_K1", "alg37_rho_b", "events", "mean_consensus_error_m",
             "mean_consensus_error_after_5s_m")),
    RunFile(BROADCAST, "`etasmc-sitl table1` (runlog.study.write_tables)",
            "the followers' messages to their neighbours ([communication], laws.broadcast), per (algorithm, "
            "follower), with the broadcast trigger's Zeno bound",
            ("algorithm", "follower", "communication", "heard", "broadcasts", "min_inter_broadcast_s",
             "max_inter_broadcast_s", "zeno_bound_s", "broadcast_rate_1_s")),
    RunFile(OBSERVER_TRACKING, "`etasmc-sitl fly` in SITL (runlog.observer), `etasmc-sitl compare`",
            "per (algorithm, follower) with an observer: the recorded dh against the wind-induced disturbance the "
            "simulator applied: the ground velocity the wind put on the vehicle through its velocity loop, from "
            "the loop's identified wind-step response (runlog.observer)",
            ("run", "algorithm", "follower", "sysid", "mean_abs_d_m_s", "mean_abs_d_minus_dh_m_s",
             "corr_d_dh_x", "corr_d_dh_y", "corr_d_dh_z", "rms_d_minus_dh_x_m_s", "rms_d_minus_dh_y_m_s",
             "rms_d_minus_dh_z_m_s", "rms_d_x_m_s", "rms_d_y_m_s", "rms_d_z_m_s")),
    RunFile(PREFLIGHT, "`etasmc-sitl fly` (fleet.preflight.write_csv), ALG the algorithm",
            "the pre-arm gate's table: one row per vehicle, what it reported and the verdict",
            ("follower", "sysid", "pos_x_m", "pos_y_m", "pos_z_m", "slot_pos_x_m", "slot_pos_y_m",
             "distance_to_slot_m", "battery_percent", "mode", "armed", "COM_OF_LOSS_T", "COM_OBL_RC_ACT",
             "MPC_XY_VEL_MAX", "COM_DISARM_LAND", "MIS_TAKEOFF_ALT", "link", "verdict")),
    RunFile(SWEEP_ROWS, "`etasmc-sitl sweep` of a numerical study (runlog.sweep.write_part)",
            "one row per (scenario, algorithm, follower): the scenario's parameters, then Table 1's statistics",
            ("chunk", "algorithm", "follower") + SWEEP_PARAMS + SWEEP_STATS),
    RunFile(SWEEP_SITL_ROWS, "`etasmc-sitl sweep` of a SITL study (runlog.sweep.write_part)",
            "one row per (scenario, algorithm, follower): the scenario's parameters, the flight's outcome, then "
            "the flight summary's statistics",
            ("chunk", "algorithm", "follower") + SITL_PARAMS + SITL_OUTCOME + SITL_STATS),
)}

_SENS_STATS = ("total_events", "mean_consensus_error_m", "mean_consensus_error_after_5s_m", "worst_follower_error_m",
               "min_inter_event_s", "min_inter_event_after_transient_s")
_ALG37_KNOBS = ("alg37_beta", "alg37_k1_factor", "alg37_rho_b_fraction", "alg37_K1", "alg37_rho_b")
SENSITIVITY_FILES = {f.name: f for f in (
    RunFile("sensitivity_beta_tau.csv", "`etasmc-sitl sensitivity` (runlog.sensitivity)",
            "(a) the proposed law over beta x tau, per observer variant: one row per scenario",
            ("observer", "beta", "tau") + _SENS_STATS),
    RunFile("sensitivity_alg37_knobs.csv", "`etasmc-sitl sensitivity` (runlog.sensitivity)",
            "(a') Alg 37 at its stated D over beta x k1_factor x rho_b_fraction: one row per scenario",
            _ALG37_KNOBS + _SENS_STATS),
    RunFile("sensitivity_alg37_D.csv", "`etasmc-sitl sensitivity` (runlog.sensitivity)",
            "(b) Alg 37 against its assumed bound D, with its design factors: one row per scenario",
            ("alg37_D", "alg37_D_factor", "D_is_stated_bound") + _ALG37_KNOBS
            + ("D_bounds_d", "K1_above_max_abs_d") + _SENS_STATS),
    RunFile("pareto.csv", "`etasmc-sitl sensitivity` (runlog.sensitivity)",
            "(c) every honest run of the study on the events-error plane, with the fronts flagged",
            ("law", "algorithm", "source", "observer", "beta", "tau") + _SENS_STATS + _ALG37_KNOBS
            + ("alg37_D", "alg27_eps", "pareto_optimal", "front_of_law")),
    RunFile("event_budget.csv", "`etasmc-sitl sensitivity` (runlog.sensitivity)",
            "(c) each law's best error within an event budget, per error measure",
            ("measure", "event_budget") + tuple(f"{law}_{k}" for law in ("proposed", "alg37", "alg27", "proposed_floor")
                                                for k in ("best_error_m", "events", "design"))
            + ("proposed_over_alg37",)),
    RunFile("sign_chattering.csv", "`etasmc-sitl sensitivity` (runlog.sensitivity)",
            "(d) events per follower with tanh(beta S) and with sign(S)",
            ("algorithm", "switching", "beta", "follower", "events", "min_inter_event_s", "max_inter_event_s",
             "min_inter_event_after_transient_s", "max_consensus_error_m", "mean_consensus_error_m",
             "mean_consensus_error_after_5s_m", "event_rate_1_s", "fraction_of_samples_with_event")),
    RunFile("sign_window.csv", "`etasmc-sitl sensitivity` (runlog.sensitivity)",
            "(d) follower 1 of the proposed law in a short window, with tanh(beta S) and with sign(S)",
            ("switching", "t_s", "S_x_m", "ideal_x_m_s", "applied_x_m_s", "event", "events_in_run")),
)}
FILES.update(SENSITIVITY_FILES)

# old name -> new name, for run folders written before the naming rule (one table for every file: no old
# name meant two things). ULog records of that time had e_norm = |xt| (read as e_norm_m_s: it is plotted as a
# trigger error; recompute |xt| from xt_*_m where it matters).
RENAMED: dict[str, str] = {
    **{a: f"pos_{a}_m" for a in "xyz"}, **{f"v{a}": f"vel_{a}_m_s" for a in "xyz"},
    **{f"leader_{a}": f"leader_pos_{a}_m" for a in "xyz"}, **{f"leader_v{a}": f"leader_vel_{a}_m_s" for a in "xyz"},
    **{f"xt_{a}": f"xt_{a}_m" for a in "xyz"}, **{f"S_{a}": f"S_{a}_m" for a in "xyz"},
    **{f"{s}_{a}": f"{s}_{a}_m_s" for s in ("dh", "q", "ideal", "applied", "cmd", "d") for a in "xyz"},
    "K0": "K0_m_s", "K1": "K1_1_s", "K2": "K2_1_m_s", "rho": "rho_m_s", "e_norm": "e_norm_m_s",
    "threshold": "threshold_m_s",
    **{f"cmd_v{a}": f"cmd_{a}_m_s" for a in "xyz"},
    "north_m": "pos_north_m", "east_m": "pos_east_m", "down_m": "pos_down_m",
    "vn_m_s": "vel_north_m_s", "ve_m_s": "vel_east_m_s", "vd_m_s": "vel_down_m_s",
    "wind_n_m_s": "wind_north_m_s", "wind_e_m_s": "wind_east_m_s", "wind_d_m_s": "wind_down_m_s",
    "force_n_n": "wind_force_north_n", "force_e_n": "wind_force_east_n", "force_d_n": "wind_force_down_n",
}


def columns(file: str) -> tuple[str, ...]:
    """The columns of a run-folder file, in the order written."""
    return _file(file).columns


def _file(file: str) -> RunFile:
    try:
        return FILES[file]
    except KeyError:
        raise RecordError(f"{file!r} is not a run-folder file of the data dictionary; known: "
                          f"{', '.join(FILES)}") from None


def check(file: str, names: Iterable[str]) -> None:
    """RecordError unless every name is a column of `file` in the dictionary."""
    known = set(_file(file).columns)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise RecordError(f"{file}: column(s) {', '.join(map(repr, unknown))} are not in the data dictionary "
                          f"(etasmc_sitl/runlog/dictionary.py); the file's columns are: {', '.join(sorted(known))}")


def renames(names: Iterable[str]) -> dict[str, str]:
    """old -> new for the old names among `names` whose new name is not there already (for DataFrame.rename)."""
    names = list(names)
    present = set(names)
    return {n: RENAMED[n] for n in names if n in RENAMED and RENAMED[n] not in present}


def field_metadata(name: str) -> dict[bytes, bytes]:
    c = COLUMNS[name]
    return {b"unit": c.unit.encode(), b"frame": c.frame.encode(), b"description": c.description.encode()}


def with_metadata(file: str, table: Any) -> Any:
    """A pyarrow Table checked against the dictionary (RecordError on an unknown column), with each field's
    unit, frame and description as field metadata and the file's name in the schema metadata."""
    import pyarrow as pa

    check(file, table.column_names)
    fields = [f.with_metadata(field_metadata(f.name)) for f in table.schema]
    meta = dict(table.schema.metadata or {})
    meta[b"etasmc_sitl.file"] = file.encode()
    meta[b"etasmc_sitl.dictionary"] = b"docs/records.md"
    return table.cast(pa.schema(fields, metadata=meta))


# -- docs/records.md ---------------------------------------------------------------------------------------

DOC = Path("docs") / "records.md"


def markdown() -> str:
    """docs/records.md, generated from the dictionary."""
    lines = ["# Run records: the data dictionary", "",
             "Generated from `etasmc_sitl/runlog/dictionary.py` by `python -m etasmc_sitl.runlog.dictionary`; do "
             "not edit by hand (`tests/runlog/test_dictionary.py` fails when the two disagree). Parquet files carry "
             "the same unit, frame and description as field metadata "
             "(`pyarrow.parquet.read_schema(path).field(name).metadata`).", "",
             "## The naming rule", "", NAMING_RULE, "", "## Renamed columns", "",
             "Run folders written before this rule are read with their old names mapped to the new ones "
             "(`runlog` readers, `dictionary.RENAMED`):", "", "| old | new |", "|---|---|"]
    lines += [f"| `{o}` | `{n}` |" for o, n in RENAMED.items()]
    for f in FILES.values():
        lines += ["", f"## {f.name}", "", f"{f.description[0].upper()}{f.description[1:]}. Written by {f.written_by}.",
                  "", "| column | unit | frame | description |", "|---|---|---|---|"]
        for name in f.columns:
            c = COLUMNS[name]
            what = f"{c.description} (a parameter, named as where it is set)" if c.parameter else c.description
            lines.append(f"| `{c.name}` | {c.unit} | {c.frame or '-'} | {what} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m etasmc_sitl.runlog.dictionary",
                                description="write docs/records.md from the data dictionary")
    p.add_argument("--out", type=Path, default=DOC, help="where to write it (default: %(default)s)")
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 if the file differs")
    args = p.parse_args(argv)
    text = markdown()
    if args.check:
        same = args.out.is_file() and args.out.read_text() == text
        if not same:
            sys.stderr.write(f"{args.out} is not what the dictionary generates; run "
                             "python -m etasmc_sitl.runlog.dictionary\n")
        return 0 if same else 1
    args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
