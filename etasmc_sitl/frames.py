"""The one place where the paper's frame meets MAVLink's NED.

The paper, every configuration file and every report use a right-handed, z-up frame in metres. We
take it as ENU (x east, y north, z up), the convention MAVROS and motion-capture setups use with PX4,
so the conversion to PX4's local NED frame (north, east, down) is

    north = y,  east = x,  down = -z.

The mapping is its own inverse up to the sign of z and works for positions, velocities and forces
alike (it is a fixed rotation with reflection-free determinant +1 composed with the ENU/NED swap).
Nothing else in the package converts frames: import these functions. The motion-capture room frame
(`MocapFrame`) and the body-axes conventions (FLU in the paper frame, FRD in NED) are at the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from etasmc_sitl import rotations


def paper_to_ned(xyz: np.ndarray) -> np.ndarray:
    """Paper frame (x east, y north, z up) -> NED, for arrays whose last axis has length 3."""
    a = np.asarray(xyz, dtype=float)
    return np.stack((a[..., 1], a[..., 0], -a[..., 2]), axis=-1)


def ned_to_paper(ned: np.ndarray) -> np.ndarray:
    """NED -> paper frame (x east, y north, z up), for arrays whose last axis has length 3."""
    a = np.asarray(ned, dtype=float)
    return np.stack((a[..., 1], a[..., 0], -a[..., 2]), axis=-1)


# --- motion capture --------------------------------------------------------------------------------------
# A motion-capture system reports poses in its own room frame (z up, an origin and axes set when it was
# calibrated) with each rigid body's axes as defined when the body was made (commonly x forward, y left,
# z up: FLU). `MocapFrame` says where that room frame sits in the paper frame; PX4 wants poses in its
# local NED frame with the body in FRD. Rotations are Hamilton quaternions (w, x, y, z), body -> world.

_ENU_TO_NED = (0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0)    # 180 deg about (1, 1, 0)/sqrt(2)
_FRD_TO_FLU = (0.0, 1.0, 0.0, 0.0)                           # 180 deg about x


@dataclass(frozen=True)
class MocapFrame:
    """The room frame of a motion-capture system: z up, its origin at `origin_m` (paper frame, metres), its x
    axis turned `yaw_deg` from the paper frame's x (counter-clockwise seen from above)."""

    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0

    def _rot(self, sign: float) -> np.ndarray:
        c, s = math.cos(math.radians(sign * self.yaw_deg)), math.sin(math.radians(sign * self.yaw_deg))
        return np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))

    def to_paper(self, p_mocap_m: np.ndarray) -> np.ndarray:
        """Room-frame positions (..., 3) -> paper frame."""
        return np.asarray(p_mocap_m, float) @ self._rot(1.0).T + np.asarray(self.origin_m, float)

    def from_paper(self, p_paper_m: np.ndarray) -> np.ndarray:
        """Paper-frame positions (..., 3) -> room frame."""
        return (np.asarray(p_paper_m, float) - np.asarray(self.origin_m, float)) @ self._rot(-1.0).T

    def quat_to_paper(self, q_room_wxyz: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        """A body's attitude in the room frame -> in the paper frame (the room's yaw composed in front)."""
        h = math.radians(self.yaw_deg) / 2.0
        return rotations.quat_mul((math.cos(h), 0.0, 0.0, math.sin(h)), q_room_wxyz)

    def quat_from_paper(self, q_paper_wxyz: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        h = math.radians(self.yaw_deg) / 2.0
        return rotations.quat_mul((math.cos(h), 0.0, 0.0, -math.sin(h)), q_paper_wxyz)


def flu_paper_to_frd_ned(q_wxyz: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """A body's attitude as FLU axes in the paper frame (ENU) -> FRD axes in NED, the attitude PX4 takes
    (VISION_POSITION_ESTIMATE, ODOMETRY): q_ned_frd = q(ENU->NED) q q(FRD->FLU), as MAVROS converts."""
    return rotations.quat_normalized(rotations.quat_mul(rotations.quat_mul(_ENU_TO_NED, q_wxyz), _FRD_TO_FLU))


def frd_ned_to_flu_paper(q_wxyz: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """The inverse of `flu_paper_to_frd_ned`."""
    return rotations.quat_normalized(rotations.quat_mul(rotations.quat_mul(rotations.quat_conj(_ENU_TO_NED), q_wxyz),
                                                        rotations.quat_conj(_FRD_TO_FLU)))
