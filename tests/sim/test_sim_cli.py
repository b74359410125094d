"""`etasmc-sitl sim` options, spawn files, link impairment, ready line and clean stop."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys

import pytest
from sim_harness import REPO, _read_line, free_port_block, running_sim

from etasmc_sitl.cli import main
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.sim.config import SimOptions, load_spawn
from etasmc_sitl.impairment import DelayLine, Impairment


@pytest.mark.parametrize("argv, message", [
    (["--vehicles", "0"], "--vehicles = 0: expected an integer in [1, 200]"),
    (["--aircraft", "cessna"], "--aircraft = 'cessna': accepted values are 'qav250', 'F450', 'kinematic'"),
    (["--loss", "1.5"], "--loss = 1.5: expected a number in [0.0, 1.0)"),
    (["--speed", "-2"], "--speed = -2.0: expected a number > 0 (or 'max')"),
    (["--latency-ms", "-1"], "--latency-ms = -1.0: expected a number in [0.0, 10000.0]"),
    (["--base-port", "80"], "--base-port = 80: expected an integer in [1024, 65535]"),
    (["--vehicles", "50"], "overlap the API ports"),
    (["--gcs-port", "14541", "--vehicles", "3"], "collides with a vehicle port"),
    (["--spawn", "/nonexistent/spawn.toml"], "no such file"),
    (["--aircraft", "kinematic", "--wind", "aircraft/wind/none.toml"], "needs a physical aircraft"),
    (["--tlog-dir", str(REPO / "pyproject.toml")], "pyproject.toml: exists and is not a directory; accepted a directory"),
    (["--log-dir", str(REPO / "pyproject.toml")], "--log-dir " + str(REPO / "pyproject.toml") + ": exists and is not"),
    (["--wind-map-area", "0,1,0,1"], "--wind-map-area and --wind-map-heights-m need --wind-map FILE"),
    (["--wind-map", "w.csv", "--wind-map-area", "1,0,0,1"], "--wind-map-area = '1,0,0,1': expected XMIN,XMAX"),
    (["--wind-map", "w.csv", "--wind-map-heights-m", "low"], "--wind-map-heights-m = 'low': expected one or more"),
    (["--wind-map", "/nonexistent/w.csv", "--duration", "0.01"], "wind map /nonexistent/w.csv: cannot be written"),
])
def test_bad_input_is_a_clear_error_with_exit_code_2(argv, message, capsys):
    assert main(["sim", *argv]) == 2
    assert message in capsys.readouterr().err


def test_spawn_points_must_be_finite_and_whole_numbers_whole():
    from etasmc_sitl.sim.config import SpawnPoint

    with pytest.raises(ConfigError, match=r"y_m = nan: expected a finite number"):
        SpawnPoint(x_m=0.0, y_m=math.nan)
    with pytest.raises(ConfigError, match=r"--vehicles = 2.5: expected an integer in \[1, 200\]"):
        SimOptions(vehicles=2.5)
    with pytest.raises(ConfigError, match=r"--speed = nan: expected a number > 0"):
        SimOptions(vehicles=1, speed=math.nan)
    assert SimOptions(vehicles=1, speed=math.inf).speed == math.inf


def test_spawn_file_validated(tmp_path):
    p = tmp_path / "spawn.toml"
    p.write_text("[[vehicle]]\nx_m = 1.0\ny_m = 2.0\nhieght = 3\n")
    with pytest.raises(ConfigError, match=r"unknown key 'hieght'"):
        load_spawn(p)
    p.write_text("[[vehicle]]\nx_m = 1.0\ny_m = 2.0\n")
    with pytest.raises(ConfigError, match="lists 1 vehicle"):
        SimOptions(vehicles=2, spawn=p).spawn_file()
    p.write_text("[reference]\nlat_deg = 95.0\nlon_deg = 0.0\nalt_amsl_m = 0.0\n[[vehicle]]\nx_m = 0\ny_m = 0\n")
    with pytest.raises(ConfigError, match=r"\[reference\]: lat_deg = 95.0: expected a number in \[-85.0, 85.0\]"):
        load_spawn(p)


def test_spawn_file_paper_frame_to_ned(tmp_path):
    p = tmp_path / "spawn.toml"
    p.write_text("[[vehicle]]\nx_m = 3.0\ny_m = 4.0\nheading_deg = 90\n")
    sp = load_spawn(p).vehicle[0]
    assert sp.ned_m == (4.0, 3.0, 0.0)            # paper x east, y north
    assert sp.yaw_rad == pytest.approx(math.pi / 2)


def test_home_option_overrides_reference():
    from etasmc_sitl.shim.geo import GeoReference

    sf = SimOptions(vehicles=1, home=GeoReference(10.0, 20.0, 30.0)).spawn_file()
    assert sf.reference == GeoReference(10.0, 20.0, 30.0)
    with pytest.raises(SystemExit) as exc:          # argparse's own exit code for a bad value is 2 too
        main(["sim", "--home", "95,0,0"])
    assert exc.value.code == 2


def test_impairment_seeded_lossy_and_order_preserving():
    a, b = Impairment(0.2, 0.05, 0.02, seed=5), Impairment(0.2, 0.05, 0.02, seed=5)
    ta = [a.release_time(i * 0.001) for i in range(5000)]
    tb = [b.release_time(i * 0.001) for i in range(5000)]
    assert ta == tb
    kept = [t for t in ta if t is not None]
    assert abs(len(kept) / 5000 - 0.8) < 0.03
    assert kept == sorted(kept)
    delays = [t - i * 0.001 for i, t in enumerate(ta) if t is not None]
    assert min(delays) >= 0.03 - 1e-12 and max(delays) <= 0.07 + 0.01
    line = DelayLine()
    line.push(2.0, "b")
    line.push(1.0, "a")
    line.push(2.0, "c")
    assert line.pop_due(1.5) == ["a"] and line.pop_due(2.0) == ["b", "c"] and len(line) == 0


def test_ready_line_spawn_and_sigterm_stop(tmp_path):
    spawn = tmp_path / "spawn.toml"
    spawn.write_text("[reference]\nlat_deg = 47.0\nlon_deg = 8.0\nalt_amsl_m = 400.0\n"
                     "[[vehicle]]\nx_m = 0.0\ny_m = 0.0\n[[vehicle]]\nx_m = 10.0\ny_m = 0.0\n")
    base, gcs = free_port_block(2)
    proc = subprocess.Popen([sys.executable, "-m", "etasmc_sitl.cli", "sim", "--vehicles", "2", "--aircraft",
                             "kinematic", "--base-port", str(base), "--gcs-port", str(gcs), "--spawn", str(spawn),
                             "--speed", "3"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        import time

        ready = json.loads(_read_line(proc, time.monotonic() + 30))
        assert ready["event"] == "ready" and ready["speed"] == 3.0
        v = ready["vehicles"]
        assert [(x["instance"], x["sysid"], x["port"], x["vehicle_port"]) for x in v] == \
            [(0, 1, base, base + 40), (1, 2, base + 1, base + 41)]
        assert v[1]["spawn_ned_m"] == [0.0, 10.0, 0.0]
        assert v[1]["home"]["lon_deg"] > v[0]["home"]["lon_deg"] == 8.0
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0
    stopped = json.loads(out.strip().splitlines()[-1])
    assert stopped["event"] == "stopped" and stopped["signal"] == "SIGTERM" and stopped["vehicle_time_s"] >= 0


def test_sigint_stops_a_running_sim_cleanly():
    with running_sim(1) as sim:
        pass
    assert sim.proc.returncode == 0 and sim.stopped is not None and sim.stopped["signal"] == "SIGINT"


def test_the_simulator_writes_its_wind_map_at_start_up(tmp_path, capsys):
    """--wind-map: the plant's wind field on the grid asked for, once, before the ready line; by default over the
    spawn points and the fan's outlet at the default heights; without --wind, calm air."""
    import pandas as pd

    from etasmc_sitl.runlog import windmap

    fan = REPO / "aircraft" / "wind" / "fan.toml"
    base, gcs = free_port_block(1)
    ports = ["--base-port", str(base), "--gcs-port", str(gcs), "--duration", "0.05", "--speed", "max"]
    asked = tmp_path / "asked.csv"
    assert main(["sim", *ports, "--wind", str(fan), "--wind-map", str(asked), "--wind-map-area=-1,1,0,3",
                 "--wind-map-heights-m", "0.5"]) == 0
    df = pd.read_csv(asked)
    assert list(df.columns) == list(windmap.COLUMNS) and len(df) == 21 * 31
    on_axis = df[(df["point_x_m"].abs() < 1e-9) & ((df["point_y_m"] - 2.0).abs() < 1e-9)]
    assert on_axis["wind_y_m_s"].tolist() == [-6.0]                  # 1 m in front of the fan (the table)
    default = tmp_path / "default.csv"
    assert main(["sim", *ports, "--wind", str(fan), "--wind-map", str(default)]) == 0
    d = pd.read_csv(default)
    m = windmap.MARGIN_M           # one vehicle at the origin, the fan's outlet at (0, 3)
    assert (d["point_x_m"].min(), d["point_x_m"].max()) == pytest.approx((-m, m))
    assert (d["point_y_m"].min(), d["point_y_m"].max()) == pytest.approx((-m, 3.0 + m))
    assert sorted(d["point_z_m"].unique()) == list(windmap.DEFAULT_HEIGHTS_M)
    calm = tmp_path / "calm.csv"
    assert main(["sim", *ports, "--aircraft", "kinematic", "--wind-map", str(calm)]) == 0
    assert (pd.read_csv(calm)["wind_speed_m_s"] == 0).all()
    capsys.readouterr()


