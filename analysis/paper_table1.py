"""The paper's Table 1 (our copy's numbers), and ours printed or merged beside it.

Imports no pandas at module level: `etasmc-sitl table1` prints the table while another process writes the
run folder's files, and pandas' import would cost that print a few tenths of a second.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

# The paper's Table 1, per follower 1..5: events, max gap s, min gap s, mean consensus error m.
PAPER_TABLE1 = {
    "proposed": ([128, 112, 118, 105, 129], [0.727, 0.617, 0.766, 0.894, 0.824],
                 [0.018, 0.060, 0.053, 0.063, 0.017], [0.0512, 0.0370, 0.0513, 0.0537, 0.0593]),
    "alg27": ([392, 355, 335, 297, 295], [0.466, 0.376, 0.456, 0.854, 0.598],
              [0.005, 0.006, 0.006, 0.015, 0.013], [0.3199, 0.2691, 0.4388, 0.5361, 0.4591]),
    "alg37": ([336, 351, 324, 325, 331], [0.401, 0.352, 0.393, 0.409, 0.407],
              [0.025, 0.015, 0.020, 0.014, 0.081], [0.1185, 0.0854, 0.1065, 0.0931, 0.1286]),
}


def paper_table1() -> pd.DataFrame:
    import pandas as pd

    rows = []
    for alg, (ev, mx, mn, err) in PAPER_TABLE1.items():
        for i in range(5):
            rows.append({"algorithm": alg, "follower": i + 1, "events": ev[i], "max_inter_event_s": mx[i],
                         "min_inter_event_s": mn[i], "mean_consensus_error_m": err[i]})
    return pd.DataFrame(rows)


def side_by_side(table: pd.DataFrame) -> pd.DataFrame:
    """Our Table 1 beside the paper's (for the 5-follower study)."""
    paper = paper_table1().rename(columns={c: f"paper_{c}" for c in
                                           ("events", "max_inter_event_s", "min_inter_event_s",
                                            "mean_consensus_error_m")})
    return table.merge(paper, on=["algorithm", "follower"], how="left")


def format_table1(rows: list[dict], with_paper: bool) -> str:
    """Table 1 as text, our numbers and (with_paper) the paper's side by side. Plain string formatting:
    the command prints it without importing pandas (the tables are written by another process)."""
    cols = [("algorithm", "algorithm", "{}"), ("follower", "i", "{}"), ("events", "events", "{}"),
            ("max_inter_event_s", "max gap s", "{:.4f}"), ("min_inter_event_s", "min gap s", "{:.4f}"),
            ("mean_consensus_error_m", "mean err m", "{:.4f}"), ("inter_event_bound_s", "T2 bound s", "{:.4f}")]
    paper_cols = [("paper ev", "{}"), ("paper max", "{:.4f}"), ("paper min", "{:.4f}"), ("paper err", "{:.4f}")]
    header = [c[1] for c in cols] + ([p[0] for p in paper_cols] if with_paper else [])
    body = []
    for r in rows:
        cells = ["" if isinstance(r[k], float) and math.isnan(r[k]) else fmt.format(r[k]) for k, _, fmt in cols]
        if with_paper:
            paper = PAPER_TABLE1.get(r["algorithm"])
            i = r["follower"] - 1
            cells += [fmt.format(paper[j][i]) if paper and i < len(paper[j]) else ""
                      for j, (_, fmt) in enumerate(paper_cols)]
        body.append(cells)
    widths = [max(len(h), *(len(b[k]) for b in body)) for k, h in enumerate(header)]
    lines = [" ".join(h.rjust(w) for h, w in zip(header, widths))]
    lines += [" ".join(c.rjust(w) for c, w in zip(b, widths)) for b in body]
    return "\n".join(lines)
