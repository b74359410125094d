"""Middleware between the followers' on-board computers (issue 14, item 3, the choice): Eclipse Zenoh against
Cyclone DDS (the DDS behind ROS 2), one follower's state message from one process to another on loopback.
Prints its figures and writes benchmarks/results/mesh.json.

Each run starts a publisher in a child process (as another follower's computer would be) and subscribes in this
one; the publisher sends --messages state messages at --rate-hz (a follower's state: its id, a sequence number,
its send time, xt and its velocity, 66 bytes of payload), each stamped with time.monotonic_ns() when sent; the
subscriber takes the same clock on arrival (one CLOCK_MONOTONIC for every process of a machine). Per
middleware and repeat: latency median, p95, p99 and max (microseconds), messages lost, and the import and
session set-up time; medians over --repeat runs. Both run without multicast discovery (a Wi-Fi network drops
or rate-limits multicast): Zenoh in peer mode, the subscriber listening on a loopback TCP port the publisher
connects to; Cyclone DDS on the loopback interface with unicast discovery to 127.0.0.1.

Run: .venv/bin/pip install -e '.[mesh]'        (eclipse-zenoh and cyclonedds, pinned in pyproject.toml)
     .venv/bin/python benchmarks/mesh.py [--messages 2000] [--rate-hz 200] [--repeat 3] [--middleware zenoh,dds]
"""

import argparse            # no `from __future__ import annotations`: cyclonedds reads the IDL type's annotations
import json
import os
import platform
import socket
import statistics
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STATE = struct.Struct("<HIq6d")          # follower, seq, sent monotonic ns, xt (3), velocity (3): 66 bytes
READY_TIMEOUT_S = 20.0

DDS_CONFIG = """<CycloneDDS><Domain id="any"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>
<AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address="127.0.0.1"/></Peers>
<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>20</MaxAutoParticipantIndex></Discovery>
</Domain></CycloneDDS>"""


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ------------------------------------------------------------------ zenoh
def _zenoh_session(listen: str | None = None, connect: str | None = None):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps([connect]))
    return zenoh.open(conf)


def zenoh_publisher(endpoint: str, n: int, rate_hz: float) -> None:
    session = _zenoh_session(connect=endpoint)
    pub = session.declare_publisher("etasmc/state/2")
    deadline = time.monotonic() + READY_TIMEOUT_S
    while not pub.matching_status.matching:
        if time.monotonic() > deadline:
            raise SystemExit(f"zenoh publisher: no subscriber matched on {endpoint} within {READY_TIMEOUT_S} s")
        time.sleep(0.01)
    _send_all(lambda b: pub.put(b), n, rate_hz)
    time.sleep(0.5)           # let the last ones leave before the session closes
    session.close()


# ------------------------------------------------------------------ cyclone dds
def _dds_types():
    from dataclasses import dataclass

    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl import types as t

    @dataclass
    class FollowerState(IdlStruct, typename="etasmc.FollowerState"):     # the same fields as STATE
        follower: t.uint16
        seq: t.uint32
        sent_ns: t.int64
        xt: t.array[t.float64, 3]
        vel: t.array[t.float64, 3]

    return FollowerState


def dds_publisher(n: int, rate_hz: float) -> None:
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    state_type = _dds_types()
    dp = DomainParticipant(0)
    writer = DataWriter(dp, Topic(dp, "etasmc_state", state_type))
    deadline = time.monotonic() + READY_TIMEOUT_S
    while not writer.get_matched_subscriptions():
        if time.monotonic() > deadline:
            raise SystemExit(f"dds publisher: no reader matched within {READY_TIMEOUT_S} s")
        time.sleep(0.01)
    _send_all(lambda b: writer.write(_dds_sample(state_type, b)), n, rate_hz)
    time.sleep(0.5)


def _dds_sample(state_type, packed: bytes):
    f, seq, sent, *v = STATE.unpack(packed)
    return state_type(follower=f, seq=seq, sent_ns=sent, xt=v[:3], vel=v[3:])


def _send_all(send, n: int, rate_hz: float) -> None:
    period_ns = int(1e9 / rate_hz)
    t0 = time.monotonic_ns()
    for seq in range(n):
        due = t0 + seq * period_ns
        while (now := time.monotonic_ns()) < due:
            time.sleep(max(0.0, (due - now) * 1e-9 - 0.0002))
        send(STATE.pack(2, seq, time.monotonic_ns(), 0.1, -0.2, 0.05, 0.3, 0.0, -0.1))


