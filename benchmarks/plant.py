"""Plant benchmark: flies the acceptance checks on the real JSBSim model and measures speed.

    python benchmarks/plant.py --out benchmarks/results     -> benchmarks/results/plant.json

Flight figures come from deterministic runs (the same every time); real-time factors (simulated
seconds per wall second, physics at the default 500 Hz, inner loop included, vehicles stepped
round-robin in this one process) are medians of several runs.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
from pathlib import Path

import jsbsim

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from etasmc_sitl.plant import checks  # noqa: E402
from etasmc_sitl.plant.jsbsim_vehicle import DEFAULT_PHYSICS_RATE_HZ  # noqa: E402
from etasmc_sitl.plant.wind import load_wind  # noqa: E402

WIND_DIR = ROOT / "aircraft" / "wind"


def _median(fn, runs: int) -> tuple[float, list[float]]:
    values = [fn() for _ in range(runs)]
    return statistics.median(values), values


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="directory for plant.json")
    ap.add_argument("--runs", type=int, default=5, help="runs per speed figure (median)")
    args = ap.parse_args(argv)

    hover = checks.fly_hover("qav250", alt_m=1.0, settle_s=5.0, window_s=10.0)
    hover_f450 = checks.fly_hover("F450", alt_m=1.0, settle_s=5.0, window_s=10.0)
    steps = {name: checks.fly_velocity_step("qav250", axis=axis, speed_m_s=2.0)
             for name, axis in (("north", 0), ("east", 1), ("climb", 2))}
    step_f450 = checks.fly_velocity_step("F450", axis=0, speed_m_s=2.0)
    steady = checks.fly_wind_hold("qav250", wind=load_wind(WIND_DIR / "steady_3ms.toml"), duration_s=10.0)
    fan = checks.fly_fan_probe("qav250", fan=load_wind(WIND_DIR / "fan.toml"))

    rtf1, rtf1_all = _median(lambda: checks.real_time_factor(1, sim_s=20.0), args.runs)
    rtf25, rtf25_all = _median(lambda: checks.real_time_factor(25, sim_s=4.0), max(3, args.runs // 2 + 1))
    bare1, _ = _median(lambda: checks.bare_jsbsim_real_time_factor("qav250", sim_s=20.0), args.runs)
    rtf25_fan, _ = _median(lambda: checks.real_time_factor(25, sim_s=4.0, wind=load_wind(WIND_DIR / "fan.toml")), 3)

    north = steps["north"]
    result = {
        "hover_alt_err_m": hover.alt_err_max_m,
        "vel_step_rise_s": north.rise_s,
        "vel_step_overshoot_frac": north.overshoot_frac,
        "vel_steady_err_m_s": north.steady_err_m_s,
        "fan_wind_at_probe_m_s": math.hypot(*fan.wind_vehicle_m_s),
        "fan_lateral_force_n": fan.lateral_force_n,
        "rtf_1_vehicle": rtf1,
        "rtf_25_vehicles": rtf25,
        "details": {
            "aircraft": "qav250",
            "physics_rate_hz": DEFAULT_PHYSICS_RATE_HZ,
            "hover_window_s": 10.0,
            "hover_xy_err_m": hover.xy_err_max_m,
            "hover_alt_err_m_f450": hover_f450.alt_err_max_m,
            "vel_steps_2m_s": {k: {"rise_s": r.rise_s, "overshoot_frac": r.overshoot_frac,
                                   "steady_err_m_s": r.steady_err_m_s, "off_axis_dev_m": r.off_axis_dev_m}
                               for k, r in (*steps.items(), ("north_f450", step_f450))},
            "steady_wind_3m_s": {"drift_max_m": steady.drift_max_m, "drag_n": steady.force_along_n,
                                 "drag_expected_n": steady.expected_force_n,
                                 "rotor_k_n_per_m_s": steady.rotor_k_n_per_m_s,
                                 "tilt_deg": math.degrees(steady.tilt_into_wind_rad),
                                 "tilt_expected_deg": math.degrees(steady.expected_tilt_rad)},
            "fan": {"probe_paper_m": list(checks.FAN_PROBE_PAPER_M), "wind_vehicle_m_s": list(fan.wind_vehicle_m_s),
                    "wind_table_m_s": list(fan.wind_table_m_s),
                    "table_at_probe_exactly_m_s": list(load_wind(WIND_DIR / "fan.toml").wind_ned_m_s(0.0, fan.probe_ned_m)), "drift_max_m": fan.drift_max_m,
                    "hold_pos_err_m": fan.hold_pos_err_m},
            "rtf_1_vehicle_runs": rtf1_all,
            "rtf_25_vehicles_runs": rtf25_all,
            "rtf_25_vehicles_fan_wind": rtf25_fan,
            "rtf_1_vehicle_bare_jsbsim_no_inner_loop": bare1,
            "machine": {"python": platform.python_version(), "jsbsim": jsbsim.__version__,
                        "processor": platform.processor() or platform.machine()},
        },
    }
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "plant.json"
    path.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    for key in ("hover_alt_err_m", "vel_step_rise_s", "vel_step_overshoot_frac", "vel_steady_err_m_s",
                "fan_wind_at_probe_m_s", "fan_lateral_force_n", "rtf_1_vehicle", "rtf_25_vehicles"):
        print(f"{key:26s} {result[key]:.4g}")
    print(f"fan drift {fan.drift_max_m:.3f} m, steady-wind drift {steady.drift_max_m:.3f} m, "
          f"25 vehicles in the fan's wind {rtf25_fan:.2f}x, bare JSBSim (no inner loop) {bare1:.0f}x; wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
