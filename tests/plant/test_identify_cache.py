"""The wind response's cache (plant.identify.wind_response): flown once, then read back by any later process,
equal to the last bit; flown anew when the file is unreadable or what it depends on changed."""

from __future__ import annotations

import pytest

from etasmc_sitl.plant import identify


@pytest.fixture
def flights(tmp_path, monkeypatch):
    """A fresh cache folder and memo; the list of the step responses actually flown."""
    monkeypatch.setenv(identify.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(identify, "_WIND_RESPONSES", {})
    flown = []
    real = identify.fly_wind_step_response

    def fly(*args, **kwargs):
        flown.append(kwargs["axis"])
        return real(*args, **kwargs)

    monkeypatch.setattr(identify, "fly_wind_step_response", fly)
    return flown


def test_a_wind_response_is_flown_once_and_read_back_unchanged(flights, monkeypatch):
    first = identify.wind_response("qav250", "stiff")
    assert flights == ["north", "east"]
    (path,) = identify.cache_dir().glob("wind_response-*.json")
    monkeypatch.setattr(identify, "_WIND_RESPONSES", {})          # a later process: nothing in memory
    again = identify.wind_response("qav250", "stiff")
    assert flights == ["north", "east"]                           # read, not flown
    assert again == first and again is not first
    # another key (a parameter over the profile) is another file and another flight
    identify.wind_response("qav250", "stiff", {"MPC_XY_VEL_P_ACC": 2.0})
    assert flights == ["north", "east"] * 2
    assert len(list(identify.cache_dir().glob("wind_response-*.json"))) == 2
    # a damaged file is flown anew and written over
    path.write_text("{not json")
    monkeypatch.setattr(identify, "_WIND_RESPONSES", {})
    assert identify.wind_response("qav250", "stiff") == first
    assert flights == ["north", "east"] * 3
    assert identify._cached(("qav250", "stiff", ()))[1] == first


def test_a_change_to_the_plant_flies_the_response_anew(flights, monkeypatch):
    identify.wind_response("qav250", "stiff")
    monkeypatch.setattr(identify, "_WIND_RESPONSES", {})
    monkeypatch.setattr(identify, "_fingerprint", lambda aircraft: "another plant")
    identify.wind_response("qav250", "stiff")
    assert flights == ["north", "east"] * 2


def test_an_unwritable_cache_costs_only_the_flight(flights, tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(identify.CACHE_ENV, str(blocker / "sub"))   # a folder below a file: cannot exist
    r = identify.wind_response("qav250", "stiff")
    assert len(r.north) == 601 and flights == ["north", "east"]
