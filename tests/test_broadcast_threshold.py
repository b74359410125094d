"""missions/broadcast_threshold.py (issue 14, item 2): the sweep runs, counts messages against continuous
communication, and writes its table, figure and report."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "missions"))

import broadcast_threshold  # noqa: E402


@pytest.mark.timeout(300)
def test_the_sweep_writes_its_report_and_saves_messages(tmp_path):
    assert broadcast_threshold.main(["--out", str(tmp_path), "--duration-s", "7"]) == 0
    for name in ("broadcast_sweep.csv", "broadcast_sweep.png", "README.md"):
        assert (tmp_path / name).is_file(), name
    df = pd.read_csv(tmp_path / "broadcast_sweep.csv")
    n_cells = 1 + 2 * len(broadcast_threshold.C0_M)
    assert len(df) == 3 * len(broadcast_threshold.MUS) * n_cells
    cont = df[df.communication == "continuous"]
    np.testing.assert_allclose(cont["broadcast_rate_1_s"], 1000.0, rtol=1e-3)     # one a sample (1 ms)
    ev = df[(df.communication == "event") & (df.c1_m == 0)]
    for (alg, mu), g in ev.groupby(["algorithm", "mu"]):
        g = g.sort_values("c0_m")
        assert (g["broadcast_rate_1_s"] < 1000).all(), (alg, mu)
        assert g["broadcasts"].is_monotonic_decreasing, (alg, mu, list(g["broadcasts"]))   # a larger threshold sends less
        assert (g["min_inter_broadcast_s"] >= 0.001 - 1e-12).all()
    report = (tmp_path / "README.md").read_text()
    assert "largest threshold" in report and "broadcast_sweep.png" in report


def test_a_run_too_short_to_judge_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit):
        broadcast_threshold.main(["--out", str(tmp_path), "--duration-s", "4"])
    assert "judges the error after 5 s" in capsys.readouterr().err
