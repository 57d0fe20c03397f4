"""Official tag36h11 images: the printable pattern whose detections follow the AprilTag 3 tag frame.

An official tag36h11 image is 10 x 10 cells: a one-cell white border around the 8 x 8 black square (the
square's edge is the tag size) with the 6 x 6 data bits inside. OpenCV's ``DICT_APRILTAG_36h11`` marker
image is the same pattern turned 180 degrees (checked against the AprilTag 3 library's own
``apriltag_to_image`` in the tests), so the official image is OpenCV's turned back, with the white border.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from app.core.problems import InputError

FAMILY = "tag36h11"
TAG36H11_COUNT = 587
CELLS_WITH_BORDER = 10  # white border + black border + 6 data bits + black border + white border
CELLS_BLACK_SQUARE = 8


def check_tag_id(tag_id: int, *loc: str | int) -> int:
    """``tag_id`` if it is a tag36h11 id, else ``InputError`` at ``loc``."""
    if isinstance(tag_id, bool) or not isinstance(tag_id, int) or not 0 <= tag_id < TAG36H11_COUNT:
        raise InputError.at("Invalid tag id", f"tag36h11 ids are 0..{TAG36H11_COUNT - 1}", *loc)
    return tag_id


@lru_cache(maxsize=1024)
def _cells(tag_id: int) -> np.ndarray:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, CELLS_BLACK_SQUARE)
    official = np.pad(np.rot90(marker, 2), 1, constant_values=255)
    official.setflags(write=False)
    return official


def tag_cells(tag_id: int) -> np.ndarray:
    """The official image of ``tag_id`` at one pixel per cell (10 x 10, uint8, 0 black / 255 white)."""
    return _cells(check_tag_id(tag_id))


def tag_image(tag_id: int, size_px: int) -> np.ndarray:
    """The official image of ``tag_id``, ``size_px`` pixels across including the white border (uint8)."""
    if isinstance(size_px, bool) or not isinstance(size_px, int) or size_px < CELLS_WITH_BORDER:
        raise InputError.at("Invalid tag image size", f"must be an integer >= {CELLS_WITH_BORDER}", "size_px")
    return cv2.resize(tag_cells(tag_id), (size_px, size_px), interpolation=cv2.INTER_NEAREST)
