"""Where the Scout is on the BIM map: wheel odometry corrected by matching each lidar ring to the map.

The paper's Scout localises with ROS ``amcl`` on the map made from the BIM. This does the part of that
that a robot told its starting pose needs: each control cycle the odometry's motion since the last cycle
predicts the pose, and the lidar's returns are fitted onto the map's walls from there (the likelihood
field of ``amcl``'s sensor model, solved as damped Gauss-Newton instead of sampled by particles). A
return's residual is the map's signed distance field at its end point: zero on a wall's face, growing
into free space (and negative into the wall). Returns more than ``outlier_m`` from any wall (the pallet
the map lacks, a person) are dropped, the others weighed by a Huber loss, and the odometry prediction is
a prior, so a corridor's direction along its walls, which the scan cannot fix, stays where odometry put
it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt, map_coordinates

from app.navigation.grid import OccupancyGrid
from app.robots.scout.drive import Pose2D, wrap_angle_rad


@dataclass(frozen=True)
class MatchSettings:
    """``outlier_m``: returns farther than this from the map's walls are ignored; ``huber_m``: where the
    loss turns linear; ``prior_sigma_m``/``prior_sigma_rad``: how far odometry may be off between two
    cycles; ``min_inliers``: fewer matched returns keep the odometry prediction; ``iterations``."""

    outlier_m: float = 0.1
    huber_m: float = 0.03
    prior_sigma_m: float = 0.05
    prior_sigma_rad: float = math.radians(2.0)
    min_inliers: int = 30
    iterations: int = 8


def _compose(a: Pose2D, b: Pose2D) -> Pose2D:
    """``a`` then ``b`` in ``a``'s frame (``T_a @ T_b``)."""
    c, s = math.cos(a.yaw_rad), math.sin(a.yaw_rad)
    return Pose2D(a.x_m + c * b.x_m - s * b.y_m, a.y_m + s * b.x_m + c * b.y_m, wrap_angle_rad(a.yaw_rad + b.yaw_rad))


def _between(a: Pose2D, b: Pose2D) -> Pose2D:
    """The motion from ``a`` to ``b`` in ``a``'s frame (``inv(T_a) @ T_b``)."""
    c, s = math.cos(a.yaw_rad), math.sin(a.yaw_rad)
    dx, dy = b.x_m - a.x_m, b.y_m - a.y_m
    return Pose2D(c * dx + s * dy, -s * dx + c * dy, wrap_angle_rad(b.yaw_rad - a.yaw_rad))


class MapLocalizer:
    """Tracks the base's pose on ``grid`` (the map, building frame) from odometry and lidar returns."""

    def __init__(self, grid: OccupancyGrid, start: Pose2D, settings: MatchSettings | None = None) -> None:
        self.grid = grid
        self.settings = settings or MatchSettings()
        res = grid.resolution_m
        # signed metres from a cell centre to the nearest wall face (negative inside walls: interpolated,
        # it is zero on the face itself), and its gradient per metre
        outside = distance_transform_edt(~grid.occupied) * res - res / 2.0
        inside = distance_transform_edt(grid.occupied) * res - res / 2.0
        self._field = np.where(grid.occupied, -inside, outside)
        self._gradient = np.gradient(self._field, res)  # d/dy (rows), d/dx (cols)
        self.pose = Pose2D(*map(float, start))
        self.inliers = 0
        self._last_odometry: Pose2D | None = None

    def update(self, odometry: Pose2D, points_base: np.ndarray | None) -> Pose2D:
        """The pose after the odometry moved to ``odometry`` and the lidar returned ``points_base``
        (N x 2, base frame; None: no scan this cycle)."""
        if self._last_odometry is not None:
            self.pose = _compose(self.pose, _between(self._last_odometry, odometry))
        self._last_odometry = odometry
        if points_base is not None and len(points_base):
            self.pose = self._match(self.pose, points_base)
        return self.pose

    def _sample(self, values: np.ndarray, xy: np.ndarray) -> np.ndarray:
        ox, oy = self.grid.origin_xy
        res = self.grid.resolution_m
        rc = np.stack([(xy[:, 1] - oy) / res - 0.5, (xy[:, 0] - ox) / res - 0.5])  # cell-centre coordinates
        return map_coordinates(values, rc, order=1, mode="nearest")

    def _match(self, prior: Pose2D, points_base: np.ndarray) -> Pose2D:
        st = self.settings
        prior_q = np.array(prior)
        prior_info = np.diag([st.prior_sigma_m**-2, st.prior_sigma_m**-2, st.prior_sigma_rad**-2])
        q = prior_q.copy()
        for _ in range(st.iterations):
            c, s = math.cos(q[2]), math.sin(q[2])
            rotated = points_base @ np.array([[c, s], [-s, c]])
            xy = rotated + q[:2]
            r = self._sample(self._field, xy)
            keep = np.abs(r) < st.outlier_m
            self.inliers = int(keep.sum())
            if self.inliers < st.min_inliers:
                return prior
            r, rotated = r[keep], rotated[keep]
            gy, gx = self._sample(self._gradient[0], xy[keep]), self._sample(self._gradient[1], xy[keep])
            J = np.stack([gx, gy, -gx * rotated[:, 1] + gy * rotated[:, 0]], 1)
            w = np.where(np.abs(r) <= st.huber_m, 1.0, st.huber_m / np.maximum(np.abs(r), 1e-12)) / st.huber_m**2
            dq_prior = q - prior_q
            dq_prior[2] = wrap_angle_rad(dq_prior[2])
            H = (J * w[:, None]).T @ J + prior_info
            g = (J * w[:, None]).T @ r + prior_info @ dq_prior
            step = np.linalg.solve(H, -g)
            q = q + step
            if np.abs(step[:2]).max() < 1e-4 and abs(step[2]) < 1e-4:
                break
        return Pose2D(float(q[0]), float(q[1]), wrap_angle_rad(float(q[2])))
