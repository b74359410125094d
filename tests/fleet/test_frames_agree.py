"""Both ends of the link put the frames together the same way: vehicles standing 300-400 m from the mission's
reference point (home_offsets, GPS-style) are seen by the ground station where the simulator put them, to
the centimetre. (With the ground station's old equirectangular projection on a 6 378 137 m Earth against the
vehicles' PX4 projection on 6 371 000 m, they were 0.11 % off: 0.4 m at 360 m.)"""

from __future__ import annotations

import csv

import pytest
from fly_helpers import edited_mission

from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.simproc import running_sim
from etasmc_sitl.fleet.sitl import fly_all, write_spawn

FAR = [[300.0, 200.0], [-250.0, 310.0], [120.0, -380.0]]      # paper frame x east, y north, metres


@pytest.mark.timeout(120)
def test_the_ground_station_sees_the_vehicles_where_the_simulator_put_them(tmp_path):
    mission = load_mission(edited_mission(tmp_path, lambda d: (d["sim"].update(aircraft="kinematic", spawn=FAR))))
    spawn = write_spawn(mission, tmp_path / "spawn.toml")
    with running_sim(["--aircraft", "kinematic", "--speed", "2", "--spawn", str(spawn)], 3, tmp_path / "sim.log") as sim:
        fly_all(mission, ["proposed"], tmp_path / "run", connect=sim.urls, dry_run=True, progress=False)
    with (tmp_path / "run" / "preflight-proposed.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["follower"]) for r in rows] == [1, 2, 3]
    for r, (x, y) in zip(rows, FAR):
        assert float(r["pos_x_m"]) == pytest.approx(x, abs=0.01) and float(r["pos_y_m"]) == pytest.approx(y, abs=0.01), r
