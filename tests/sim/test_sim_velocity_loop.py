"""`etasmc-sitl sim --velocity-loop NAME`: the profile's values become every vehicle's initial parameters, read
back over MAVLink's PARAM protocol (what the ground station's preflight gate reads); --param wins for one."""

from __future__ import annotations

import struct

import pytest
from sim_harness import RawClient, running_sim

from etasmc_sitl.cli import main
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant import VELOCITY_LOOPS
from etasmc_sitl.plant.params import VELOCITY_LOOP_PARAMS
from etasmc_sitl.sim.config import initial_params

pytestmark = pytest.mark.timeout(90)


def _f32(x: float) -> float:
    """What a REAL32 PARAM_VALUE carries for x."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _read_params(vehicle_port: int, sysid: int, names) -> dict[str, float]:
    with RawClient(vehicle_port) as c:
        out = {}
        for name in names:
            for attempt in range(3):
                c.send(c.mav.param_request_read_encode(sysid, 1, name.encode(), -1))
                try:
                    msg = c.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 2.0,
                                     f"PARAM_VALUE {name}")
                except AssertionError:
                    if attempt == 2:
                        raise
                    continue
                assert msg.param_type == c.mavlink.MAV_PARAM_TYPE_REAL32
                out[name] = msg.param_value
                break
        return out


def test_initial_params_profile_then_explicit():
    p = dict(initial_params("qav250", "px4_default", (("MPC_XY_VEL_I_ACC", 0.5), ("COM_OF_LOSS_T", 2.0))))
    assert {n: p[n] for n in VELOCITY_LOOP_PARAMS} == dict(VELOCITY_LOOPS["px4_default"]) | {"MPC_XY_VEL_I_ACC": 0.5}
    assert p["COM_OF_LOSS_T"] == 2.0
    # no profile named: nothing added (the vehicles keep their defaults, the stiff profile)
    assert initial_params("qav250", None, (("COM_OF_LOSS_T", 2.0),)) == (("COM_OF_LOSS_T", 2.0),)
    # the kinematic stand-in has no velocity loop: only the position gains it has
    assert dict(initial_params("kinematic", "px4_default")) == {"MPC_XY_P": 0.95, "MPC_Z_P": 1.0}
    with pytest.raises(ConfigError, match=r"--velocity-loop = 'soft': accepted values are 'px4_default', 'stiff'"):
        initial_params("qav250", "soft")
    with pytest.raises(ConfigError, match="every parameter once"):
        initial_params("qav250", "stiff", (("MPC_XY_P", 1.0), ("MPC_XY_P", 2.0)))


def test_unknown_profile_exits_2_with_the_accepted_names(capsys):
    assert main(["sim", "--aircraft", "qav250", "--velocity-loop", "soft"]) == 2
    assert "--velocity-loop = 'soft': accepted values are 'px4_default', 'stiff'" in capsys.readouterr().err


@pytest.mark.parametrize("extra, expected", [
    ((), VELOCITY_LOOPS["stiff"]),                                        # no flag: the default profile
    (("--velocity-loop", "stiff"), VELOCITY_LOOPS["stiff"]),
    (("--velocity-loop", "px4_default"), VELOCITY_LOOPS["px4_default"]),
    (("--velocity-loop", "px4_default", "--param", "MPC_XY_VEL_I_ACC=0.5"),
     dict(VELOCITY_LOOPS["px4_default"]) | {"MPC_XY_VEL_I_ACC": 0.5}),
])
def test_param_value_reads_back_the_profile(extra, expected):
    with running_sim(2, *extra, aircraft="qav250") as sim:
        for instance in (0, 1):
            got = _read_params(sim.vehicle_port(instance), instance + 1, VELOCITY_LOOP_PARAMS)
            assert got == {n: _f32(v) for n, v in expected.items()}, f"instance {instance}"
        if extra:
            assert {n: sim.ready["params"][n] for n in VELOCITY_LOOP_PARAMS} == dict(expected)
