"""The one place where the paper's frame meets MAVLink's NED.

The paper, every configuration file and every report use a right-handed, z-up frame in metres. We
take it as ENU (x east, y north, z up), the convention MAVROS and motion-capture setups use with PX4,
so the conversion to PX4's local NED frame (north, east, down) is

    north = y,  east = x,  down = -z.

The mapping is its own inverse up to the sign of z and works for positions, velocities and forces
alike (it is a fixed rotation with reflection-free determinant +1 composed with the ENU/NED swap).
Nothing else in the package converts frames: import these functions.
"""

from __future__ import annotations

import numpy as np


def paper_to_ned(xyz: np.ndarray) -> np.ndarray:
    """Paper frame (x east, y north, z up) -> NED, for arrays whose last axis has length 3."""
    a = np.asarray(xyz, dtype=float)
    return np.stack((a[..., 1], a[..., 0], -a[..., 2]), axis=-1)


def ned_to_paper(ned: np.ndarray) -> np.ndarray:
    """NED -> paper frame (x east, y north, z up), for arrays whose last axis has length 3."""
    a = np.asarray(ned, dtype=float)
    return np.stack((a[..., 1], a[..., 0], -a[..., 2]), axis=-1)
