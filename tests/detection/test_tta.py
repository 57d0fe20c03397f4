"""Test-time augmentation (``app.detection.tta``): the views' boxes map back, and twins cancel a biased edge."""

import numpy as np
import pytest

from app.detection.detector import Box
from app.detection.tta import SHRINK, augmented, fused_with_twins, own_and_fused

DOOR_PX = (200.0, 60.0, 320.0, 400.0)  # a bright door in a 640 x 480 frame


def frame_with_door(box_px=DOOR_PX) -> np.ndarray:
    image = np.full((480, 640, 3), 40, np.uint8)
    u0, v0, u1, v1 = (int(c) for c in box_px)
    image[v0:v1, u0:u1] = 250
    return image


def bright_box(image: np.ndarray) -> tuple[float, float, float, float]:
    rows, cols = np.nonzero(image[..., 0] > 200)
    return float(cols.min()), float(rows.min()), float(cols.max() + 1), float(rows.max() + 1)


@pytest.mark.parametrize(("mirror", "scale"), [(True, 1.0), (False, SHRINK), (True, SHRINK), (False, 0.5)])
def test_a_box_found_on_an_augmented_frame_maps_back_to_the_frames_pixels(mirror, scale):
    view = augmented(frame_with_door(), mirror, scale)
    assert view.image.shape == (480, 640, 3)
    back = view.to_frame(bright_box(view.image))
    assert back == pytest.approx(DOOR_PX, abs=1.0 / scale)
    if mirror:  # the door (left of centre) is right of centre on the mirrored frame
        assert bright_box(view.image)[0] >= 320


def test_twins_averaged_by_confidence_cancel_an_edge_the_model_misses_one_way():
    biased_left = Box("door", 0.9, (220.0, 60.0, 320.0, 400.0))  # the left edge 20 px inside
    biased_right = Box("door", 0.9, (200.0, 60.0, 300.0, 400.0))  # its twin: the right edge 20 px inside
    (fused,) = fused_with_twins([biased_left], [[biased_right]])
    assert fused.box_px == pytest.approx((210.0, 60.0, 310.0, 400.0))
    assert (fused.box_px[0] + fused.box_px[2]) / 2 == pytest.approx(260.0)  # the door's true centre
    assert fused.confidence == 0.9
    (weighted,) = fused_with_twins([biased_left], [[Box("door", 0.3, biased_right.box_px)]])
    assert weighted.box_px[0] == pytest.approx((0.9 * 220 + 0.3 * 200) / 1.2)
    (alone,) = fused_with_twins([biased_left], [[Box("door", 0.9, (260.0, 60.0, 320.0, 400.0))]])  # IoU 0.6
    assert alone.box_px == pytest.approx((240.0, 60.0, 320.0, 400.0))


def test_only_doors_and_windows_with_a_twin_of_their_class_are_fused():
    door = Box("door", 0.8, DOOR_PX)
    switch = Box("switch", 0.8, (400.0, 200.0, 410.0, 212.0))
    far = Box("door", 0.8, (330.0, 60.0, 450.0, 400.0))  # IoU 0 with the door
    window = Box("window", 0.8, (200.0, 60.0, 300.0, 400.0))  # overlaps the door, another class
    moved_switch = Box("switch", 0.8, (401.0, 200.0, 411.0, 212.0))
    fused = fused_with_twins([door, switch], [[far, window, moved_switch]])
    assert fused == [door, switch]


def test_own_and_fused_cancels_a_detectors_bias_on_one_edge():
    def biased_detect_batch(frames):  # finds the bright door, its left edge 16 px inside, in every frame given
        boxes = []
        for image in frames:
            u0, v0, u1, v1 = bright_box(image)
            boxes.append([Box("door", 0.9, (u0 + 16.0, v0, u1, v1))])
        return boxes

    own, fused = own_and_fused(biased_detect_batch, frame_with_door())
    truth_centre = (DOOR_PX[0] + DOOR_PX[2]) / 2
    assert own[0].box_px == (216.0, 60.0, 320.0, 400.0)  # the single pass, as plain YOLO finds it
    assert (own[0].box_px[0] + own[0].box_px[2]) / 2 - truth_centre == pytest.approx(8.0)
    assert (fused[0].box_px[0] + fused[0].box_px[2]) / 2 == pytest.approx(truth_centre, abs=1.5)
    assert fused[0].box_px[1] == pytest.approx(60.0, abs=1.5) and fused[0].box_px[3] == pytest.approx(400.0, abs=1.5)
