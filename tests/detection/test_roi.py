"""Regions of interest: the square around an expected box, its crop and the way back to the frame's pixels,
and how the regions' boxes take the place of the frame's own."""

from __future__ import annotations

import numpy as np
import pytest

from app.detection.detector import Box
from app.detection.roi import (
    MIN_SIDE_PX,
    Look,
    Region,
    fitting_context,
    look_again,
    look_in_regions,
    merged_with_looks,
    region_around,
)

WIDTH, HEIGHT = 640, 480


def test_a_region_is_context_times_the_box_centred_on_it() -> None:
    region = region_around((300.0, 200.0, 320.0, 230.0), WIDTH, HEIGHT, context=4.0)
    assert region.side == 120  # 4 x the larger side, 30 px
    assert (region.u0 + region.side / 2, region.v0 + region.side / 2) == (310.0, 215.0)


def test_a_region_keeps_its_least_side_stays_inside_the_frame_and_moves_with_its_shift() -> None:
    assert region_around((100.0, 100.0, 103.0, 104.0), WIDTH, HEIGHT).side == MIN_SIDE_PX
    corner = region_around((630.0, 470.0, 640.0, 480.0), WIDTH, HEIGHT, context=6.0)
    assert (corner.u0, corner.v0, corner.side) == (WIDTH - 60, HEIGHT - 60, 60)
    assert region_around((0.0, 0.0, 400.0, 300.0), WIDTH, HEIGHT).side == HEIGHT  # at most the shorter side
    shifted = region_around((300.0, 200.0, 320.0, 230.0), WIDTH, HEIGHT, context=4.0, centre_shift=(0.1, -0.1))
    assert (shifted.u0 - 250, shifted.v0 - 155) == (12, -12)


