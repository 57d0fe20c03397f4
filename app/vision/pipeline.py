"""The per-frame pose estimator: image in, every tag's and every known bundle's pose out.

This is what the pose worker calls on each frame; it is the detector plus a little arithmetic (corner
undistortion, IPPE, LM), so it costs only a few percent more than detection alone.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from app.core.problems import InputError
from app.vision.bundles import TagBundle
from app.vision.camera import Camera
from app.vision.decimation import AdaptiveDecimation
from app.vision.poses import BundlePose, TagPose, estimate_bundle_pose, estimate_tag_poses, ideal_corners
from app.vision.tags import DEFAULT_DECIMATE, Backend, TagDetection, TagDetector


@dataclass(frozen=True)
class FramePoses:
    """What one frame shows: detections, per-tag poses, bundle poses, and the time it took (ms)."""

    detections: list[TagDetection]
    tags: list[TagPose]
    bundles: list[BundlePose]
    elapsed_ms: float = 0.0
    image_size: tuple[int, int] = field(default=(0, 0))  # (width, height) in pixels
    decimate: float = 0.0  # the quad decimation that found the detections

    def to_json(self) -> dict[str, Any]:
        """The JSON form of ``insitu tags detect`` (transforms 4x4 in metres)."""
        return {
            "tags": [
                {
                    "id": t.id,
                    "T_camera_tag": t.T_camera_tag.tolist(),
                    "reprojection_rms_px": t.reprojection_rms_px,
                    "ambiguous": t.ambiguous,
                }
                for t in self.tags
            ],
            "bundles": [
                {
                    "name": b.name,
                    "T_camera_bundle": b.T_camera_bundle.tolist(),
                    "reprojection_rms_px": b.reprojection_rms_px,
                    "tag_ids": list(b.tag_ids),
                    "ambiguous": b.ambiguous,
                }
                for b in self.bundles
            ],
            "elapsed_ms": self.elapsed_ms,
        }


def decode_image(image: bytes | np.ndarray, gray: bool = True, loc: tuple[str | int, ...] = ("image",)) -> np.ndarray:
    """An 8-bit grayscale (``gray``) or BGR array from JPEG/PNG bytes, a gray array or a BGR array.

    Empty or undecodable bytes are an :class:`InputError` at ``loc`` (the upload's field), never OpenCV's error.
    """
    if isinstance(image, bytes | bytearray | memoryview):
        flags = cv2.IMREAD_GRAYSCALE if gray else cv2.IMREAD_COLOR
        if len(image) == 0:
            raise InputError.at("Invalid image", "empty: no image bytes", *loc)
        try:
            decoded = cv2.imdecode(np.frombuffer(image, np.uint8), flags)
        except cv2.error:
            decoded = None
        if decoded is None:
            raise InputError.at("Invalid image", "not a JPEG or PNG image", *loc)
        return decoded
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise InputError.at("Invalid image", "expected an 8-bit gray or BGR image", *loc)
    if (image.ndim == 2) == gray:
        return image
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if gray else cv2.COLOR_GRAY2BGR)


def decode_gray(image: bytes | np.ndarray, loc: tuple[str | int, ...] = ("image",)) -> np.ndarray:
    """The grayscale the tags are found in (:func:`decode_image`)."""
    return decode_image(image, gray=True, loc=loc)


class FramePoseEstimator:
    """Tag and bundle poses per frame for one camera. A tag's size (black-square edge, metres) is its
        bundle's, else its entry in ``tag_sizes_m``, else ``tag_size_m``. By default the corner points are
        undistorted; ``undistort_image`` undistorts the whole frame first (more accurate, slower; detections'
        corners are then in ideal pixels). ``decimate`` is the detector's quad decimation; a stream of frames
        from one camera may instead pass its own ``AdaptiveDecimation`` to ``process``; ``second_look`` follows each
        decimated search with one at decimate 1 around small dark blobs it did not explain (the far tags a decimated
        search misses, ``app.vision.small_tags``), and ``pinpoint`` finds each tag again at decimate 1 on a crop around
    it, so its pose is as precise as a search at decimate 1 would make it. One instance per thread."""

    def __init__(
        self,
        camera: Camera,
        tag_size_m: float,
        bundles: Sequence[TagBundle] = (),
        backend: Backend = "apriltag",
        decimate: float = DEFAULT_DECIMATE,
        threads: int = 1,
        tag_sizes_m: Mapping[int, float] | None = None,
        undistort_image: bool = False,
        second_look: bool = False,
        pinpoint: bool = False,
    ) -> None:
        if not tag_size_m > 0:
            raise InputError.at("Invalid tag size", "must be a positive length in metres", "tag_size_m")
        self.camera = camera
        self.tag_size_m = float(tag_size_m)
        self.bundles = list(bundles)
        self.detector = TagDetector(
            backend, decimate=decimate, threads=threads, second_look=second_look, pinpoint=pinpoint
        )
        self._detectors = {self.detector.decimate: self.detector}
        self._sizes_m = {**(tag_sizes_m or {}), **{t.id: t.size_m for b in self.bundles for t in b.tags}}
        # Optionally detect in the undistorted image: a distorted lens bends tag edges, which the detector
        # fits as straight lines (biasing corners by ~0.1-0.3 px towards the image corners); one remap
        # with a precomputed map costs a few milliseconds per frame.
        self._undistort_map = None
        if undistort_image and camera.has_distortion:
            size = (camera.width, camera.height)
            self._undistort_map = cv2.initUndistortRectifyMap(camera.K, camera.dist, None, camera.K, size, cv2.CV_16SC2)
        self._pose_camera = camera.ideal() if self._undistort_map is not None else camera

    def detect(self, gray: np.ndarray, decimate: float) -> list[TagDetection]:
        """The tags in ``gray`` found with quad decimation ``decimate`` (one long-lived detector each)."""
        if decimate not in self._detectors:
            base = self.detector
            self._detectors[decimate] = TagDetector(
                base.backend, base.family, decimate, base.threads, base.second_look, base.pinpoint
            )
        return self._detectors[decimate].detect(gray)

    def process(self, image: bytes | np.ndarray, decimation: AdaptiveDecimation | None = None) -> FramePoses:
        """Detect (at this estimator's decimation, or as the stream's ``decimation`` chooses), then estimate
        every tag's pose and every bundle seen in ``image``."""
        start = time.perf_counter()
        gray = decode_gray(image)
        if gray.shape != (self.camera.height, self.camera.width):
            raise InputError.at(
                "Invalid image",
                f"image is {gray.shape[1]}x{gray.shape[0]}, camera is {self.camera.width}x{self.camera.height}",
                "image",
            )
        if self._undistort_map is not None:
            gray = cv2.remap(gray, *self._undistort_map, cv2.INTER_LINEAR)
        camera = self._pose_camera
        if decimation is None:
            detections, decimate = self.detector.detect(gray), self.detector.decimate
        else:
            detections, decimate = decimation.detect(lambda d: self.detect(gray, d))
        corners = ideal_corners(detections, camera)
        tags = estimate_tag_poses(detections, camera, self.tag_size_m, self._sizes_m, corners)
        bundles = [
            pose
            for bundle in self.bundles
            if (pose := estimate_bundle_pose(detections, camera, bundle, tags, corners)) is not None
        ]
        elapsed_ms = (time.perf_counter() - start) * 1e3
        return FramePoses(detections, tags, bundles, elapsed_ms, (gray.shape[1], gray.shape[0]), decimate)