# ------------------------------------------------------------------ one run
def run_once(middleware: str, n: int, rate_hz: float) -> dict:
    arrivals: list[tuple[int, int]] = []
    lock = threading.Lock()

    def got(seq: int, sent: int) -> None:
        now = time.monotonic_ns()
        with lock:
            arrivals.append((seq, now - sent))

    def got_bytes(payload: bytes) -> None:
        _, seq, sent, *_ = STATE.unpack(payload)
        got(seq, sent)

    t_setup = time.perf_counter()
    env = dict(os.environ)
    if middleware == "zenoh":
        endpoint = f"tcp/127.0.0.1:{_free_tcp_port()}"
        session = _zenoh_session(listen=endpoint)
        sub = session.declare_subscriber("etasmc/state/*", lambda s: got_bytes(s.payload.to_bytes()))
        args = ["zenoh", endpoint]
    else:
        os.environ["CYCLONEDDS_URI"] = env["CYCLONEDDS_URI"] = DDS_CONFIG
        from cyclonedds.core import Listener
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        state_type = _dds_types()
        dp = DomainParticipant(0)

        def on_data(reader) -> None:
            for s in reader.take(N=64):
                if isinstance(s, state_type):          # not the writer's disposal at its end (InvalidSample)
                    got(s.seq, s.sent_ns)

        reader = DataReader(dp, Topic(dp, "etasmc_state", state_type), listener=Listener(on_data_available=on_data))
        args = ["dds"]
    setup_s = time.perf_counter() - t_setup
    child = subprocess.run([sys.executable, __file__, "--publish", *args, "--messages", str(n), "--rate-hz",
                            str(rate_hz)], env=env, capture_output=True, text=True, timeout=120 + n / rate_hz)
    if child.returncode != 0:
        raise SystemExit(f"{middleware} publisher failed ({child.returncode}): {child.stderr.strip()[-800:]}")
    deadline = time.monotonic() + 2.0
    while len(arrivals) < n and time.monotonic() < deadline:
        time.sleep(0.01)
    if middleware == "zenoh":
        sub.undeclare()
        session.close()
    else:
        del reader, dp
    with lock:
        lat_us = np.array([d for _, d in arrivals], float) / 1e3
        seqs = {s for s, _ in arrivals}
    return {"middleware": middleware, "messages": n, "received": len(seqs), "lost": n - len(seqs),
            "latency_us_median": float(np.median(lat_us)), "latency_us_p95": float(np.percentile(lat_us, 95)),
            "latency_us_p99": float(np.percentile(lat_us, 99)), "latency_us_max": float(lat_us.max()),
            "setup_s": setup_s, "payload_bytes": STATE.size}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--publish", nargs="+", help=argparse.SUPPRESS)        # the child's role
    ap.add_argument("--messages", type=int, default=2000)
    ap.add_argument("--rate-hz", type=float, default=200.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--middleware", default="zenoh,dds")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()
    if args.publish:
        if args.publish[0] == "zenoh":
            zenoh_publisher(args.publish[1], args.messages, args.rate_hz)
        else:
            dds_publisher(args.messages, args.rate_hz)
        return 0
    runs = []
    for middleware in args.middleware.split(","):
        for k in range(args.repeat):
            r = run_once(middleware, args.messages, args.rate_hz)
            runs.append(r)
            print(f"{middleware:>6} run {k + 1}: latency median {r['latency_us_median']:.0f} us, p95 "
                  f"{r['latency_us_p95']:.0f} us, p99 {r['latency_us_p99']:.0f} us, max {r['latency_us_max']:.0f} us; "
                  f"{r['lost']} of {r['messages']} lost; set-up {r['setup_s']:.2f} s", flush=True)
    table = []
    for middleware in args.middleware.split(","):
        mine = [r for r in runs if r["middleware"] == middleware]
        table.append({"middleware": middleware, "runs": len(mine),
                      **{k: statistics.median(r[k] for r in mine) for k in
                         ("latency_us_median", "latency_us_p95", "latency_us_p99", "latency_us_max", "lost",
                          "setup_s")}})
    for row in table:
        print(f"median of {row['runs']}: {row['middleware']}: latency median {row['latency_us_median']:.0f} us, "
              f"p95 {row['latency_us_p95']:.0f} us, p99 {row['latency_us_p99']:.0f} us; lost {row['lost']:g}")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "mesh.json"
    path.write_text(json.dumps({"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                            "load_1min": os.getloadavg()[0]},
                                "messages": args.messages, "rate_hz": args.rate_hz, "table": table, "runs": runs},
                               indent=2))
    print(f"written {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
