"""EKF2's status as this vehicle's estimate has it: which measurements it fuses and which of its outputs are
good, for the ESTIMATOR_STATUS telemetry and the flight log's estimator_status alike.

The estimate is the simulator's truth (GNSS) or the external-vision model (`etasmc_sitl.shim.vision`); what
EKF2 would fuse follows from its parameters as PX4 reads them (src/modules/ekf2/params_gnss.yaml,
params_external_vision.yaml, module.yaml):

* GNSS (EKF2_GPS_CTRL bit 0 set; the receiver healthy): position (bit 0), velocity (bit 2), and the height when
  EKF2_HGT_REF is 1 (GNSS) and bit 1 (altitude) is set; else the barometer's height.
* External vision (EKF2_GPS_CTRL bit 0 clear): position while a sample was fused within EKF2_NOAID_TOUT and
  EKF2_EV_CTRL bit 0 is set, height likewise with bit 1 or EKF2_HGT_REF 3 (else the barometer's), yaw with bit 3
  (else the magnetometer's). The model fuses no vision velocity: CS_EV_VEL stays clear whatever bit 2 says.
* The heading: the magnetometer's (3-D fusion in the air, heading fusion on the ground) unless vision's.

Bits: PX4-Autopilot msg/EstimatorStatus.msg (`control_mode_flags` CS_*; `solution_status_flags`, whose bits are
MAVLink's ESTIMATOR_STATUS_FLAGS, as PX4's ESTIMATOR_STATUS stream copies them; `gps_check_fail_flags`).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.plant.interface import VehicleState
from etasmc_sitl.shim.commander import Sensor
from etasmc_sitl.shim.context import ShimContext

# EstimatorStatus.msg control_mode_flags bit numbers
CS_TILT_ALIGN, CS_YAW_ALIGN, CS_GNSS_POS, CS_MAG_HDG, CS_MAG_3D, CS_IN_AIR = 0, 1, 2, 4, 5, 7
CS_BARO_HGT, CS_GPS_HGT, CS_EV_POS, CS_EV_YAW, CS_EV_HGT, CS_VEHICLE_AT_REST, CS_GNSS_VEL = 9, 11, 12, 13, 14, 26, 44
GPS_CHECK_FAIL_GPS_FIX = 0          # gps_check_fail_flags bit: insufficient fix type
GPS_POS, GPS_ALT, GPS_VEL = 1, 2, 4  # EKF2_GPS_CTRL bits
HGT_REF_GNSS = 1
# the test ratios and accuracies of a healthy filter (ESTIMATOR_STATUS's and estimator_status's)
TEST_RATIO = 0.1
POS_ACCURACY_M = 0.5


def gnss_fused(shim: ShimContext) -> bool:
    return shim.has_global_position() and Sensor.GPS not in shim.commander.failed


def control_mode_flags(shim: ShimContext, st: VehicleState) -> int:
    """EKF2's fusion state now: a bit per CS_* that is true."""
    bits = {CS_TILT_ALIGN, CS_YAW_ALIGN}
    vision = shim.vision
    ev = vision.active and vision.aided(st.time_s)
    if vision.active:
        if ev and vision.horizontal:
            bits.add(CS_EV_POS)
        bits.add(CS_EV_HGT if ev and vision.height else CS_BARO_HGT)
        ev_yaw = ev and vision.yaw
    else:
        ctrl = int(shim.params.get("EKF2_GPS_CTRL"))
        gps = gnss_fused(shim)
        if gps and ctrl & GPS_POS:
            bits.add(CS_GNSS_POS)
        if gps and ctrl & GPS_VEL:
            bits.add(CS_GNSS_VEL)
        gps_hgt = gps and ctrl & GPS_ALT and int(shim.params.get("EKF2_HGT_REF")) == HGT_REF_GNSS
        bits.add(CS_GPS_HGT if gps_hgt else CS_BARO_HGT)
        ev_yaw = False
    if ev_yaw:
        bits.add(CS_EV_YAW)
    else:
        bits.add(CS_MAG_HDG if st.landed else CS_MAG_3D)
    if st.landed:
        bits.add(CS_VEHICLE_AT_REST)
    else:
        bits.add(CS_IN_AIR)
    return sum(1 << b for b in bits)


def solution_status_flags(shim: ShimContext) -> int:
    """Which outputs are good (ESTIMATOR_STATUS_FLAGS): attitude, velocities and the absolute height always;
    the relative horizontal position when the local position is valid, the absolute one with GNSS fused."""
    e = mavlink
    flags = e.ESTIMATOR_ATTITUDE | e.ESTIMATOR_VELOCITY_HORIZ | e.ESTIMATOR_VELOCITY_VERT | e.ESTIMATOR_POS_VERT_ABS
    if shim.local_position_valid():
        flags |= e.ESTIMATOR_POS_HORIZ_REL | e.ESTIMATOR_PRED_POS_HORIZ_REL
    if gnss_fused(shim):
        flags |= e.ESTIMATOR_POS_HORIZ_ABS | e.ESTIMATOR_PRED_POS_HORIZ_ABS
    return flags


def gps_check_fail_flags(shim: ShimContext) -> int:
    """EKF2's GNSS checks: the fix check fails while the receiver has no fix (an injected GPS failure)."""
    failed = shim.has_global_position() and Sensor.GPS in shim.commander.failed
    return 1 << GPS_CHECK_FAIL_GPS_FIX if failed else 0