@pytest.mark.parametrize("size_px", [224, 96])
def test_a_box_in_the_crop_maps_back_onto_the_frame(size_px: int) -> None:
    """A bright square in the frame is where the crop shows it, and the crop's box of it comes back exact."""
    image = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    image[200:230, 300:320] = 255
    region = region_around((300.0, 200.0, 320.0, 230.0), WIDTH, HEIGHT, context=4.0)
    crop = region.crop(image, size_px)
    assert crop.shape == (size_px, size_px, 3)
    rows, cols = np.nonzero(crop[:, :, 0] > 128)
    in_crop = (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
    assert np.allclose(region.to_crop((300.0, 200.0, 320.0, 230.0), size_px), in_crop, atol=1.0)
    assert np.allclose(region.to_frame(region.to_crop((300, 200, 320, 230), size_px), size_px), (300, 200, 320, 230))


def test_each_region_s_crop_is_detected_once_and_its_whole_boxes_of_the_classes_looked_for_come_back() -> None:
    regions = [Region(100, 50, 112), Region(400, 300, 56)]
    seen: list[tuple[int, ...]] = []

    def detect_batch(crops: list[np.ndarray]) -> list[list[Box]]:
        seen.extend(c.shape for c in crops)
        outlet = Box("outlet", 0.8, (56.0, 56.0, 112.0, 112.0))
        cut = Box("outlet", 0.7, (200.0, 10.0, 224.0, 40.0))  # at the crop's edge: a neighbour seen in part
        door = Box("door", 0.5, (20.0, 20.0, 200.0, 200.0))  # not a class looked for
        return [[outlet, cut, door]] * len(crops)

    looks = look_in_regions(detect_batch, np.zeros((HEIGHT, WIDTH, 3), np.uint8), regions, 224, ("switch", "outlet"))
    assert seen == [(224, 224, 3), (224, 224, 3)]
    assert [look.region for look in looks] == regions and all(look.classes == ("switch", "outlet") for look in looks)
    assert [[b.box_px for b in look.boxes] for look in looks] == [
        [(128.0, 78.0, 156.0, 106.0)],
        [(414.0, 314.0, 428.0, 328.0)],
    ]
    assert look_in_regions(detect_batch, np.zeros((HEIGHT, WIDTH, 3), np.uint8), [], 224, ("outlet",)) == []


def test_a_look_s_boxes_replace_the_frame_s_own_of_its_classes_in_its_region() -> None:
    door = Box("door", 0.9, (90.0, 40.0, 200.0, 400.0))  # over the regions, not a class looked for: kept
    tiny = Box("switch", 0.3, (140.0, 90.0, 148.0, 98.0))  # the frame model's guess inside a region: replaced
    far = Box("outlet", 0.6, (500.0, 400.0, 520.0, 420.0))  # a class looked for, outside every region: kept
    outlet_a = Box("outlet", 0.7, (130.0, 80.0, 160.0, 110.0))
    outlet_b = Box("outlet", 0.9, (131.0, 81.0, 161.0, 111.0))  # the same outlet from the other region: kept
    switch = Box("switch", 0.5, (131.0, 81.0, 161.0, 111.0))  # another class at the same place stays
    classes = ("switch", "outlet")
    looks = [Look(Region(100, 50, 112), classes, [outlet_a]), Look(Region(120, 60, 112), classes, [outlet_b, switch])]
    assert merged_with_looks([door, tiny, far], looks) == [door, far, outlet_b, switch]
    # A look for doors around the door replaces the frame's door with its own; a look for a window beside it, whose
    # region cuts the door, leaves the door the frame's.
    closer = Box("door", 0.8, (92.0, 42.0, 198.0, 398.0))
    assert merged_with_looks([door, tiny], [Look(Region(0, 0, 480), ("door", "window"), [closer])]) == [tiny, closer]
    assert merged_with_looks([door], [Look(Region(150, 100, 200), ("door", "window"), [])]) == [door]


def test_a_large_item_gets_the_most_context_that_fits_down_to_the_least() -> None:
    assert fitting_context((300.0, 200.0, 320.0, 230.0), WIDTH, HEIGHT, 4.0, 2.5) == 4.0  # 120 px: fits
    assert fitting_context((300.0, 100.0, 400.0, 250.0), WIDTH, HEIGHT, 4.0, 2.5) == pytest.approx(3.2)  # 150 px
    assert fitting_context((300.0, 100.0, 400.0, 300.0), WIDTH, HEIGHT, 4.0, 2.5) is None  # 200 px: 2.4 at most


class _Centred:
    """A stand-in model: one box of its first class in the middle of each crop, and the crops' sides."""

    def __init__(self, names: list[str], image_size_px: int) -> None:
        self.names, self.image_size_px, self.sides = dict(enumerate(names)), image_size_px, []

    def detect_batch(self, crops: list[np.ndarray]) -> list[list[Box]]:
        self.sides += [c.shape[0] for c in crops]
        s = self.image_size_px
        return [[Box(self.names[0], 0.9, (s * 0.4, s * 0.4, s * 0.6, s * 0.6))] for _ in crops]


def test_the_second_look_sends_each_kind_to_its_model_and_leaves_what_does_not_fit_to_the_frame() -> None:
    frame_model, roi_model = _Centred(["window", "door", "switch", "outlet"], 416), _Centred(["outlet", "switch"], 224)
    expected = [
        ("outlet", (300.0, 200.0, 320.0, 220.0)),  # 20 px: a square 80 px for the ROI model
        ("window", (100.0, 100.0, 200.0, 180.0)),  # 100 px: 150 px for the frame model
        ("door", (400.0, 0.0, 560.0, 400.0)),  # 400 px tall: 1.5 times does not fit the 480 px frame
    ]
    frame_boxes = [Box("door", 0.8, (402.0, 2.0, 558.0, 398.0)), Box("switch", 0.3, (305.0, 205.0, 315.0, 215.0))]
    image = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    merged = look_again(image, frame_boxes, expected, frame_model, roi_model)
    assert roi_model.sides == [224] and frame_model.sides == [416]  # one crop each, at each model's input
    by_class = {b.class_name: b.box_px for b in merged}
    assert set(by_class) == {"door", "outlet", "window"}  # the frame's guess of a switch in the outlet's square gone
    assert by_class["door"] == frame_boxes[0].box_px  # not looked at again: the frame's own
    assert by_class["outlet"] == pytest.approx((302.0, 202.0, 318.0, 218.0))  # the crop's middle fifth, mapped back
    assert by_class["window"] == pytest.approx((135.0, 125.0, 165.0, 155.0))
