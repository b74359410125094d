"""Helpers for flight tests: edited missions, `fly` as a subprocess read line by line, the simulator's
child process, and waits on observable states (a file, a line, a process gone) under deadlines."""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import tomli_w

REPO = Path(__file__).resolve().parents[2]
MISSIONS = REPO / "missions"


def edited_mission(tmp_path: Path, edit: Callable[[dict], None], base: str = "paper_experiment_nowind",
                   name: str = "m.toml") -> Path:
    """A copy of a shipped mission with `edit(data)` applied (relative paths made absolute)."""
    data = tomllib.loads((MISSIONS / f"{base}.toml").read_text())
    if data.get("sim", {}).get("wind"):
        data["sim"]["wind"] = str((MISSIONS / data["sim"]["wind"]).resolve())
    edit(data)
    p = tmp_path / name
    p.write_text(tomli_w.dumps(data))
    return p


def long_form_up(data: dict, seconds: float = 600.0) -> None:
    """The leader hovers at its start this long: a flight that cannot end on its own while a test acts."""
    data["sequence"]["form_up_s"] = seconds


def wait_for(predicate: Callable[[], Any], timeout_s: float, what: str, poll_s: float = 0.1) -> Any:
    deadline = time.monotonic() + timeout_s
    while True:
        v = predicate()
        if v:
            return v
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)


def law_phase_started(out: Path) -> bool:
    """The law has ticked: its first records part is on disk."""
    d = out / "records.parquet"
    return d.exists() and any(d.glob("part-*.parquet"))


class FlyProcess:
    """`etasmc-sitl fly ...` in a subprocess, its stderr and stdout collected line by line."""

    def __init__(self, args: list[str], cwd: Path = REPO) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "etasmc_sitl.cli", "fly", *args], cwd=cwd,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.stderr: list[str] = []
        self.stdout: list[str] = []
        self._lines: queue.Queue[str] = queue.Queue()
        self._readers = [threading.Thread(target=self._read, args=(stream, keep), daemon=True)
                         for stream, keep in ((self.proc.stderr, self.stderr), (self.proc.stdout, self.stdout))]
        for t in self._readers:
            t.start()

    def _read(self, stream, keep: list[str]) -> None:
        for line in stream:
            keep.append(line)
            self._lines.put(line)

    def wait_line(self, text: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.stderr + self.stdout:
                if text in line:
                    return line
            left = deadline - time.monotonic()
            if left <= 0 or self.proc.poll() is not None and self._lines.empty():
                raise AssertionError(f"fly printed no line with {text!r}; stderr:\n{''.join(self.stderr[-30:])}"
                                     f"\nstdout:\n{''.join(self.stdout[-30:])}")
            try:
                self._lines.get(timeout=min(left, 0.5))
            except queue.Empty:
                pass

    def wait_until(self, predicate: Callable[[], Any], timeout_s: float, what: str) -> Any:
        def check():
            if self.proc.poll() is not None:
                raise AssertionError(f"fly ended (code {self.proc.returncode}) before {what}:\n"
                                     + "".join(self.stderr[-30:]) + "".join(self.stdout[-30:]))
            return predicate()
        return wait_for(check, timeout_s, what)

    def finish(self, timeout_s: float = 120.0) -> int:
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        self._close()
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._close()

    def _close(self) -> None:
        for t in self._readers:          # they end at the pipes' EOF, after the last line
            t.join(timeout=10)
        for stream in (self.proc.stdout, self.proc.stderr):
            if not stream.closed:
                stream.close()

    @property
    def err(self) -> str:
        return "".join(self.stderr)

    @property
    def out(self) -> str:
        return "".join(self.stdout)


def int_wire(value: int) -> float:
    """An INT32 parameter value as PARAM_SET carries it (PX4's bytewise encoding)."""
    from etasmc_sitl.shim.params import float_bytes_from_int

    return float_bytes_from_int(value)


def children(pid: int) -> list[int]:
    """The child processes of `pid`, from every thread's /proc entry; a thread that ended between the listing and
    the read (the ground station runs each MAVSDK call in a short-lived thread) had none to report."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError):
            continue
    return out


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:       # a zombie is gone for our purposes
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def outcomes(out: Path) -> list[dict]:
    return json.loads((out / "outcome.json").read_text())


def stop_record(out: Path, algorithm: str = "proposed") -> dict:
    return json.loads((out / f"sim-{algorithm}.json").read_text())


def fly_lockstep_at_speeds(mission, tmp_path: Path, speeds=(float("inf"), 3.0), check=None, decentralized=False):
    """The proposed law flown once per speed in lockstep (no ULogs, no tlog), each completed and never left for
    real time (`check(stop_record)` for more, or `check(stop_record, outcome_json)` decentralized); asserts the
    runs' events equal and their mean errors equal to the last bit, and returns the summaries (by follower)."""
    import json

    import numpy as np
    import pandas as pd

    from etasmc_sitl.fleet.sitl import fly_all

    outs = []
    for speed in speeds:
        out = tmp_path / f"run-{speed:g}"
        (o,) = fly_all(mission, ["proposed"], out, speed=speed, progress=False, logs=False, tlog=False,
                       decentralized=decentralized).outcomes
        assert o.completed, o.reason
        assert o.clock == "lockstep"
        stop = json.loads((out / "sim-proposed.json").read_text())
        assert stop["lockstep"]["left"]["reason"] == "ground left"          # never fell back to real time
        if check is not None:
            check(stop, *([json.loads((out / "outcome.json").read_text())[0]] if decentralized else []))
        outs.append(pd.read_csv(out / "summary.csv").set_index("follower").sort_index())
    first = outs[0]
    for other in outs[1:]:
        assert (first["events"] == other["events"]).all(), pd.concat([first["events"], other["events"]], axis=1)
        np.testing.assert_array_equal(first["mean_consensus_error_m"], other["mean_consensus_error_m"])
    return outs
