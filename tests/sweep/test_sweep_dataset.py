"""The run folder while a sweep writes it (sweep.dataset). Resuming: a study stopped after some chunks (by a chunk
limit, by a failing chunk, by SIGKILL) leaves every finished part readable; a rerun computes only the missing
chunks and leaves the finished parts untouched; a folder of another study is refused."""

import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pyarrow.parquet as pq
import pytest
from sweep_helpers import TINY, rows_in_process, write_study

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog.sweep import read_manifest, read_rows
from etasmc_sitl.sweep.execute import run_chunk
from etasmc_sitl.sweep.runner import run_sweep
from etasmc_sitl.sweep.study import load_study


def parts(run):
    return {p.name: (p.stat().st_mtime_ns, p.stat().st_ino) for p in sorted((run / "rows").glob("part-*.parquet"))}


class Counting:
    """run_chunk, recording which chunks it was asked for."""

    def __init__(self, fail_after=None):
        self.keys, self.fail_after = [], fail_after

    def __call__(self, study, chunk, run_dir):
        if self.fail_after is not None and len(self.keys) >= self.fail_after:
            raise RuntimeError(f"simulated crash in chunk {chunk.key}")
        self.keys.append(chunk.key)
        return run_chunk(study, chunk, run_dir)


def test_a_run_stopped_after_two_chunks_resumes_without_recomputing_them(tiny_study, tmp_path):
    study, raw = tiny_study
    run = tmp_path / "run"
    chunks = [c.key for c in study.plan()]
    first = Counting()
    o1 = run_sweep(study, raw, run, in_process=True, max_chunks=2, progress=False, chunk_fn=first)
    assert first.keys == chunks[:2] and o1.computed == chunks[:2] and o1.remaining == chunks[2:]
    before = parts(run)
    assert sorted(before) == sorted(f"part-{k}.parquet" for k in chunks[:2])
    assert read_rows(run)["chunk"].unique().tolist() == chunks[:2]        # readable as a dataset already
    time.sleep(0.01)

    second = Counting()
    o2 = run_sweep(study, raw, run, in_process=True, progress=False, chunk_fn=second)
    assert second.keys == chunks[2:] and o2.skipped == chunks[:2] and o2.complete
    after = parts(run)
    assert {k: after[k] for k in before} == before                        # same files: same mtime, same inode
    pd.testing.assert_frame_equal(read_rows(run), rows_in_process(study), check_exact=True)

    third = Counting()
    o3 = run_sweep(study, raw, run, in_process=True, progress=False, chunk_fn=third)
    assert third.keys == [] and o3.skipped == chunks and parts(run) == after


def test_a_failing_chunk_leaves_the_finished_parts_readable_and_a_rerun_completes(tiny_study, tmp_path):
    study, raw = tiny_study
    run = tmp_path / "run"
    with pytest.raises(RuntimeError, match="simulated crash"):
        run_sweep(study, raw, run, in_process=True, progress=False, chunk_fn=Counting(fail_after=3))
    done = parts(run)
    assert len(done) == 3 and not list((run / "rows").glob(".*"))
    for name in done:
        pq.read_table(run / "rows" / name)
    rest = Counting()
    run_sweep(study, raw, run, in_process=True, progress=False, chunk_fn=rest)
    assert len(rest.keys) == len(study.plan()) - 3
    assert {k: parts(run)[k] for k in done} == done


def test_a_truncated_part_and_a_leftover_temporary_file_are_recomputed_and_removed(tiny_study, tmp_path):
    study, raw = tiny_study
    run = tmp_path / "run"
    run_sweep(study, raw, run, in_process=True, max_chunks=2, progress=False)
    names = sorted(parts(run))
    broken = run / "rows" / names[0]
    broken.write_bytes(broken.read_bytes()[:100])
    leftover = run / "rows" / ".part-n005-c00001.parquet.tmp"
    leftover.write_bytes(b"half a file")
    again = Counting()
    run_sweep(study, raw, run, in_process=True, progress=False, chunk_fn=again)
    chunks = [c.key for c in study.plan()]
    assert again.keys == [chunks[0]] + chunks[2:] and not leftover.exists()
    pd.testing.assert_frame_equal(read_rows(run), rows_in_process(study), check_exact=True)


def test_an_out_folder_of_another_study_is_refused(tiny_study, tmp_path):
    study, raw = tiny_study
    run = tmp_path / "run"
    run_sweep(study, raw, run, in_process=True, max_chunks=1, progress=False)
    other, other_raw = load_study(write_study(tmp_path, TINY.replace("seed = 7", "seed = 8"), "other.toml"))
    with pytest.raises(ConfigError, match=r"--out .*run: this folder holds a different study \('tiny'"):
        run_sweep(other, other_raw, run, in_process=True, progress=False)
    assert read_manifest(run)["name"] == "tiny"                             # the folder was left as it was
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("x")
    with pytest.raises(ConfigError, match="is not empty and holds no sweep"):
        run_sweep(study, raw, tmp_path / "junk", in_process=True, progress=False)


@pytest.mark.timeout(120)
def test_a_killed_run_leaves_whole_parts_and_the_rerun_only_adds_the_missing_ones(tmp_path):
    # 16 one-scenario chunks of 8 s each: long enough to kill the process between chunks
    text = TINY.replace("scenarios = 12", "scenarios = 16").replace("chunk_size = 3", "chunk_size = 1") \
               .replace("duration_s = 2.0", "duration_s = 8.0")
    path = write_study(tmp_path, text)
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "etasmc_sitl.cli", "sweep", str(path), "--in-process", "--out", str(run),
           "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while len(parts(run) if (run / "rows").exists() else {}) < 3:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no chunk finished within 60 s"
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
        proc.stderr.close()
    killed = parts(run)
    assert 3 <= len(killed) < 16, "the run finished before it was killed"
    for name in killed:
        assert pq.read_metadata(run / "rows" / name).num_rows > 0       # every part on disk is whole

    study, raw = load_study(path)
    rest = Counting()
    run_sweep(study, raw, run, in_process=True, progress=False, chunk_fn=rest)
    assert len(rest.keys) == 16 - len(killed)
    assert {k: parts(run)[k] for k in killed} == killed
    assert read_rows(run)["scenario"].nunique() == 16


def test_a_new_folder_holds_the_study_its_base_and_the_manifest(tiny_study, tmp_path):
    study, raw = tiny_study
    run = tmp_path / "run"
    run_sweep(study, raw, run, in_process=True, max_chunks=0, progress=False)
    assert sorted(p.name for p in run.iterdir()) == ["base_scenario.toml", "manifest.json", "rows", "study.toml"]
    assert (run / "study.toml").read_text().startswith(
        "# study 'tiny' as given to etasmc-sitl sweep (base resolved to base_scenario.toml)")
    assert (run / "base_scenario.toml").read_text() == study.scenario.to_toml()
    m = read_manifest(run)
    assert (m["mode"], m["scenarios"], m["seed"], m["algorithms"]) == ("numerical", 12, 7, ["proposed", "alg37"])
    assert m["fingerprint"] == study.fingerprint(raw) and m["varied"] == study.varied()
    assert [(c["key"], c["n_followers"], tuple(c["indices"])) for c in m["chunks"]] == \
        [(c.key, c.n_followers, c.indices) for c in study.plan()]
