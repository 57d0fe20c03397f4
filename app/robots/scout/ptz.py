"""The Scout's PTZ camera on its mast: where the camera's optical frame is for a pan and a tilt.

The PTZ head sits at ``head_xyz_m`` in the base frame. Pan turns it about the base's z axis (positive:
to the left), tilt about its own y axis after the pan (positive: looking down). At pan = tilt = 0 the
camera looks along the base's x axis; its optical frame is the project's (x right, y down, z forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.geometry.transforms import make_T

R_HEAD_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""The optical frame in the head frame (x forward, y left, z up): optical z is forward, x right, y down."""


@dataclass(frozen=True)
class PtzMount:
    """``head_xyz_m``: the pan/tilt centre in the base frame; ``d0`` of the paper's eq. 3 is its height
    above the floor (the base frame lies on the floor)."""

    head_xyz_m: tuple[float, float, float] = (0.25, 0.0, 1.0)

    @property
    def camera_height_m(self) -> float:
        return self.head_xyz_m[2]

    def T_base_camera(self, pan_rad: float = 0.0, tilt_rad: float = 0.0) -> np.ndarray:
        """The camera's optical frame in the base frame at this pan and tilt."""
        cp, sp = math.cos(pan_rad), math.sin(pan_rad)
        ct, st = math.cos(tilt_rad), math.sin(tilt_rad)
        R_pan = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
        R_tilt = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])  # about y: +tilt turns x down
        return make_T(R_pan @ R_tilt @ R_HEAD_OPTICAL, self.head_xyz_m)
