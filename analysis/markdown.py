"""Small frames as markdown tables for the committed reports (no tabulate dependency)."""

from __future__ import annotations

import numpy as np
import pandas as pd


def markdown_table(df: pd.DataFrame) -> str:
    """One row per row of `df`, its columns as the header; floats to 4 significant digits (whole numbers from
    1000 on), NaN as an empty cell."""
    cols = list(df.columns)
    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for r in df.itertuples(index=False):
        lines.append("| " + " | ".join(cell(v) for v in r) + " |")
    return "\n".join(lines)


def cell(v) -> str:
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return ""
        return f"{v:.4g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)
