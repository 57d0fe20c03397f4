"""The renderer: exact edges, occlusion, culling, near-plane clipping, distortion, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from app.geometry.transforms import make_T
from app.vision.camera import Camera
from sim.fiducials import plain_quad
from sim.render import Imaging, Renderer, Scene

CAMERA = Camera.from_intrinsics(1000.0, 1000.0, 640.0, 480.0, 1280, 960)


def _quad_at_pixels(u0: float, v0: float, u1: float, v1: float, z: float, grey: int, **kwargs):
    """A fronto-parallel quad at depth z that covers pixels [u0, u1] x [v0, v1] of ``CAMERA``."""

    def world(u: float, v: float) -> list[float]:
        return [(u - 640.0) / 1000.0 * z, (v - 480.0) / 1000.0 * z, z]

    corners = np.array([world(u0, v0), world(u1, v0), world(u1, v1), world(u0, v1)])
    return plain_quad(corners, grey, **kwargs)


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(CAMERA)


def test_edges_land_where_the_corners_project(renderer: Renderer) -> None:
    image = renderer.render(Scene([_quad_at_pixels(100.25, 200.4, 300.75, 400.6, 1.0, 255)], 0), np.eye(4))
    row, col = image[300].astype(float), image[:, 200].astype(float)
    assert row.sum() / 255 == pytest.approx(200.5, abs=0.02)
    assert (row * np.arange(1280)).sum() / row.sum() == pytest.approx(200.5, abs=0.01)
    assert col.sum() / 255 == pytest.approx(200.2, abs=0.02)
    assert (col * np.arange(960)).sum() / col.sum() == pytest.approx(300.5, abs=0.01)


@pytest.mark.parametrize("near_first", [True, False])
def test_nearer_quad_hides_the_farther_one_in_any_order(renderer: Renderer, near_first: bool) -> None:
    near = _quad_at_pixels(100, 100, 300, 300, 1.0, 50)
    far = _quad_at_pixels(200, 200, 400, 400, 2.0, 200)
    image = renderer.render(Scene([near, far] if near_first else [far, near], 0), np.eye(4))
    assert image[250, 250] == 50  # overlap: the near quad
    assert image[350, 350] == 200  # only the far quad
    assert image[150, 150] == 50


def test_z_buffer_fixes_what_sorting_gets_wrong(renderer: Renderer) -> None:
    # A long tilted quad runs from 0.5 m to 5 m; a small quad at 2 m sits behind its near part, though its
    # farthest point (2 m) is nearer than the tilted quad's (5 m), so far-to-near sorting draws it last.
    tilted = plain_quad(np.array([[-1, -0.6, 5.0], [1, -0.6, 5.0], [1, 0.3, 0.5], [-1, 0.3, 0.5]]), 30)
    small = plain_quad(np.array([[-0.1, 0.1, 2.0], [0.1, 0.1, 2.0], [0.1, 0.2, 2.0], [-0.1, 0.2, 2.0]]), 220)
    image = renderer.render(Scene([tilted, small], 0), np.eye(4))
    v = int(480 + 1000 * 0.15 / 2.0)  # the small quad's centre row
    assert image[v, 640] == 30


def test_back_faces_are_culled_unless_double_sided(renderer: Renderer) -> None:
    # Corners clockwise as seen from the camera face it; reversed they show their back.
    facing = _quad_at_pixels(100, 100, 300, 300, 1.0, 250)
    back = plain_quad(facing.corners_world[::-1], 250)
    double = plain_quad(facing.corners_world[::-1], 250, double_sided=True)
    assert renderer.render(Scene([facing], 0), np.eye(4))[200, 200] == 250
    assert renderer.render(Scene([back], 0), np.eye(4))[200, 200] == 0
    assert renderer.render(Scene([double], 0), np.eye(4))[200, 200] == 250


def test_floor_reaching_behind_the_camera_is_clipped_at_the_near_plane(renderer: Renderer) -> None:
    # A floor 1 m below the camera (y down), from 10 m behind to 10 m ahead, seen from its upper side.
    floor = plain_quad(np.array([[-10, 1, 10], [10, 1, 10], [10, 1, -10], [-10, 1, -10]]), 90)
    image = renderer.render(Scene([floor], 200), np.eye(4))
    horizon_v = 480 + 1000 * 1 / 10  # the floor's far edge
    assert image[int(horizon_v) + 3, 640] == 90 and image[959, 0] == 90
    assert image[int(horizon_v) - 3, 640] == 200


def test_distorted_camera_bends_straight_edges_as_the_model_says() -> None:
    camera = Camera.from_intrinsics(1000.0, 1000.0, 640.0, 480.0, 1280, 960, dist=(-0.25, 0.07, 0, 0, 0))
    quad = _quad_at_pixels(-1000, -1000, 2000, 600, 1.0, 255)  # bottom edge at ideal v = 600
    image = Renderer(camera).render(Scene([quad], 0), np.eye(4)).astype(float)
    for u_ideal in (100.0, 640.0, 1100.0):
        u, v = camera.project([[(u_ideal - 640) / 1000, 0.12, 1.0]])[0]
        column = image[:, round(u)]
        edge_v = column.sum() / 255 - 0.5  # pixels 0..edge are white
        assert edge_v == pytest.approx(v, abs=0.15)


def test_same_seed_same_image_other_seed_other_noise(renderer: Renderer) -> None:
    scene = Scene([_quad_at_pixels(100, 100, 900, 700, 1.0, 128)], 60)
    imaging = Imaging(noise_sigma=3.0, defocus_sigma_px=1.0, motion_blur_px=4.0, vignetting=0.2)
    a = renderer.render(scene, np.eye(4), imaging, seed=7)
    b = renderer.render(scene, np.eye(4), imaging, seed=7)
    c = renderer.render(scene, np.eye(4), imaging, seed=8)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c).mean() > 1.0
    assert np.std(a[300:500, 400:600].astype(float)) == pytest.approx(3.0, rel=0.15)


def test_lighting_gain_gradient_and_colour(renderer: Renderer) -> None:
    quad = _quad_at_pixels(100, 100, 1100, 300, 1.0, 100)
    quad.gain, quad.gradient = 1.5, (0.4, 0.0)
    image = renderer.render(Scene([quad], (0, 0, 255)), np.eye(4), channels=3)
    assert image.shape == (960, 1280, 3)
    left, middle, right = image[200, 101, 0], image[200, 600, 0], image[200, 1099, 0]
    assert middle == pytest.approx(150, abs=1)
    assert left == pytest.approx(150 * 0.8, abs=1.5) and right == pytest.approx(150 * 1.2, abs=1.5)
    assert tuple(image[50, 50]) == (0, 0, 255)


def test_motion_blur_smears_along_its_direction(renderer: Renderer) -> None:
    scene = Scene([_quad_at_pixels(400.5, 300.5, 800.5, 600.5, 1.0, 255)], 0)
    image = renderer.render(scene, make_T(), Imaging(motion_blur_px=10.0, motion_blur_deg=0.0)).astype(float)
    row, col = image[450], image[:, 600]
    ramp_u = np.count_nonzero((row > 10) & (row < 245))
    ramp_v = np.count_nonzero((col > 10) & (col < 245))
    assert 14 <= ramp_u <= 24 and ramp_v <= 2


@pytest.mark.parametrize("decal_first", [True, False])
def test_a_decal_on_a_face_shows_in_any_order(renderer: Renderer, decal_first: bool) -> None:
    face = _quad_at_pixels(100, 100, 500, 500, 1.5, 200)
    decal = _quad_at_pixels(250, 250, 350, 350, 1.5, 20)  # exactly in the face's plane
    image = renderer.render(Scene([decal, face] if decal_first else [face, decal], 0), np.eye(4))
    assert image[300, 300] == 20 and image[150, 150] == 200


def test_exposure_and_vignetting(renderer: Renderer) -> None:
    scene = Scene([_quad_at_pixels(-10, -10, 1300, 1000, 1.0, 200)], 0)
    image = renderer.render(scene, np.eye(4), Imaging(exposure=0.8, vignetting=0.5)).astype(float)
    assert image[480, 640] == pytest.approx(160, abs=1)  # the principal point: exposure only
    assert image[0, 0] == pytest.approx(160 * 0.5, abs=2)  # a corner: half as bright
    colour = renderer.render(scene, np.eye(4), Imaging(exposure=0.8, vignetting=0.5), channels=3)
    np.testing.assert_allclose(colour[0, 0].astype(float), image[0, 0], atol=1)
