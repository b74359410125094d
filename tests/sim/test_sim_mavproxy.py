"""MAVProxy, a third client independent of MAVSDK and of our own pymavlink code, against `etasmc-sitl sim`:
it finds the vehicle by its heartbeat, fetches and shows a parameter, sets PX4 modes and arms.

MAVProxy is installed by the Makefile without its GUI and map dependencies (opencv, vtk: `pip install --no-deps`);
its console needs only pymavlink and pyserial. Its `mode` command mishandles PX4's (main, sub) mode tuples in this
version, so modes are set the way PX4's own docs show for MAVProxy: `long DO_SET_MODE 1 <main> <sub>`.

Its `ftp` module is loaded too: MAVProxy then first asks for the parameters over MAVLink FTP
(`@PARAM/param.pck`), which the vehicle serves as PX4 does (issue 24: until then it NAKed it and MAVProxy
fell back to the PARAM protocol), so MAVProxy gets them all in one file, without an FTP time-out.
"""

from __future__ import annotations

import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from sim_harness import running_sim

MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))


@pytest.mark.timeout(90)
def test_mavproxy_reads_heartbeat_and_params_sets_mode_and_arms(tmp_path):
    assert MAVPROXY, "mavproxy.py is not installed in this environment (the Makefile installs it)"
    with running_sim(1, "--speed", "1") as sim:
        proc = subprocess.Popen(
            [MAVPROXY, f"--master=udpin:0.0.0.0:{sim.port(0)}", "--default-modules=param,arm,cmdlong,ftp",
             f"--state-basedir={tmp_path}", "--target-system=1"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
        lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
        seen: list[str] = []

        def expect(text: str, timeout_s: float = 15.0) -> None:
            deadline = time.monotonic() + timeout_s
            while not any(text in line for line in seen):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"MAVProxy did not print {text!r} within {timeout_s} s; it printed:\n"
                                         + "".join(seen[-40:]))
                try:
                    seen.append(lines.get(timeout=left))
                except queue.Empty:
                    pass

        def send(command: str) -> None:
            proc.stdin.write(command + "\n")
            proc.stdin.flush()

        try:
            expect("Detected vehicle 1:1")                 # the heartbeat
            expect("Received ")                             # the parameter list
            received = next(line for line in seen if "Received " in line)
            assert "parameters" in received and "(ftp)" in received, received       # @PARAM/param.pck
            assert not any("FTP: request timed out" in line for line in seen), "".join(seen)   # FTP answered
            send("param show MIS_TAKEOFF_ALT")
            expect("MIS_TAKEOFF_ALT")
            send("long DO_SET_MODE 1 4 6")                  # PX4 AUTO.LAND
            expect("Mode LAND")
            send("long DO_SET_MODE 1 4 3")                  # PX4 AUTO.LOITER (Hold)
            expect("Mode LOITER")
            send("arm throttle")
            expect("COMPONENT_ARM_DISARM: ACCEPTED")
            expect("ARMED")
        finally:
            proc.kill()          # MAVProxy's console does not leave on SIGTERM
            proc.wait(timeout=10)
            proc.stdin.close()
            proc.stdout.close()
