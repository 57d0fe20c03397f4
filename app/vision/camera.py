"""The pinhole camera with OpenCV's radial-tangential distortion, as ``../shared/CONVENTIONS.md`` states it.

Pixel coordinates have their origin at the top-left pixel's centre (u right, v down); the camera frame is
optical (x right, y down, z forward). ``K`` is in pixels, ``dist`` is ``(k1, k2, p1, p2, k3)``
(dimensionless). The JSON form is ``{"K": 3x3, "dist": [k1, k2, p1, p2, k3], "width", "height"}``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from app.core.problems import InputError, InputProblem

# Enough iterations that undistorting a corner point is exact to ~1e-6 px even near the image corners.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)


@dataclass(frozen=True)
class Camera:
    """Intrinsics of one camera: ``K`` (3x3, pixels), ``dist`` (k1, k2, p1, p2, k3), image size in pixels."""

    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    width: int = 1280
    height: int = 960

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", np.asarray(self.K, dtype=float).reshape(3, 3))
        object.__setattr__(self, "dist", np.asarray(self.dist, dtype=float).reshape(5))

    @classmethod
    def from_intrinsics(
        cls,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        width: int,
        height: int,
        dist: Any = (0.0, 0.0, 0.0, 0.0, 0.0),
    ) -> Camera:
        """A camera from its focal lengths and principal point (pixels)."""
        return cls(np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]), np.asarray(dist), width, height)

    @classmethod
    def from_json(cls, source: str | bytes | dict[str, Any]) -> Camera:
        """Parse the camera JSON (text or an already decoded object); bad fields raise ``InputError``."""
        source = json_object(source, "Invalid camera", "K, dist, width, height")
        problems: list[InputProblem] = []
        K = _number_array(source.get("K"), (3, 3), "K", problems)
        dist = _number_array(source.get("dist", [0.0] * 5), (5,), "dist", problems)
        size = []
        for name in ("width", "height"):
            value = source.get(name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                problems.append(InputProblem("must be a positive integer (pixels)", (name,)))
            size.append(value)
        if K is not None and not (
            K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0 and K[0, 1] == 0
        ):
            problems.append(InputProblem("must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0", ("K",)))
        if problems:
            raise InputError("Invalid camera", problems)
        return cls(K, dist, size[0], size[1])

    def to_json(self) -> dict[str, Any]:
        """The camera JSON object."""
        return {
            "K": self.K.tolist(),
            "dist": self.dist.tolist(),
            "width": int(self.width),
            "height": int(self.height),
        }

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0.0))

    def ideal(self) -> Camera:
        """The same camera without distortion."""
        return Camera(self.K, np.zeros(5), self.width, self.height)

    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Pixels (N x 2) of normalized image points ``(x/z, y/z)`` through the distortion and ``K``."""
        return pixels_of_normalized(xy, self.fx, self.fy, self.cx, self.cy, self.dist)

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Pixels (N x 2) of points in the camera frame (N x 3, metres); points not in front of it are NaN."""
        p = np.asarray(points_camera, dtype=float).reshape(-1, 3)
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[:, :2] / z[:, None]
        uv = self.distort_normalized(xy)
        uv[z <= 0] = np.nan
        return uv

    def undistort_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Normalized image points ``(x/z, y/z)`` (N x 2) of observed, distorted pixels (N x 2)."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
        if not self.has_distortion:
            return ((uv.reshape(-1, 2) - self.K[:2, 2]) / np.diag(self.K)[:2]).reshape(-1, 2)
        return cv2.undistortPoints(uv, self.K, self.dist, criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Where observed pixels (N x 2) would be without distortion, in pixels of the same ``K``."""
        xy = self.undistort_normalized(uv)
        return xy * np.diag(self.K)[:2] + self.K[:2, 2]


def json_object(source: str | bytes | dict[str, Any], title: str, fields: str) -> dict[str, Any]:
    """``source`` (JSON text or already decoded) as a JSON object; otherwise ``InputError(title)``."""
    if isinstance(source, str | bytes):
        try:
            source = json.loads(source)
        except json.JSONDecodeError as exc:
            raise InputError.at(title, f"not JSON: {exc.msg}") from exc
    if not isinstance(source, dict):
        raise InputError.at(title, f"expected an object with {fields}")
    return source


def pixels_of_normalized(xy: np.ndarray, fx: float, fy: float, cx: float, cy: float, dist: np.ndarray) -> np.ndarray:
    """OpenCV's pinhole with radial-tangential distortion: normalized points (N x 2) to pixels (N x 2)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    x, y = xy[:, 0], xy[:, 1]
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.column_stack((fx * xd + cx, fy * yd + cy))


def _number_array(value: Any, shape: tuple[int, ...], name: str, problems: list[InputProblem]) -> np.ndarray | None:
    """``value`` as a finite float array of ``shape``, or None with a problem recorded."""
    try:
        out = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        out = None
    if out is None or out.shape != shape or not np.all(np.isfinite(out)):
        problems.append(InputProblem(f"must be finite numbers of shape {list(shape)}", (name,)))
        return None
    return out
