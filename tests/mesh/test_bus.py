"""The middleware between decentralized followers: real Zenoh sessions on loopback, in one event loop."""

from __future__ import annotations

import asyncio
import dataclasses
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


# ---------------------------------------------------------------------- lockstep (a stepped mesh)
class _Steps:
    """A participant's clock for a stepped mesh: vehicle time `t`, the loop's clock `base` + t."""

    def __init__(self, loop: asyncio.AbstractEventLoop, t: float = 1.0) -> None:
        self.t = t
        self.base = loop.time() - t

    def begin(self, mesh: Mesh) -> None:
        mesh.begin_steps(lambda: self.t, lambda v: self.base + v)


def _states(f: int, n: int) -> list[bytes]:
    return [msg.State(f, k, msg.now_ns(), 0.1 * k, (float(k), 0.0, 0.0)).pack() for k in range(1, n + 1)]


async def _held(mesh: Mesh, key: str, n: int) -> None:
    await _until(lambda: len(mesh._held.get(key, {})) >= n)


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_a_stepped_mesh_holds_each_message_until_the_stop_that_counts_it_then_releases_it_in_vehicle_time():
    """Lockstep: nothing is sent before the steps begin; what arrives is held (the handler does not see it however
    long it waits) until `take` names it; then each message reaches its handler at its publication's vehicle time
    plus its latency, in publication order, with the loop's clock as arrival; a count that never comes is given
    up after the timeout and said."""
    gs, a, b = _endpoints(3)
    async with Mesh("s1", gs, name="ground", stepped=True) as ground, \
            Mesh("s1", a, [gs], name="f1", stepped=True) as f1, \
            Mesh("s1", b, [gs], name="f2", stepped=True, impairment=Impairment(latency_s=0.05, seed=2)) as f2:
        names = ["ground", "f1", "f2"]
        await asyncio.gather(*(m.meet(names, 20.0) for m in (ground, f1, f2)))
        got: list[tuple[str, int, float]] = []
        f2.subscribe("state", lambda s, p, t: got.append(("state", msg.State.unpack(p).seq, t)))
        f2.subscribe("leader", lambda s, p, t: got.append(("leader", msg.Leader.unpack(p).seq, t)))
        f1.publish("state", _states(1, 1)[0], "1")             # before its steps: not sent at all
        assert f1.held_back == 1 and f1.published == {}

        loop = asyncio.get_running_loop()
        clocks = {m.name: _Steps(loop) for m in (ground, f1, f2)}
        for m in (ground, f1, f2):
            clocks[m.name].begin(m)
        for p in _states(1, 3):
            f1.publish("state", p, "1")
        clocks["ground"].t = 1.02
        ground.publish("leader", msg.Leader(7, msg.now_ns(), 0.0, (0.0,) * 3, (0.0,) * 3).pack())
        assert f1.published == {"state/1": 3} and ground.published == {"leader": 1}
        await _held(f2, "state/1", 3)
        await _held(f2, "leader", 1)
        await asyncio.sleep(0.2)
        assert got == []                                       # held: the stop has not counted them

        lost = f2.take({"state/1": 2, "leader": 1}, 5.0)       # the third state was published after the tick
        assert lost == {}
        await _until(lambda: len(got) == 3)
        base = clocks["f2"].base
        assert [(k, s) for k, s, _ in got] == [("state", 1), ("state", 2), ("leader", 7)]
        # released at publication time + 50 ms on the loop's clock (the timer's own lateness aside)
        assert got[0][2] >= base + 1.0 + 0.05 - 1e-9 and got[2][2] >= base + 1.02 + 0.05 - 1e-9
        assert f2.take({"state/1": 4}, 0.3) == {"state/1": 1}  # never published: given up, said
        await _until(lambda: len(got) == 4)                    # ... and the one that was there released
        assert got[3][:2] == ("state", 3)


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_a_stepped_meshs_losses_are_keyed_by_sender_and_number_not_by_arrival_order():
    """Two followers with the same lossy link seed lose the same states of a sender, whatever else of that sender
    they listen to (one its statuses too, the other not), whatever reached them first and in what batches the
    stops took them (lockstep's keyed draws: a running sequence of draws per link would differ)."""
    gs, a, b, c = _endpoints(4)
    imp = Impairment(loss=0.3, seed=5)
    async with Mesh("s2", gs, name="ground", stepped=True) as ground, \
            Mesh("s2", a, [gs], name="f1", stepped=True) as f1, \
            Mesh("s2", b, [gs], name="f2", stepped=True, impairment=imp) as f2, \
            Mesh("s2", c, [gs], name="f3", stepped=True, impairment=dataclasses.replace(imp)) as f3:
        names = ["ground", "f1", "f2", "f3"]
        await asyncio.gather(*(m.meet(names, 20.0) for m in (ground, f1, f2, f3)))
        heard: dict[str, list[int]] = {"f2": [], "f3": []}
        for m in (f2, f3):
            m.subscribe("state", lambda s, p, t, name=m.name: heard[name].append(msg.State.unpack(p).seq))
            m.subscribe("leader", lambda s, p, t: None)
        f2.subscribe("status", lambda s, p, t: None)
        loop = asyncio.get_running_loop()
        for m in (ground, f1, f2, f3):
            _Steps(loop).begin(m)
        for p in _states(1, 60):
            f1.publish("state", p, "1")
            f1.publish("status", b"s", "1")
        ground.publish("leader", msg.Leader(1, msg.now_ns(), 0.0, (0.0,) * 3, (0.0,) * 3).pack())
        for m in (f2, f3):
            await _held(m, "state/1", 60)
        # f2 takes them in one stop; f3 in three, the leader's message first
        assert f2.take({"state/1": 60, "status/1": 60, "leader": 1}, 5.0) == {}
        for n in (0, 20, 60):
            assert f3.take({"leader": 1, "state/1": n, "status/1": n}, 5.0) == {}
        await _until(lambda: len(heard["f2"]) + f2.dropped["state"] == 60 and
                     len(heard["f3"]) + f3.dropped["state"] == 60)
        assert heard["f2"] == heard["f3"]
        assert 5 < f2.dropped["state"] < 35
