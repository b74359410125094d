"""The latency margin (analysis.latency_margin): each impaired flight against its reference twin of the same
repeat, whether the formation holds by the study's rule, and each law's margin."""

import json

import pandas as pd
import pytest

from analysis.latency_margin import cells, flights, margins, write_latency
from etasmc_sitl.errors import ConfigError

CELLS = [(0.0, 0.0, 1e-9), (50.0, 10.0, 0.02), (100.0, 20.0, 0.05), (200.0, 40.0, 0.10)]
# mean error per (algorithm, cell) over 2 repeats; None: the flight did not complete
E = {"proposed": [(0.18, 0.19), (0.20, 0.22), (0.30, 0.39), (None, 0.9)],
     "alg37": [(0.22, 0.24), (0.25, 0.26), (0.30, 0.31), (0.40, 0.45)]}


def fake_run(tmp_path, cells_=CELLS):
    run = tmp_path / "run"
    (run / "rows").mkdir(parents=True)
    (run / "manifest.json").write_text(json.dumps({"mode": "sitl", "name": "lat", "algorithms": list(E)}))
    rows, scenario = [], 0
    for rep in (0, 1):
        for k, (lat, jit, loss) in enumerate(cells_):
            for alg in E:
                folder = f"flights/s{scenario:05d}/{alg}"
                (run / folder).mkdir(parents=True)
                (run / folder / "mission.toml").write_text(f"[sim]\njitter_ms = {jit}\n")
                err = E[alg][k][rep]
                for f in (1, 2, 3):
                    rows.append({"scenario": scenario, "algorithm": alg, "follower": f, "cell": k, "repeat": rep,
                                 "latency_ms": lat, "loss": loss, "flight_dir": folder,
                                 "completed": err is not None, "reason": "completed" if err else "watchdog: landed",
                                 "events": 100, "mean_consensus_error_m": err if err else float("nan"),
                                 "max_consensus_error_m": 1.0})
            scenario += 1
    pd.DataFrame(rows).to_parquet(run / "rows" / "part-s00000.parquet")
    return run


def test_the_rule_and_the_margins(tmp_path):
    f = flights(fake_run(tmp_path))
    c = cells(f).set_index(["algorithm", "cell"])
    # proposed at 100 ms: 0.30 / 0.18 = 1.67 and 0.39 / 0.19 = 2.05 > 2: does not hold
    assert bool(c.loc[("proposed", 1), "holds"]) and not bool(c.loc[("proposed", 2), "holds"])
    assert c.loc[("proposed", 3), "completed"] == 1 and "watchdog" in c.loc[("proposed", 3), "reasons"]
    assert all(c.xs("alg37", level="algorithm")["holds"])
    m = margins(cells(f))
    assert m["proposed"] == {"holds_up_to": [50.0, 10.0, 0.02], "first_not_held": [100.0, 20.0, 0.05],
                             "holds_at_target": False}
    assert m["alg37"]["holds_up_to"] == [200.0, 40.0, 0.10] and m["alg37"]["holds_at_target"]
    text = write_latency(fake_run(tmp_path / "again"), tmp_path / "out").read_text()
    assert "does not meet the target" in text


def test_a_study_without_its_reference_cell_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="reference cell"):
        flights(fake_run(tmp_path, cells_=[(10.0, 0.0, 0.0)] + CELLS[1:]))
