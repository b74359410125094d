"""The observer's adaptation (analysis.observer_adaptation, issue 23 item 4): the committed table is what the
numerical study gives now, and its claims hold on it: under the floor G never reaches the floor (a fixed-gain
observer, identical follower by follower to G held at 2), and the paper's adaptive G loses to a constant gain."""

from pathlib import Path

import numpy as np
import pandas as pd

from analysis.observer_adaptation import DEFAULT_OUT, SCENARIO, study, verdict
from etasmc_sitl.numerics.scenario import load_scenario

COMMITTED = Path(DEFAULT_OUT) / "observer_adaptation.csv"


def test_the_committed_table_is_what_the_study_gives_now():
    now = study(load_scenario(SCENARIO))
    then = pd.read_csv(COMMITTED, dtype={"events_by_follower": str, "mean_error_by_follower_m": str})
    assert now["variant"].tolist() == then["variant"].tolist()
    assert now["events_by_follower"].tolist() == then["events_by_follower"].tolist()
    num = [c for c in now.columns if now[c].dtype.kind in "fi"]
    np.testing.assert_allclose(now[num].to_numpy(float), then[num].to_numpy(float), rtol=1e-4, atol=1e-9)


def test_the_floor_observer_is_a_fixed_gain_observer_and_the_verdict_says_so():
    t = pd.read_csv(COMMITTED, dtype={"events_by_follower": str, "mean_error_by_follower_m": str})
    floor = t[t["variant"] == "floor 2 (ours)"].iloc[0]
    held = t[t["variant"] == "floor 2 (ours): G held at 2"].iloc[0]
    assert floor["G_max_from_0s"] < 0.27 < 2.0 and floor["gain_above_floor_share"] == 0
    assert floor["events_by_follower"] == held["events_by_follower"]
    assert floor["mean_error_by_follower_m"] == held["mean_error_by_follower_m"]
    paper = t[t["variant"] == "paper (as printed)"].iloc[0]
    at_mean = t[t["variant"].str.startswith("paper (as printed): G held at its mean")].iloc[0]
    assert 0.7 < paper["G_min"] < paper["G_max"] < 1.8
    assert at_mean["mean_consensus_error_after_5s_m"] < paper["mean_consensus_error_after_5s_m"]
    text = "\n".join(verdict(t))
    assert "floor 2 (ours)**: G stays below its floor 2" in text and "no variant tried" in text
