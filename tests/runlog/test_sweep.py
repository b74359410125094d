"""The sweep run folder's formats (runlog.sweep): row schemas, atomic parts, the manifest, reading back."""

import json

import numpy as np
import pandas as pd
import pytest

from etasmc_sitl import __version__
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog import sweep as rs
from etasmc_sitl.runlog.flight import SUMMARY_COLUMNS


def numerical_rows(algorithms=("proposed", "alg37"), scenarios=(1, 0), n=2):
    """Rows as a chunk makes them before tidying: any column order, plain Python types."""
    rows = []
    for s in scenarios:
        for a in algorithms:
            for f in range(n, 0, -1):
                rows.append({**{c: 0.5 for c in rs.PARAM_COLUMNS}, "scenario": s, "seed": 10 + s, "n_followers": n,
                             "edges": 2, "leader_links": 1, "extra_edges": -1, "events": 7, "follower": f,
                             "algorithm": a, "chunk": "n002-c00000",
                             **{c: 0.25 for c in rs.STAT_COLUMNS if c != "events"}})
    return pd.DataFrame(rows)


def test_the_numerical_schema_orders_types_and_sorts():
    out = rs.NUMERICAL_ROWS.tidy(numerical_rows().assign(extra="dropped"))
    assert list(out.columns) == list(rs.ROW_COLUMNS)
    assert {c for c in out.columns if out[c].dtype == np.int64} == {
        "scenario", "seed", "n_followers", "edges", "leader_links", "extra_edges", "follower", "events"}
    assert out["tau"].dtype == np.float64 and pd.api.types.is_string_dtype(out["algorithm"])
    # by scenario, then the algorithms in the order they first appear, then follower
    assert list(zip(out["scenario"], out["algorithm"], out["follower"]))[:4] == [
        (0, "proposed", 1), (0, "proposed", 2), (0, "alg37", 1), (0, "alg37", 2)]
    assert list(out.index) == list(range(len(out)))


def test_the_sitl_schema():
    assert rs.SITL_ROWS.columns == rs.SITL_ROW_COLUMNS
    assert rs.SITL_ROW_COLUMNS[:3] == ("chunk", "algorithm", "follower")
    assert rs.SITL_ROWS.boolean == ("completed",)
    # the statistics are the flight summary's (runlog.flight), follower by follower
    assert set(rs.SITL_STAT_COLUMNS) <= set(SUMMARY_COLUMNS)
    assert rs.MODES == ("numerical", "sitl") and rs.SCHEMAS["sitl"] is rs.SITL_ROWS


def test_parts_are_written_whole_and_read_back_in_the_manifests_order(tmp_path):
    (tmp_path / rs.ROWS).mkdir()
    a = rs.NUMERICAL_ROWS.tidy(numerical_rows(scenarios=(0,)).assign(chunk="n002-c00000"))
    b = rs.NUMERICAL_ROWS.tidy(numerical_rows(scenarios=(1,)).assign(chunk="n002-c00001"))
    for key, rows in (("n002-c00001", b), ("n002-c00000", a)):
        path = rs.write_part(tmp_path, key, rows)
        assert path == rs.part_path(tmp_path, key) == tmp_path / "rows" / f"part-{key}.parquet"
        assert rs.part_rows(path) == len(rows)
    assert sorted(p.name for p in (tmp_path / "rows").iterdir()) == ["part-n002-c00000.parquet",
                                                                     "part-n002-c00001.parquet"]   # no .tmp left
    manifest = rs.make_manifest(name="t", mode="numerical", fingerprint="f" * 64, algorithms=["alg37", "proposed"],
                                scenarios=2, seed=7, varied=["tau", "beta"],
                                chunks=[("n002-c00000", 2, (0,)), ("n002-c00001", 2, [1])])
    rs.write_manifest(tmp_path, manifest)
    back = rs.read_rows(tmp_path)
    assert back["algorithm"].tolist()[:4] == ["alg37", "alg37", "proposed", "proposed"]   # the manifest's order
    assert back["scenario"].tolist() == [0] * 4 + [1] * 4
    m = rs.read_manifest(tmp_path)
    assert m == json.loads((tmp_path / "manifest.json").read_text())
    assert (m["package_version"], m["varied"], m["chunks"][1]) == (
        __version__, ["beta", "tau"], {"key": "n002-c00001", "n_followers": 2, "indices": [1]})
    assert list(m) == ["name", "mode", "fingerprint", "package_version", "algorithms", "scenarios", "seed", "varied",
                       "chunks"]


def test_leftovers_of_an_interrupted_write_are_removed_and_never_read(tmp_path):
    (tmp_path / rs.ROWS).mkdir()
    rs.write_part(tmp_path, "n002-c00000", rs.NUMERICAL_ROWS.tidy(numerical_rows()))
    tmp = tmp_path / "rows" / ".part-n002-c00001.parquet.tmp"
    tmp.write_bytes(b"half a file")
    assert len(rs.read_rows(tmp_path)) == 8                       # parquet discovery skips dot files
    assert rs.remove_leftovers(tmp_path) == [tmp] and not tmp.exists()
    broken = tmp_path / "rows" / "part-n002-c00009.parquet"
    broken.write_bytes(b"not parquet")
    with pytest.raises(Exception):  # noqa: B017 - pyarrow's own error: the caller recomputes the chunk
        rs.part_rows(broken)


def test_a_failed_sitl_part(tmp_path):
    (tmp_path / rs.ROWS).mkdir()
    ok = pd.DataFrame({"completed": [True, True]})
    bad = pd.DataFrame({"completed": [True, False]})
    assert not rs.part_failed(rs.write_part(tmp_path, "s00000", ok))
    assert rs.part_failed(rs.write_part(tmp_path, "s00001", bad))


def test_reading_folders_that_are_not_sweeps(tmp_path):
    with pytest.raises(ConfigError, match=r"not a sweep run folder \(no manifest.json\)"):
        rs.read_manifest(tmp_path)
    with pytest.raises(ConfigError, match=r"no finished chunks \(expected .*rows/part-\*.parquet\)"):
        rs.read_rows(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"name": "old", "algorithms": ["proposed"]}))
    assert rs.read_manifest(tmp_path)["mode"] == "numerical"     # folders written before "mode" existed
    with pytest.raises(ConfigError, match="mode = 'hardware': accepted values are 'numerical', 'sitl'"):
        rs.make_manifest(name="x", mode="hardware", fingerprint="", algorithms=[], scenarios=0, seed=0, varied=[],
                         chunks=[])


def test_the_default_run_folder_of_a_study():
    assert rs.default_run_dir("robustness").as_posix() == "runs/sweep-robustness"
