"""Blocks of UDP ports: two tasks on one machine never hold the same block; a locked or busy block is skipped;
a block is released on the way out; port errors are told from other failures."""

import fcntl
import socket

import pytest

from etasmc_sitl.errors import LinkError
from etasmc_sitl.ports import search_range
from etasmc_sitl.sweep.ports import is_port_error, lock_dir, reserve_port_block

# bases in this worker's own range, below the ephemeral ports (a fixed 41100 was once taken by another process's
# socket bound to port 0): B[1] .. B[6]
_LO = search_range()[0]
B = {k: _LO + 1000 + 100 * k for k in range(1, 7)}


def test_port_blocks_reserved_by_two_tasks_on_one_machine_differ():
    with reserve_port_block(3, candidates=[B[1], B[2]]) as a, reserve_port_block(3, candidates=[B[1], B[2]]) as b:
        assert (a, b) == (B[1], B[2])
        # a block locked by another process (here: another open file) is skipped
        with pytest.raises(LinkError, match="no free, unreserved block"), reserve_port_block(3, candidates=[B[1]]):
            pass
    with open(lock_dir() / f"{B[3]}.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with reserve_port_block(3, candidates=[B[3], B[4]]) as c:
            assert c == B[4]
    with reserve_port_block(3, candidates=[B[1]]) as again:        # released on the way out
        assert again == B[1]


def test_a_block_with_a_port_taken_is_skipped():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("0.0.0.0", B[5] + 41))                              # a vehicle port of base B[5] (+40 + 1)
        with reserve_port_block(3, candidates=[B[5], B[6]]) as base:
            assert base == B[6]


def test_port_errors(tmp_path):
    assert is_port_error(LinkError("UDP ports 30000..30002 (+40, +10) are not all free"), tmp_path)
    assert is_port_error(LinkError("no free block of UDP ports found for the simulator"), tmp_path)
    died = LinkError("the simulator exited (code 2) before it was ready")
    assert not is_port_error(died, tmp_path)
    (tmp_path / "sim-alg37.log").write_text("LinkError: vehicle 1: cannot bind UDP 127.0.0.1:30041: in use\n")
    assert is_port_error(died, tmp_path)
    assert not is_port_error(RuntimeError("the simulator caught fire"), tmp_path)
