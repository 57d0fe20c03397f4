"""Tag36h11 detection in grayscale frames, with AprilTag 3 (``apriltag-python``) or OpenCV's aruco module.

Both backends report the four corners in the same order, the AprilTag 3 one: in the tag frame (x right,
y down, z into the tag, seen from the front) they are ``TAG_CORNERS_UNIT * size_m / 2``, i.e. bottom-left,
bottom-right, top-right, top-left; on screen they wrap counter-clockwise. Corners are in observed
(distorted) pixels; ``poses`` undistorts them.

The AprilTag 3 detector object is not thread-safe and must not be created and dropped at will: one
long-lived detector per thread and configuration is kept here and shared by every ``TagDetector``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Literal

import apriltag
import cv2
import numpy as np

from app.core.problems import InputError
from app.vision.small_tags import pinpoint_decimate, pinpointed, second_look
from app.vision.tag_images import FAMILY

Backend = Literal["apriltag", "aruco"]
BACKENDS: tuple[Backend, ...] = ("apriltag", "aruco")
BORDER_MARGIN_PX = 3.0
DEFAULT_DECIMATE = 2.0  # quad decimation: every tag of the paper's set-ups is found at 2

# Corner order of every detection, in units of half the tag size, in the tag frame (z = 0).
TAG_CORNERS_UNIT = np.array([[-1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, -1.0, 0.0]])


def tag_corners(size_m: float) -> np.ndarray:
    """The four corners (4 x 3, metres) of a tag of black-square edge ``size_m`` in its own frame."""
    return TAG_CORNERS_UNIT * (size_m / 2.0)


@dataclass(frozen=True)
class TagDetection:
    """One tag seen in a frame: ``corners_px`` (4 x 2, observed pixels) in ``TAG_CORNERS_UNIT`` order;
    ``decision_margin`` is the detector's confidence (AprilTag 3's margin; 0 for aruco)."""

    id: int
    corners_px: np.ndarray
    hamming: int = 0
    decision_margin: float = 0.0

    @property
    def center_px(self) -> np.ndarray:
        return self.corners_px.mean(axis=0)


ARUCO_TO_APRILTAG_CORNERS = [1, 0, 3, 2]
_thread_state = threading.local()


def _apriltag_detector(family: str, decimate: float, threads: int) -> apriltag.apriltag:
    """This thread's long-lived AprilTag 3 detector for one configuration."""
    cache = getattr(_thread_state, "apriltag", None)
    if cache is None:
        cache = _thread_state.apriltag = {}
    key = (family, decimate, threads)
    if key not in cache:
        cache[key] = apriltag.apriltag(family, threads=threads, decimate=decimate, maxhamming=1, refine_edges=True)
    return cache[key]


def _aruco_detector() -> cv2.aruco.ArucoDetector:
    """This thread's OpenCV aruco detector for tag36h11, with sub-pixel corner refinement (on rendered
    frames with known corners, aruco's own and its AprilTag-style refinements are off by up to 1 px)."""
    detector = getattr(_thread_state, "aruco", None)
    if detector is None:
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
        detector = _thread_state.aruco = cv2.aruco.ArucoDetector(dictionary, params)
    return detector


def _inside(corners_px: np.ndarray, width: int, height: int) -> bool:
    """Whether every corner lies at least ``BORDER_MARGIN_PX`` inside the image: a tag cut by the image
    border is sometimes "found" with a corner on the border, pixels away from the real one."""
    u, v = corners_px[:, 0], corners_px[:, 1]
    m = BORDER_MARGIN_PX
    return bool(u.min() >= m and v.min() >= m and u.max() <= width - 1 - m and v.max() <= height - 1 - m)


class TagDetector:
    """Finds tag36h11 tags in 8-bit grayscale images with the chosen backend.

    For AprilTag 3, ``decimate`` trades recall of small tags for speed (the quad search runs on an image
    that much smaller; edges are refined on the full one) and ``threads`` is its worker count; with
    ``second_look``, a decimated search is followed by one at decimate 1 around the dark blobs of a small
    tag's size it did not explain (``app.vision.small_tags``). The aruco backend has none of these.
    """

    def __init__(
        self,
        backend: Backend = "apriltag",
        family: str = FAMILY,
        decimate: float = DEFAULT_DECIMATE,
        threads: int = 1,
        second_look: bool = False,
        pinpoint: bool = False,
    ) -> None:
        if backend not in BACKENDS:
            raise InputError.at("Invalid tag detector", f"backend must be one of {list(BACKENDS)}", "backend")
        if family != FAMILY:
            raise InputError.at("Invalid tag detector", f"only the {FAMILY} family is supported", "family")
        if not decimate >= 1.0:
            raise InputError.at("Invalid tag detector", "decimate must be >= 1", "decimate")
        self.backend = backend
        self.family = family
        self.decimate = float(decimate)
        self.threads = int(threads)
        self.second_look = bool(second_look)
        self.pinpoint = bool(pinpoint)

    def detect(self, gray: np.ndarray) -> list[TagDetection]:
        """Every tag36h11 tag found in ``gray`` (H x W uint8) with its corners inside the image, by id."""
        gray = np.asarray(gray)
        if gray.ndim != 2 or gray.dtype != np.uint8:
            raise InputError.at("Invalid image", "expected an 8-bit grayscale image (H x W)", "image")
        if self.backend == "apriltag":
            gray = np.ascontiguousarray(gray)
            found = [(d, np.asarray(d["lb-rb-rt-lt"], dtype=float)) for d in self._apriltag().detect(gray)]
            if self.pinpoint:
                found = [self._pinpointed(gray, d, corners) for d, corners in found]
            if self.second_look and self.decimate > 1.0:
                ids = {int(d["id"]) for d, _ in found}
                full = _apriltag_detector(self.family, 1.0, self.threads).detect
                more = second_look(gray, [corners for _, corners in found], full, self.decimate)
                found += [(d, corners) for d, corners in more if int(d["id"]) not in ids]
            # AprilTag 3 puts the top-left pixel's centre at (0.5, 0.5); this project puts it at (0, 0).
            detections = [
                TagDetection(int(d["id"]), corners - 0.5, int(d["hamming"]), float(d["margin"])) for d, corners in found
            ]
        else:
            corners, ids, _ = _aruco_detector().detectMarkers(gray)
            # OpenCV's marker is the official image turned 180 degrees and its corners go clockwise from its
            # top-left: its (TL, TR, BR, BL) are the official (BR, BL, TL, TR).
            detections = (
                []
                if ids is None
                else [
                    TagDetection(int(i), c.reshape(4, 2)[ARUCO_TO_APRILTAG_CORNERS].astype(float))
                    for i, c in zip(ids.ravel(), corners, strict=True)
                ]
            )
        height, width = gray.shape
        return sorted((d for d in detections if _inside(d.corners_px, width, height)), key=lambda d: d.id)

    def _pinpointed(self, gray: np.ndarray, detection: dict, corners: np.ndarray) -> tuple[dict, np.ndarray]:
        """A tag this search found, found again on a crop at a finer decimation where one helps."""
        decimate = pinpoint_decimate(corners, self.decimate)
        if decimate >= self.decimate:
            return detection, corners
        return pinpointed(gray, detection, corners, _apriltag_detector(self.family, decimate, self.threads).detect)

    def _apriltag(self) -> apriltag.apriltag:
        return _apriltag_detector(self.family, self.decimate, self.threads)
