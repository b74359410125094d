"""Helpers for the flight logic's tests: a mission for the fake link, and one flight of it on the virtual clock."""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import tomli_w
from fake_link import FakeVehicle

from etasmc_sitl.fleet.flight import Flight
from etasmc_sitl.fleet.inputs import CentralInputs, Fleet
from etasmc_sitl.fleet.interrupts import Stopper
from etasmc_sitl.fleet.mission import Mission, load_mission
from etasmc_sitl.fleet.outcome import FlightOutcome
from etasmc_sitl.fleet.timebase import run_virtual
from etasmc_sitl.runlog.flight import FlightRecorder

REPO = Path(__file__).resolve().parents[2]


def logic_mission(tmp_path: Path, edit: Callable[[dict], None] | None = None, *, form_up_s: float = 2.0,
                  hover_s: float = 1.0) -> Mission:
    """The paper's windless mission, short, in one shared local frame (the fake vehicles' NED is the paper
    frame's), with `edit(data)` applied."""
    data = tomllib.loads((REPO / "missions" / "paper_experiment_nowind.toml").read_text())
    data["frame"] = {"mode": "shared_local"}
    data["sequence"].update(form_up_s=form_up_s, hover_s=hover_s)
    if edit is not None:
        edit(data)
    p = tmp_path / "logic.toml"
    p.write_text(tomli_w.dumps(data))
    return load_mission(p)


def fakes_for(mission: Mission, **kw) -> list[FakeVehicle]:
    """One fake per follower, on its spawn point (sysid = follower number)."""
    return [FakeVehicle(i + 1, xy, **kw) for i, xy in enumerate(mission.sim.spawn)]


@dataclass
class Flown:
    outcome: FlightOutcome
    flight: Flight
    fakes: list[FakeVehicle]
    out: Path


def fly(mission: Mission, fakes: list[FakeVehicle], out: Path, *, algorithm: str = "alg37", dry_run: bool = False,
        setup: Callable[[Flight, Stopper], None] | None = None, simulated: bool = True,
        gone: Callable[[], bool] = lambda: False) -> Flown:
    """One flight of `algorithm` on `fakes`, on a virtual clock; `setup(flight, stopper)` before it starts (to
    script stop requests on the fakes' clocks)."""
    async def main() -> Flown:
        fleet = Fleet(fakes)
        central = CentralInputs(mission, fleet, telemetry_rate_hz=2.0 * mission.law.rate_hz, speed=1.0)
        stopper = Stopper()
        try:
            with FlightRecorder(out) as rec:
                flight = Flight(mission, algorithm, fleet, rec, central=central, stopper=stopper, progress=False,
                                logs=False, simulated=simulated, gone=gone)
                if setup is not None:
                    setup(flight, stopper)
                outcome = await flight.fly(dry_run=dry_run)
        finally:
            stopper.close()
        return Flown(outcome, flight, fakes, out)

    return run_virtual(main())
