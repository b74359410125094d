"""`etasmc-sitl fly` refuses every bad flag and file with exit code 2 and `etasmc-sitl fly: error: ...` naming
what was wrong and what is accepted, before anything starts; the simulator's own start-up error is shown."""

from __future__ import annotations

import subprocess
import sys

import pytest
from fly_helpers import MISSIONS, REPO, edited_mission

from etasmc_sitl.cli import main
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.fleet.links import link_budgets, parse_url

NOWIND = str(MISSIONS / "paper_experiment_nowind.toml")


@pytest.mark.parametrize("args, match", [
    (["--connect", "foo://bar"], "unknown connection type 'foo://'; accepted: udpin://HOST:PORT"),
    (["--connect", "udpin://0.0.0.0:99999"], "port '99999' is not a number in 1..65535"),
    (["--connect", "serial:///dev/ttyNOPE0:57600"], "no such serial device /dev/ttyNOPE0"),
    (["--connect", "serial:///dev/null:fast"], "baud rate 'fast' is not a number"),
    (["--connect", "udpout://:14540"], "udpout needs the vehicle's address"),
    (["--sysids", "1,2,x"], "argument --sysids: expected comma-separated system ids in 1..254"),
    (["--sysids", "1,1,2"], "system ids repeat"),
    (["--sysids", "1,2"], "--sysids gives 2 system ids, the mission has 3 followers"),
    (["--sysids", "1,2,4"], "in SITL the simulator's vehicles have system ids 1..3"),
    (["--base-port", "80000"], "argument --base-port: expected a UDP port in 1024..65435"),
    (["--speed", "nan"], "argument --speed: expected a number > 0 or 'max', got 'nan'"),
    (["--speed", "max", "--realtime"], "--speed max needs lockstep"),
    (["--speed", "8", "--realtime"], "--speed 8 with --realtime: at most 6"),
    (["--lockstep", "--realtime"], "not allowed with argument"),
    (["--gcs-port", "80"], "argument --gcs-port: expected a UDP port in 1024..65535, got '80'"),
    (["--connect", "udpin://0.0.0.0:14540", "--speed", "2"], "--speed 2: real vehicles fly at speed 1"),
    (["--connect", "udpin://0.0.0.0:14540", "--gcs-port", "14550"], "--gcs-port, --aircraft"),
    (["--aircraft", "cessna"], "aircraft 'cessna' is not known; accepted: qav250, F450, kinematic"),
    (["--algorithm", "alg99"], "--algorithm 'alg99': accepted are proposed, alg37, alg27"),
    (["--velocity-loop", "bogus"], "velocity_loop = 'bogus': accepted values are 'px4_default', 'stiff'"),
    (["--connect", "udpin://0.0.0.0:14540", "--base-port", "30000"], "--base-port, --gcs-port, --aircraft, --velocity-loop, --lockstep and --vehicle-tlogs are for SITL"),
    (["--connect", "udpin://0.0.0.0:14540", "--vehicle-tlogs"], "--vehicle-tlogs are for SITL"),
    (["--connect", "udpin://0.0.0.0:14540", "--velocity-loop", "stiff"], "are for SITL; with --connect nothing"),
])
def test_bad_flags_exit_2_with_the_reason(tmp_path, capsys, args, match):
    with pytest.raises(SystemExit) as exc:     # argparse's own errors exit directly
        raise SystemExit(main(["fly", NOWIND, "--out", str(tmp_path / "run"), *args]))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "etasmc-sitl fly: error:" in err and match in err, err
    assert not (tmp_path / "run").exists()