def test_fly_asks_for_the_wind_map_over_the_flight_when_the_mission_has_wind(tmp_path):
    """The paper experiment: its slots along the leader's path, spawn points and fan zone, at the leader's
    height; a calm mission asks for none."""
    import argparse

    from etasmc_sitl.fleet.mission import load_mission
    from etasmc_sitl.fleet.sitl import sim_args
    from etasmc_sitl.runlog import windmap
    from etasmc_sitl.sim import cli as sim_cli

    ap = argparse.ArgumentParser()
    sim_cli.register(ap.add_subparsers())
    m = load_mission(REPO / "missions" / "paper_experiment.toml")
    args = ap.parse_args(["sim", *sim_args(m, tmp_path, 1.0, "alg37")])
    path, grid = sim_cli.wind_map_from_args(args, sim_cli.options_from_args(args))
    assert path == tmp_path / "wind-alg37.csv" and grid.heights_m == (0.5,)
    mg = windmap.MARGIN_M        # slots x -3.5..1.5 (leader -2.5 -> 1.5, delta_x up to 1), spawn x down to -4,
    assert grid.x_m == pytest.approx((-4.0 - mg, 1.5 + mg))          # fan zone y up to 3, slots y down to -1.75,
    assert grid.y_m == pytest.approx((-2.5 - mg, 3.0 + mg))          # spawn y down to -2.3, fan zone y to -2.5
    calm = load_mission(REPO / "missions" / "paper_experiment_nowind.toml")
    assert "--wind-map" not in sim_args(calm, tmp_path, 1.0, "alg37")


