"""Official tag images and detection: both backends give the ids and corners (in the stated order) where
the tag's corners project, on rendered frames with a distorted lens."""

from __future__ import annotations

import ctypes
import threading
from pathlib import Path

import apriltag
import numpy as np
import pytest

from app.core.problems import InputError
from app.geometry.transforms import T_from_xyzabc, apply
from app.vision import tags as tags_module
from app.vision.camera import Camera
from app.vision.tag_images import tag_cells, tag_image
from app.vision.tags import TagDetector, tag_corners
from sim.fiducials import tag_quad
from sim.render import Imaging, Renderer, Scene


class _ImageU8(ctypes.Structure):
    _fields_ = [
        ("width", ctypes.c_int32),
        ("height", ctypes.c_int32),
        ("stride", ctypes.c_int32),
        ("buf", ctypes.POINTER(ctypes.c_uint8)),
    ]


def _library_image(tag_id: int) -> np.ndarray:
    """The AprilTag 3 C library's own rendering of a tag36h11 tag (``apriltag_to_image``)."""
    lib = ctypes.CDLL(str(Path(apriltag.__file__).parent / "libapriltag.so.3"))
    lib.tag36h11_create.restype = ctypes.c_void_p
    lib.apriltag_to_image.restype = ctypes.POINTER(_ImageU8)
    lib.apriltag_to_image.argtypes = [ctypes.c_void_p, ctypes.c_uint32]
    image = lib.apriltag_to_image(lib.tag36h11_create(), tag_id).contents
    rows = np.ctypeslib.as_array(image.buf, shape=(image.height * image.stride,)).reshape(image.height, -1)
    return rows[:, : image.width].copy()


@pytest.mark.parametrize("tag_id", [0, 1, 42, 300, 586])
def test_official_image_is_the_apriltag_librarys(tag_id: int) -> None:
    np.testing.assert_array_equal(tag_cells(tag_id), _library_image(tag_id))


def test_tag_image_size_and_bad_ids() -> None:
    image = tag_image(5, 200)
    assert image.shape == (200, 200) and image[0, 0] == 255 and image[25, 25] == 0
    with pytest.raises(InputError):
        tag_cells(587)
    with pytest.raises(InputError):
        tag_image(5, 4)


# Corner accuracy on these frames: AprilTag 3 fits edges (~0.1 px); aruco's cornerSubPix on an L-shaped
# corner settles up to ~0.75 px off.
CORNER_TOLERANCE_PX = {"apriltag": 0.2, "aruco": 0.8}
POSES = [((0.05, -0.03, 0.8), (0, 0, 0)), ((-0.2, 0.1, 1.1), (10, 20, 15)), ((0.25, 0.2, 0.9), (30, -35, 10))]


@pytest.mark.parametrize("backend", ["apriltag", "aruco"])
@pytest.mark.parametrize(("xyz", "abc"), POSES)
def test_corners_are_where_the_tag_corners_project(
    camera: Camera, renderer: Renderer, backend: str, xyz: tuple, abc: tuple
) -> None:
    T_camera_tag = T_from_xyzabc(xyz, abc)
    image = renderer.render(Scene([tag_quad(7, 0.1, T_camera_tag)], 128), np.eye(4), Imaging(noise_sigma=1.0))
    found = TagDetector(backend).detect(image)
    assert [d.id for d in found] == [7]
    truth = camera.project(apply(T_camera_tag, tag_corners(0.1)))
    assert np.abs(found[0].corners_px - truth).max() < CORNER_TOLERANCE_PX[backend]


def test_several_tags_are_sorted_by_id(renderer: Renderer) -> None:
    quads = [tag_quad(i, 0.08, T_from_xyzabc((x, 0.0, 1.0), (0, 0, 0))) for i, x in ((9, -0.2), (3, 0.0), (5, 0.2))]
    image = renderer.render(Scene(quads, 128), np.eye(4))
    assert [d.id for d in TagDetector().detect(image)] == [3, 5, 9]
    assert [d.id for d in TagDetector("aruco").detect(image)] == [3, 5, 9]


def test_one_long_lived_detector_per_thread_and_configuration() -> None:
    image = np.full((480, 640), 128, np.uint8)
    TagDetector().detect(image)
    first = dict(tags_module._thread_state.apriltag)
    TagDetector().detect(image)
    TagDetector(decimate=1.0).detect(image)
    mine = dict(tags_module._thread_state.apriltag)
    assert set(mine) - set(first) <= {("tag36h11", 1.0, 1)} and ("tag36h11", 1.0, 1) in mine
    assert all(mine[key] is detector for key, detector in first.items())  # the same objects, not new ones
    other: dict = {}

    def detect_in_thread() -> None:
        TagDetector().detect(image)
        other.update(tags_module._thread_state.apriltag)

    thread = threading.Thread(target=detect_in_thread)
    thread.start()
    thread.join()
    key = ("tag36h11", 2.0, 1)
    assert other[key] is not mine[key]


def test_bad_detector_and_image() -> None:
    with pytest.raises(InputError):
        TagDetector("zbar")
    with pytest.raises(InputError):
        TagDetector(decimate=0.5)
    with pytest.raises(InputError):
        TagDetector().detect(np.zeros((10, 10, 3), np.uint8))
