"""Fixtures of the vision tests: one distorted 1280x960 camera and its renderer (built once), rendered
views of the calibration rig, and the extrinsic calibration set-up."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from app.geometry.transforms import T_from_xyzabc, apply, inv, make_T
from app.vision.bundles import TagBundle, building_marker, calibration_rig
from app.vision.camera import Camera
from sim.fiducials import bundle_quads
from sim.render import Imaging, Renderer, Scene

# A 1280x960 camera with barrel distortion like the paper's Firefly MV with a short lens.
FIREFLY = Camera.from_intrinsics(1050.0, 1040.0, 652.0, 471.0, 1280, 960, dist=(-0.21, 0.06, 0.0008, -0.0006, 0.0))


@pytest.fixture(scope="session")
def camera() -> Camera:
    return FIREFLY


@pytest.fixture(scope="session")
def renderer(camera: Camera) -> Renderer:
    return Renderer(camera)


IMAGING = Imaging(noise_sigma=1.5, defocus_sigma_px=0.6)
# Five views of the calibration rig (T_camera_rig as xyz metres, abc degrees), all of it in view.
RIG_VIEWS = [
    ((0.0, 0.0, 0.75), (0, 0, 0)),
    ((0.1, 0.05, 0.8), (10, 15, 5)),
    ((-0.1, -0.05, 0.8), (-10, -15, -5)),
    ((0.12, 0.0, 0.85), (-5, 25, -3)),
    ((-0.12, 0.0, 0.8), (8, -25, 3)),
]


def render_rig_pngs(renderer: Renderer) -> list[tuple[str, bytes]]:
    """(file name, PNG bytes) of the rig seen from ``RIG_VIEWS``."""
    scene = Scene(bundle_quads(calibration_rig(), np.eye(4)), 90)
    return [
        (
            f"rig{i}.png",
            cv2.imencode(".png", renderer.render(scene, T_from_xyzabc(xyz, abc), IMAGING, seed=i))[1].tobytes(),
        )
        for i, (xyz, abc) in enumerate(RIG_VIEWS)
    ]


@pytest.fixture(scope="session")
def rig_pngs(renderer: Renderer) -> list[tuple[str, bytes]]:
    return render_rig_pngs(renderer)


@dataclass(frozen=True)
class FloorMarker:
    """Extrinsic calibration set-up: the camera fixed 1.4 m up on the robot base, looking forward and down
    at the building marker lying face up on the floor (z up in the base frame)."""

    T_base_camera: np.ndarray
    marker: TagBundle
    renderer: Renderer

    @property
    def corners(self) -> np.ndarray:
        return np.vstack([t.corners_bundle() for t in self.marker.tags])

    @staticmethod
    def on_floor(x_m: float, y_m: float, z_m: float = 0.0) -> np.ndarray:
        """T_base_marker of the marker lying face up (its z into the floor) at (x, y, z)."""
        return make_T(np.column_stack(((0, -1.0, 0), (-1.0, 0, 0), (0, 0, -1.0))), (x_m, y_m, z_m))

    def image(self, T_base_marker: np.ndarray, seed: int = 0) -> np.ndarray:
        scene = Scene(bundle_quads(self.marker, T_base_marker), 90)
        return self.renderer.render(scene, inv(self.T_base_camera), IMAGING, seed=seed)

    def pinpointed(self, T_base_marker: np.ndarray, noise_m: float, seed: int) -> np.ndarray:
        """The marker's 16 corners as the robot pinpoints them, with ``noise_m`` on each coordinate."""
        noise = np.random.default_rng(seed).normal(0, noise_m, self.corners.shape)
        return apply(T_base_marker, self.corners) + noise

    def points_json(self, X_base: np.ndarray) -> dict:
        pairs = zip(X_base, self.corners, strict=True)
        return {"points": [{"X_base_m": b.tolist(), "X_marker_m": m.tolist()} for b, m in pairs]}


@pytest.fixture(scope="session")
def floor_marker(renderer: Renderer) -> FloorMarker:
    forward = np.array([1.0, 0.0, -0.8]) / np.linalg.norm([1.0, 0.0, -0.8])
    right = np.array([0.0, -1.0, 0.0])
    T_base_camera = make_T(np.column_stack((right, np.cross(forward, right), forward)), (0.3, -0.2, 1.4))
    return FloorMarker(T_base_camera, building_marker(), renderer)
