"""End to end: `fly` on the paper's experiment through real MAVSDK against the real simulator (JSBSim
QAV250s behind the PX4 shim, started by `fly` itself), both algorithms, in lockstep at speed max.

One flight pair per mission per module; the tests read its run folder. Lockstep makes the flights independent of
the machine's load (docs/sim.md "Lockstep"): the missions fly as shipped (the stock PX4 velocity loop), no tick is
skipped, and the same flight at another speed gives the same result to the last bit
(`test_the_paper_flight_repeats_at_another_speed`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from etasmc_sitl.fleet.mission import load_mission
from etasmc_sitl.fleet.sitl import fly_all
from etasmc_sitl.plant import VELOCITY_LOOPS
from etasmc_sitl.runlog import dictionary
from etasmc_sitl.runlog.flight import SUMMARY_COLUMNS, read_records
from fly_helpers import stop_record

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
SPEED = math.inf          # lockstep at speed max


def _fly(tmp_path_factory, name: str, speed: float = SPEED):
    mission = load_mission(MISSIONS / f"{name}.toml")
    out = tmp_path_factory.mktemp(name) / "run"
    result = fly_all(mission, ["proposed", "alg37"], out, speed=speed, progress=False, logs=False)
    return mission, out, result


@pytest.fixture(scope="module")
def fan(tmp_path_factory):
    return _fly(tmp_path_factory, "paper_experiment")


@pytest.fixture(scope="module")
def fan_at_3(tmp_path_factory):
    return _fly(tmp_path_factory, "paper_experiment", speed=3.0)


@pytest.fixture(scope="module")
def calm(tmp_path_factory):
    return _fly(tmp_path_factory, "paper_experiment_nowind")


@pytest.mark.timeout(240)
def test_both_flights_complete_land_and_disarm(fan):
    mission, out, result = fan
    assert [o.algorithm for o in result.outcomes] == ["proposed", "alg37"]
    for o in result.outcomes:
        assert o.completed, o.reason
        assert o.landed == {1: True, 2: True, 3: True}, f"{o.algorithm}: not every vehicle disarmed: {o.landed}"


@pytest.mark.timeout(240)
def test_record_is_complete(fan):
    mission, out, result = fan
    for name in ("mission.toml", "events.csv", "summary.csv", "outcome.json", "sim-proposed.json", "sim-alg37.json"):
        assert (out / name).is_file(), name
    rec = read_records(out)
    duration = mission.sequence.law_duration_s
    # each tick carries the threshold its trigger compared |e| with: tau, and Alg 37's rho_b = 0.5 (K1 - D)
    thr = rec.groupby("algorithm")["threshold_m_s"]
    assert thr.min().to_dict() == thr.max().to_dict() == pytest.approx(
        {"proposed": mission.proposed.tau, "alg37": mission.alg37.rho_b})
    for alg in ("proposed", "alg37"):        # the simulator's wind map, for the reports' top-down view
        wind = pd.read_csv(out / f"wind-{alg}.csv")
        assert list(wind.columns) == list(dictionary.columns(dictionary.WIND_MAP))
        assert set(wind["point_z_m"]) == {0.5} and wind["wind_speed_m_s"].max() == pytest.approx(6.0)
    for (alg, f), g in rec.groupby(["algorithm", "follower"]):
        assert g["t_s"].iloc[0] == pytest.approx(0.0, abs=1e-9)
        assert g["t_s"].iloc[-1] >= duration - 0.1, f"{alg} follower {f}: record ends at {g['t_s'].iloc[-1]}"
        # ticks at the mission's rate on the vehicle clock; on a loaded machine the ground station skips
        # ticks it could not serve in time (test_the_law_ticks_on_time)
        assert len(g) >= 0.6 * duration * mission.law.rate_hz
        assert np.all(np.diff(g["vehicle_time_s"]) > 0)
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns) == SUMMARY_COLUMNS
    assert sorted(zip(summary.algorithm, summary.follower)) == [(a, f) for a in ("alg37", "proposed") for f in (1, 2, 3)]
    events = pd.read_csv(out / "events.csv")
    assert list(events.columns) == list(dictionary.columns(dictionary.EVENTS))
    counted = events.groupby(["algorithm", "follower"]).size()
    # the simulator's truth, NED and keyed on sysid, with the follower fly gave it (follower i = sysid i here)
    for alg in ("proposed", "alg37"):
        truth = pd.read_csv(out / f"truth-{alg}.csv")
        assert list(truth.columns) == list(dictionary.columns(dictionary.TRUTH))
        assert (truth["follower"] == truth["sysid"]).all() and set(truth["sysid"]) == {1, 2, 3}
    for r in summary.itertuples():
        assert r.events == counted[(r.algorithm, r.follower)] == rec[(rec.algorithm == r.algorithm)
                                                                        & (rec.follower == r.follower)]["event"].sum()
        # MAVSDK's 20 Hz repetition is the ZOH: messages are counted apart from events, and outnumber them
        # whenever the law holds a command for longer than 50 ms of wall time
        assert r.setpoint_messages > 0


@pytest.mark.timeout(240)
def test_the_law_ticks_on_time(fan):
    """Issue 11, item 6: each follower's law ticks at t0 + k / rate_hz of its vehicle's clock, vehicle_time_s
    the time a tick is for and t_s = k / rate_hz, and the outcome counts the same ticks as the records. In
    lockstep the vehicles' time waits for the ground station: no tick is skipped or extrapolated, on any machine
    (in real time a loaded one skips some: benchmarks/ticks.py; the rule is test_ticks.py's). ODOMETRY runs at
    the law's rate (each tick has its own sample)."""
    mission, out, result = fan
    period = 1.0 / mission.law.rate_hz
    expected = math.floor(mission.sequence.law_duration_s * mission.law.rate_hz + 1e-9) + 1
    by_alg = {o.algorithm: o for o in result.outcomes}
    for (alg, f), g in read_records(out).groupby(["algorithm", "follower"]):
        o = by_alg[alg]
        assert o.clock == "lockstep"
        assert o.telemetry_rate_hz == mission.law.rate_hz
        n = (g["vehicle_time_s"].to_numpy() - g["vehicle_time_s"].iloc[0]) / period
        k = np.round(n)
        np.testing.assert_allclose(n, k, atol=1e-6, err_msg=f"{alg} follower {f}: a tick off the schedule")
        np.testing.assert_allclose(g["t_s"], k * period, atol=1e-9)
        assert (np.diff(k) == 1).all(), f"{alg} follower {f}: {np.unique(np.diff(k))}"
        assert o.ticks[f]["served"] == len(g) and o.ticks[f]["skipped"] == 0, (o.ticks[f], len(g))
        assert o.ticks[f]["extrapolated"] == 0, o.ticks[f]
        # the law phase ran to its end: its last tick within two periods of it (the end need not fall on a tick)
        assert k[-1] >= expected - 3, f"{alg} follower {f}: the last tick is {k[-1]:g} of {expected}"


@pytest.mark.timeout(300)
def test_the_paper_flight_repeats_at_another_speed(fan, fan_at_3):
    """Issue 22's determinism: the paper flight, both laws, in lockstep at speed max and at speed 3 gives every
    follower the same event count and the same mean consensus error (to 1e-6 m; in fact to the last bit)."""
    (_, out_max, _), (_, out_3, _) = fan, fan_at_3
    a = pd.read_csv(out_max / "summary.csv").set_index(["algorithm", "follower"]).sort_index()
    b = pd.read_csv(out_3 / "summary.csv").set_index(["algorithm", "follower"]).sort_index()
    assert list(a.index) == list(b.index) and len(a) == 6
    assert (a["events"] == b["events"]).all(), pd.concat([a["events"], b["events"]], axis=1)
    np.testing.assert_allclose(a["mean_consensus_error_m"], b["mean_consensus_error_m"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(a["max_consensus_error_m"], b["max_consensus_error_m"], rtol=0, atol=1e-6)


@pytest.mark.timeout(240)
def test_formation_forms_and_follows_the_leader(fan):
    mission, out, result = fan
    rec = read_records(out)
    seq = mission.sequence
    err = np.sqrt(rec.xt_x_m ** 2 + rec.xt_y_m ** 2 + rec.xt_z_m ** 2)
    for (alg, f), g in rec.assign(err=err).groupby(["algorithm", "follower"]):
        formed = g[(g.t_s > seq.form_up_s - 2.0) & (g.t_s < seq.form_up_s)]["err"]
        assert formed.mean() < 0.3, f"{alg} follower {f}: formation not formed before the leader moves"
        end = g[g.t_s > g.t_s.max() - 2.0]
        assert end["err"].mean() < 0.3, f"{alg} follower {f}: not in its slot at the end"
        # the leader really went from start to end, and the follower went with it
        assert end["leader_pos_x_m"].iloc[-1] == pytest.approx(seq.leader_end[0])
        assert end["pos_x_m"].mean() == pytest.approx(seq.leader_end[0] - mission.formation.delta[f - 1][0], abs=0.4)


@pytest.mark.timeout(240)
def test_without_the_fan_both_hold_the_formation(calm):
    mission, out, result = calm
    assert all(o.completed for o in result.outcomes), [o.reason for o in result.outcomes]
    summary = pd.read_csv(out / "summary.csv")
    for r in summary.itertuples():
        assert r.mean_consensus_error_m < 0.3, f"{r.algorithm} follower {r.follower}: {r.mean_consensus_error_m}"


@pytest.mark.timeout(120)
def test_the_observer_is_compared_with_the_wind_the_simulator_applied(fan):
    """Issue 11, item 1: from the fan flight's run folder (truth, and the wind-step response the simulator
    flew for its vehicles' parameters), each follower's recorded dh against the wind-induced disturbance;
    the jet blows along -y, so a follower that flew through it has a y disturbance and none on x."""
    from analysis.compare import observer_diagnostics
    from etasmc_sitl.runlog.flight import read_mission

    mission, out, _ = fan
    tracking, d_wind, why = observer_diagnostics(out, read_records(out), read_mission(out))
    assert why == "" and list(tracking["follower"]) == [1, 2, 3], why
    assert set(tracking.columns) <= set(dictionary.columns(dictionary.OBSERVER_TRACKING))
    response = stop_record(out, "proposed")["wind_response"]
    assert response["aircraft"] == mission.sim.aircraft and max(response["north"]) > 0.05
    assert response["params"]["MPC_XY_VEL_P_ACC"] == VELOCITY_LOOPS[mission.sim.velocity_loop]["MPC_XY_VEL_P_ACC"]
    assert tracking["rms_d_y_m_s"].max() > 0.02                # someone crossed the jet
    assert (tracking["rms_d_x_m_s"] == 0).all()
    assert tracking[["mean_abs_d_minus_dh_m_s", "rms_d_minus_dh_y_m_s"]].notna().all().all()
