"""The simulator's share of lockstep's middleware (sim/pacing.Lockstep): what each participant published is
counted from its grants, and a participant the others published something for is stopped after the next tick and
told their counts as they stood before it. Real UDP sockets on loopback; no vehicle, no flight."""

from __future__ import annotations

import socket
import time

import pytest

from etasmc_sitl import lockstep
from etasmc_sitl.sim.pacing import Lockstep


class _Peer:
    def __init__(self, ls: Lockstep, name: str) -> None:
        self.name, self.ls = name, ls
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)

    def send(self, **msg) -> None:
        self.sock.sendto(lockstep.encode({"name": self.name, **msg}), ("127.0.0.1", self.ls.port))

    def at(self) -> dict:
        while True:
            msg = lockstep.decode(self.sock.recv(65535))
            if msg["op"] == "at":
                return msg


def _receive(ls: Lockstep, n: int, t_s: float, until=lambda: True) -> list:
    """The simulator's side reads until it has `n` grants and `until()` holds (observable states, 5 s at most)."""
    grants, deadline = [], time.monotonic() + 5.0
    while time.monotonic() < deadline:
        grants += ls.receive(t_s, time.monotonic())
        if len(grants) >= n and until():
            break
        time.sleep(0.002)
    return grants


@pytest.fixture
def two():
    ls = Lockstep(2)
    a, b = _Peer(ls, "f1"), _Peer(ls, "f2")
    for p in (a, b):
        p.send(op="join", ports=[])
    _receive(ls, 0, 0.0, ls.ready)
    assert ls.ready()
    for p in (a, b):
        assert "mesh" not in p.at()                   # nothing published yet: no counts at all
    yield ls, a, b
    ls.close()
    for p in (a, b):
        p.sock.close()


def test_a_publication_stops_the_others_after_the_next_tick_with_the_counts_before_it(two):
    ls, a, b = two
    a.send(op="grant", until_s=1.0, published={"state/1": 2, "status/1": 1})
    b.send(op="grant", until_s=1.0, published={})
    assert len(_receive(ls, 2, 0.0)) == 2
    pa, pb = ls.participants["f1"], ls.participants["f2"]
    assert not ls.mesh_news(pb)                      # not before the tick: the counts are taken when it starts
    ls.snap_mesh()                                   # the tick 0 -> 0.004 starts
    assert ls.mesh_news(pb) and not ls.mesh_news(pa)   # its own publications are no news to f1
    ls.notify(pb, 0.004, {}, [])
    assert b.at()["mesh"] == {"state/1": 2, "status/1": 1}
    assert not ls.mesh_news(pb)                      # told: no news until f1 publishes more
    a.send(op="grant", until_s=1.0, published={"state/1": 3, "status/1": 1})
    _receive(ls, 1, 0.004)
    assert not ls.mesh_news(pb)
    ls.snap_mesh()
    assert ls.mesh_news(pb)
    ls.notify(pa, 0.008, {}, [])
    assert a.at()["mesh"] == {}                      # f2 published nothing


def test_what_a_participant_that_left_had_published_still_counts(two):
    ls, a, b = two
    a.send(op="grant", until_s=1.0, published={"state/1": 4})
    _receive(ls, 1, 0.0)
    a.send(op="leave", published={"state/1": 5, "status/1": 2})   # its last ones, after its last grant
    _receive(ls, 0, 0.0, lambda: "f1" not in ls.participants)
    assert "f1" not in ls.participants and ls.active        # f2 still flies
    ls.snap_mesh()
    pb = ls.participants["f2"]
    assert ls.mesh_news(pb)
    ls.notify(pb, 0.004, {}, [])
    assert b.at()["mesh"] == {"state/1": 5, "status/1": 2}


def test_counts_that_are_not_counts_are_ignored(two):
    ls, a, _b = two
    a.send(op="grant", until_s=1.0, published={"state/1": -1, "status/1": "x", "leader": 3})
    _receive(ls, 1, 0.0)
    assert ls.participants["f1"].published == {"leader": 3}