def _parsed(argv: list[str]):
    import argparse

    from etasmc_sitl.sim import cli as sim_cli

    ap = argparse.ArgumentParser()
    sim_cli.register(ap.add_subparsers())
    return sim_cli.options_from_args(ap.parse_args(["sim", *argv]))


@pytest.mark.parametrize("case", ["defaults", "everything", "fly's"])
def test_the_settings_go_to_the_command_line_and_back_unchanged(tmp_path, case):
    """SimOptions is the one settings type of the simulator: what a starter (fly) builds goes to `etasmc-sitl sim`
    as flags and comes back equal, every field included."""
    import dataclasses
    import math

    from etasmc_sitl.fleet.mission import load_mission
    from etasmc_sitl.fleet.sitl import sim_options
    from etasmc_sitl.shim.geo import GeoReference
    from etasmc_sitl.sim.config import Dropout, MocapOptions, SimOptions

    if case == "defaults":
        o = SimOptions(vehicles=1)
    elif case == "everything":
        o = SimOptions(vehicles=4, aircraft="F450", wind=tmp_path / "w.toml", spawn=tmp_path / "s.toml",
                       speed=math.inf, loss=0.1, latency_ms=12.5, jitter_ms=3.0, base_port=20000, gcs_port=20100,
                       vehicle_port_base=21000, host="127.0.0.1", seed=7, duration_s=30.0, truth=tmp_path / "t.csv",
                       home=GeoReference(40.0, -3.5, 650.0), params=(("MPC_XY_VEL_P_ACC", 1.8), ("COM_OF_LOSS_T", 2.0)),
                       tlog_dir=tmp_path / "tl", log_dir=tmp_path / "logs", lockstep=True, lockstep_participants=3,
                       lockstep_port=22000, lockstep_silence_s=9.0,
                       mocap=MocapOptions(port=23000, data_port=23005, group="239.1.2.3", rate_hz=120.0, noise_m=0.001,
                                          latency_ms=4.0, dropout_rate=0.01, origin_m=(1.0, -2.0, 0.0), yaw_deg=30.0,
                                          transmission="unicast", dropouts=(Dropout(2, 3.0, 1.5), Dropout(1, 5.0, 30.0, after_takeoff=True))))
    else:
        o = sim_options(load_mission(REPO / "missions" / "paper_experiment_mocap.toml"), tmp_path, 3.0, "proposed",
                        mocap_port=23000, lockstep=True)
        assert o.mocap is not None and o.params
    assert _parsed(o.to_argv()) == o
    bare = o.to_argv(ports=False)                      # fly's starter adds --vehicles and its ports
    assert not {"--vehicles", "--base-port", "--gcs-port", "--vehicle-port-base"} & set(bare)
    assert _parsed(["--vehicles", str(o.vehicles), *bare]) == dataclasses.replace(o, base_port=14540, gcs_port=14550,
                                                                                  vehicle_port_base=None)
