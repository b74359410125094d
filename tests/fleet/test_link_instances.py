"""How many MAVSDK instances a fleet's links get (`session.instances_for`): one per link up to MAX_INSTANCES (MAVSDK
4.1 broke on the 20th in one process: MAVLink 1 on its link, an abort at exit), shared beyond, and a mocap flight
that would need more refused with the reason."""

from __future__ import annotations

import pytest

from etasmc_sitl.fleet.link.session import MAX_INSTANCES, NotConnected, instances_for


def test_each_link_has_its_own_instance_up_to_the_limit():
    assert instances_for(3, mocap=True) == [0, 1, 2]
    assert instances_for(MAX_INSTANCES, mocap=False) == list(range(MAX_INSTANCES))


def test_a_larger_fleet_shares_the_instances_round_robin():
    serving = instances_for(25, mocap=False)
    assert len(serving) == 25 and max(serving) == MAX_INSTANCES - 1
    assert serving[:MAX_INSTANCES] == list(range(MAX_INSTANCES)) and serving[MAX_INSTANCES] == 0
    assert max(serving.count(k) for k in set(serving)) == 2


def test_a_mocap_flight_beyond_the_limit_is_refused_with_the_reason():
    with pytest.raises(NotConnected, match="each needs a MAVSDK instance of its own") as info:
        instances_for(MAX_INSTANCES + 1, mocap=True)
    assert info.value.refused