def test_missing_mission_and_wind_file(tmp_path, capsys):
    assert main(["fly", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml: no such file" in capsys.readouterr().err
    mission = edited_mission(tmp_path, lambda d: d["sim"].update(wind=str(tmp_path / "gone.toml")))
    assert main(["fly", str(mission), "--out", str(tmp_path / "run")]) == 2
    assert "[sim] wind = " in capsys.readouterr().err


@pytest.mark.timeout(120)
def test_the_simulators_start_up_error_is_shown(tmp_path):
    """A wind table that exists but is not valid: the simulator refuses it; fly says why, not only 'exited'."""
    bad = tmp_path / "wind.toml"
    bad.write_text("kind = 'tornado'\n")
    mission = edited_mission(tmp_path, lambda d: d["sim"].update(wind=str(bad)))
    proc = subprocess.run([sys.executable, "-m", "etasmc_sitl.cli", "fly", str(mission), "--algorithm", "proposed",
                           "--out", str(tmp_path / "run"), "--no-progress"], cwd=REPO, capture_output=True, text=True,
                          timeout=110)
    assert proc.returncode == 1, proc.stderr
    assert "before it was ready: etasmc-sitl sim: error:" in proc.stdout, proc.stdout
    assert "wind.toml" in proc.stdout


def test_url_parsing_and_link_budget():
    u = parse_url("serial:///dev/null:57600")
    assert (u.device, u.baud, u.capacity_bytes_s) == ("/dev/null", 57600, 5760.0)
    assert parse_url("udpin://0.0.0.0:14540").port == 14540
    with pytest.raises(ConfigError, match="expected udpin://HOST:PORT"):
        parse_url("udpin://14540")
    # a 57600 baud radio cannot carry ODOMETRY at 50 Hz for three vehicles (245 B x 50 Hz each) ...
    (b,) = link_budgets(["serial:///dev/null:57600"], 3, 50.0)
    assert b.vehicles == 3 and not b.ok and b.needed_bytes_s > 3 * 245 * 50
    # ... nor for one; at 5 Hz one vehicle fits; UDP is not limited unless stated
    assert not link_budgets(["serial:///dev/null:57600"], 1, 50.0)[0].ok
    assert link_budgets(["serial:///dev/null:57600"], 1, 5.0)[0].ok
    assert all(b.ok for b in link_budgets(["udpin://0.0.0.0:1", "udpin://0.0.0.0:2"], 2, 50.0))
    assert not link_budgets(["udpin://0.0.0.0:1"], 3, 50.0, capacity_override_bytes_s=20_000)[0].ok


def _many_followers(data: dict, n: int = 300) -> None:
    """`n` followers in a line behind the leader, each hearing the one ahead (the first the leader), at their slots."""
    adjacency = [[0] * n for _ in range(n)]
    for k in range(1, n):
        adjacency[k][k - 1] = 1
    x0, y0 = data["sequence"]["leader_start"][:2]
    data["graph"] = {"adjacency": adjacency, "leader": [1] + [0] * (n - 1)}
    data["formation"] = {"delta": [[0.5 * (k + 1), 0.0, 0.0] for k in range(n)]}
    data["sim"]["spawn"] = [[x0 - 0.5 * (k + 1), y0] for k in range(n)]


def test_a_fleet_larger_than_the_simulator_takes_is_refused_before_it_starts(tmp_path, capsys):
    mission = edited_mission(tmp_path, _many_followers)
    assert main(["fly", str(mission), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "etasmc-sitl fly: error: the mission has 300 followers: the simulator flies at most 200" in err, err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("n", [3, 25, 41, 200])
def test_a_fleet_of_any_size_the_simulator_takes_gets_ports_that_do_not_collide(tmp_path, n):
    """PX4 SITL's layout (API 14540 + i, vehicles 14580 + i, GCS + 90) up to 40 vehicles; more: the vehicles' ports
    right after the API ports, the GCS port after those; the simulator's own check accepts the command fly builds."""
    from etasmc_sitl.fleet import simproc
    from etasmc_sitl.fleet.mission import load_mission
    from etasmc_sitl.fleet.sitl import check_sitl, sim_args
    from etasmc_sitl.sim import cli as sim_cli

    import argparse

    mission = load_mission(edited_mission(tmp_path, lambda d: _many_followers(d, n)))
    check_sitl(mission, None)                            # what the simulator would refuse, refused here
    base, gcs = simproc.free_port_block(n)
    cmd = simproc.sim_command(sim_args(mission, tmp_path, 1.0, "proposed"), n, base, gcs)
    ap = argparse.ArgumentParser()
    sim_cli.register(ap.add_subparsers())
    o = sim_cli.options_from_args(ap.parse_args(cmd[cmd.index("sim"):]))
    api = set(range(o.base_port, o.base_port + n))
    own = set(range(o.local_port_base, o.local_port_base + n))
    assert o.vehicles == n and not api & own and o.gcs_port not in api | own
    assert (o.local_port_base - o.base_port, o.gcs_port - o.base_port) == ((40, 90) if n <= 40 else (n, 2 * n + 10))
