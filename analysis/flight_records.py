"""The flight records as the flight report's figures read them (`analysis.flight_figures`, `analysis.flight_views`):
the columns, the law phase's parts, and which of the paper's figures a law's view is.

The record columns read are named once, below (`COLUMNS`), so that a rename in `etasmc_sitl.runlog` is one edit
here (units and frames: `etasmc_sitl.runlog.dictionary`, docs/records.md). Every UAV has one colour in every
figure (`analysis.plotting.follower_color`: UAV1 blue, UAV2 orange, UAV3 green), the virtual leader UAV0 is
black; each law's label and colour are the registry's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from etasmc_sitl.laws import registry
from etasmc_sitl.laws.registry import Role

# the record columns the figures read (etasmc_sitl.runlog.flight's records.parquet)
COLUMNS = {"t": "t_s", "pos": ("pos_x_m", "pos_y_m", "pos_z_m"), "vel": ("vel_x_m_s", "vel_y_m_s", "vel_z_m_s"),
           "xt": ("xt_x_m", "xt_y_m", "xt_z_m"), "leader_pos": ("leader_pos_x_m", "leader_pos_y_m", "leader_pos_z_m"),
           "leader_vel": ("leader_vel_x_m_s", "leader_vel_y_m_s", "leader_vel_z_m_s"),
           "cmd": ("cmd_x_m_s", "cmd_y_m_s", "cmd_z_m_s"), "dh": ("dh_x_m_s", "dh_y_m_s", "dh_z_m_s"),
           "rho": "rho_m_s", "K": ("K0_m_s", "K1_1_s", "K2_1_m_s"), "event": "event", "e_norm": "e_norm_m_s",
           "threshold": "threshold_m_s"}
# the simulator's truth CSV (world NED)
TRUTH_WIND = ("wind_north_m_s", "wind_east_m_s", "wind_down_m_s")
PHASE_COLORS = {"form-up": "0.93", "leader moving": "#fff2cc", "hover": "0.86"}
# the paper's figure of each view of a law it flew, by the law's role (Figs. 15-20 of the flight experiment)
PAPER_FIGURES = {(Role.PROPOSED, "tracking"): "Fig. 15", (Role.PROPOSED, "measurement_error"): "Fig. 18",
                 (Role.PROPOSED, "control_input"): "Fig. 19", (Role.BASELINE, "tracking"): "Fig. 20"}


@dataclass(frozen=True)
class Figure_:
    """A figure written: its file name, the paper's figure number ('' for views the paper has not) and caption."""
    name: str
    paper: str
    caption: str


def paper_figure(algorithm: str, view: str) -> str:
    """The paper's number of this view of the law's flight ('' where the paper has none)."""
    law = registry.known(algorithm)
    if law is None or law.paper is None or not law.paper.flown:
        return ""
    return PAPER_FIGURES.get((law.role, view), "")


def tracking_stem(algorithm: str) -> str:
    """The file stem of the law's tracking figure: the paper's Fig. 15 for the proposed law, Fig. 20 (the
    baseline's) for any other."""
    law = registry.known(algorithm)
    return "fig15" if law is not None and law.role is Role.PROPOSED else "fig20"


def by_algorithm(records: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """The records of each algorithm, in the registry's order (then any other name, sorted)."""
    names = set(records["algorithm"])
    order = registry.in_registry_order(sorted(names))
    return {a: records[records["algorithm"] == a] for a in order}


def phases(g: pd.DataFrame) -> list[tuple[str, float, float]]:
    """The law phase's parts, from the leader's velocity in the records: form-up (the leader waits), leader
    moving, hover. [(name, t_start_s, t_end_s)]."""
    one = g[g["follower"] == g["follower"].min()]
    t = one[COLUMNS["t"]].to_numpy()
    if t.size == 0:
        return []
    speed = np.linalg.norm(one[list(COLUMNS["leader_vel"])].to_numpy(), axis=1)
    moving = np.flatnonzero(speed > 1e-6)
    if moving.size == 0:
        return [("form-up", float(t[0]), float(t[-1]))]
    a, b = float(t[moving[0]]), float(t[moving[-1]])
    out = [("form-up", float(t[0]), a), ("leader moving", a, b)]
    if b < t[-1]:
        out.append(("hover", b, float(t[-1])))
    return out


def shade_phases(ax, spans, *, label: bool = False) -> None:
    for name, a, b in spans:
        ax.axvspan(a, b, color=PHASE_COLORS.get(name, "0.9"), zorder=0, lw=0, label=name if label else None)


def phase_handles(spans) -> list:
    """Legend entries for the shaded phases (a figure that shades them says what the shades are)."""
    from matplotlib.patches import Patch

    return [Patch(color=PHASE_COLORS.get(n, "0.9"), label=n) for n, _, _ in spans]


def norm(h: pd.DataFrame, key: str) -> np.ndarray:
    return np.linalg.norm(h[list(COLUMNS[key])].to_numpy(float), axis=1)


def uav(f) -> str:
    return f"UAV{int(f)}"


def thresholds(h: pd.DataFrame) -> np.ndarray | None:
    """The trigger threshold the records carry per tick (m/s), None for a run folder written before they did."""
    col = COLUMNS["threshold"]
    if col not in h or not h[col].notna().any():
        return None
    return h[col].to_numpy(float)
