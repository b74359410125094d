"""The middleware between decentralized followers: real Zenoh sessions on loopback, in one event loop."""

from __future__ import annotations

import asyncio
import socket

import pytest

from etasmc_sitl.mesh import messages as msg
from etasmc_sitl.impairment import Impairment
from etasmc_sitl.mesh.bus import Mesh


def _endpoints(n: int) -> list[str]:
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [f"tcp/127.0.0.1:{s.getsockname()[1]}" for s in socks]
    finally:
        for s in socks:
            s.close()


async def _until(predicate, timeout_s: float = 10.0) -> None:
    async with asyncio.timeout(timeout_s):
        while not predicate():
            await asyncio.sleep(0.01)


def test_the_messages_pack_to_their_stated_sizes_and_back():
    s = msg.State(2, 7, 123456789, 1.25, (0.1, -0.2, 0.3))
    assert len(s.pack()) == msg.STATE.size == 46
    assert msg.State.unpack(s.pack()) == s
    lead = msg.Leader(9, 5, 3.5, (1.0, 2.0, 0.5), (2.0, 0.0, 0.0))
    assert len(lead.pack()) == msg.LEADER.size == 68
    assert msg.Leader.unpack(lead.pack()) == lead
    st = msg.Status(3, 4, 5, 2.5, "law", "OFFBOARD", True, True, 17, 9)
    assert len(st.pack()) == msg.STATUS.size == 33
    assert msg.Status.unpack(st.pack()) == st
    odd = msg.Status.unpack(msg.Status(3, 4, 5, float("nan"), "new phase", "NEW_MODE", False, True, 0, 0).pack())
    assert (odd.phase, odd.mode, odd.armed, odd.in_air, odd.as_dict()["t_s"]) == ("UNKNOWN", "UNKNOWN", False, True,
                                                                                  None)
    assert msg.unpack_json(msg.pack_json({"command": "go"})) == {"command": "go"}
    with pytest.raises(ValueError):
        msg.unpack_json(b"[1, 2]")


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_peers_that_only_know_the_ground_station_reach_each_other_and_never_hear_themselves():
    gs, a, b = _endpoints(3)
    async with Mesh("t1", gs) as ground, Mesh("t1", a, [gs]) as fa, Mesh("t1", b, [gs]) as fb, \
            Mesh("other", _endpoints(1)[0], [gs]) as stranger:
        got_a, got_b, got_stranger = [], [], []
        fa.subscribe("state", lambda suffix, p, t: got_a.append((suffix, msg.State.unpack(p))))
        fb.subscribe("state", lambda suffix, p, t: got_b.append((suffix, msg.State.unpack(p))))
        stranger.subscribe("state", lambda suffix, p, t: got_stranger.append(p))
        # gossip: the two followers, told only of the ground station, are connected to each other directly
        await _until(lambda: fb.zid in fa.peer_ids() and fa.zid in fb.peer_ids())
        assert ground.zid in fa.peer_ids() and ground.zid in fb.peer_ids()
        # the route is up once one message went through (a subscriber's declaration may arrive before it)
        probes = 0
        while not got_b:
            probes += 1
            fa.publish("state", msg.State(1, 10_000 + probes, msg.now_ns(), 0.0, (0.0, 0.0, 0.0)).pack(), "1")
            await asyncio.sleep(0.02)
        await asyncio.sleep(0.1)
        first = len(got_b)
        for k in range(20):
            fa.publish("state", msg.State(1, k, msg.now_ns(), 0.02 * k, (0.0, 0.0, 0.0)).pack(), "1")
        await _until(lambda: len(got_b) == first + 20)
        await asyncio.sleep(0.2)
        assert [s.seq for _, s in got_b[first:]] == list(range(20)) and {sfx for sfx, _ in got_b} == {"1"}
        assert got_a == [] and got_stranger == []          # not its own; another flight's keys never match
        assert fa.counts()["sent"]["state"] == {"messages": probes + 20, "bytes": (probes + 20) * msg.STATE.size}
        c = fb.counts()
        assert c["received"]["state"]["messages"] == first + 20 and c["state_latency_ms"]["n"] == first + 20
        assert ground.counts()["received"] == {}


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_the_impairment_drops_and_delays_every_message_into_a_peer_and_says_how_many():
    gs, a = _endpoints(2)
    imp = Impairment(loss=0.3, latency_s=0.02, jitter_s=0.005, seed=1)
    async with Mesh("t2", gs) as ground, Mesh("t2", a, [gs], impairment=imp) as f:
        got: list[tuple[msg.Leader, float]] = []
        f.subscribe("leader", lambda _s, p, t: got.append((msg.Leader.unpack(p), t)))
        await _until(lambda: ground.matched("leader") and f.peers() == 1)
        await asyncio.sleep(0.2)
        sent_at = {}
        for k in range(200):
            sent_at[k] = asyncio.get_running_loop().time()
            ground.publish("leader", msg.Leader(k, msg.now_ns(), 0.0, (0.0,) * 3, (0.0,) * 3).pack())
            await asyncio.sleep(0.001)
        await _until(lambda: len(got) + f.counts()["dropped"].get("leader", 0) == 200)
        dropped = f.counts()["dropped"]["leader"]
        assert 30 < dropped < 90                              # 30 % of 200, seeded
        seqs = [m.seq for m, _ in got]
        assert seqs == sorted(seqs)                           # never reordered
        assert all(t - sent_at[m.seq] >= 0.015 for m, t in got)   # 20 ms - 5 ms at least


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_a_malformed_message_is_dropped_and_counted_never_raised():
    gs, a = _endpoints(2)
    async with Mesh("t3", gs) as ground, Mesh("t3", a, [gs]) as f:
        got = []
        f.subscribe("state", lambda _s, p, t: got.append(msg.State.unpack(p)))
        await _until(lambda: ground.matched("state", "9"))
        ground.publish("state", b"\x00\x01", "9")            # too short for a state
        ground.publish("state", msg.State(9, 1, msg.now_ns(), 0.0, (1.0, 2.0, 3.0)).pack(), "9")
        await _until(lambda: len(got) == 1)
        assert f.counts()["dropped"] == {"state": 1}
