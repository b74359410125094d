"""The JSBSim vehicle's land detector on its own (etasmc_sitl.plant.land_detector)."""

from __future__ import annotations

from etasmc_sitl.plant.land_detector import LAND_CONFIRM_S, LANDED_HEIGHT_M, LandDetector


def test_land_detector_confirms_after_its_time_and_forgets_on_movement():
    det = LandDetector()
    det.check_airborne(0.06)
    assert not det.landed
    steps = round(LAND_CONFIRM_S / 0.01)
    for i in range(steps - 1):
        assert not det.update(0.01, 0.0, True, 0.01)
    det.update(0.01, 0.5, True, 0.01)                  # moving: the confirmation starts over
    for _ in range(steps - 1):
        assert not det.update(0.01, 0.0, True, 0.01)
    assert det.update(0.01, 0.0, True, 0.01) and det.landed
    det.check_airborne(0.04)
    assert det.landed                                  # still on the gear
    det.check_airborne(LANDED_HEIGHT_M + 0.001)
    assert not det.landed
    for _ in range(3 * steps):
        assert not det.update(0.01, 0.0, False, 0.01)  # not pressing down: never landed
