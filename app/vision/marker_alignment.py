"""A planar marker's image homography from every edge of its tags: dense alignment of the tags' known images.

A tag detector places each corner from the four edge lines of its tag's black square; a marker's tags show
far more than that, every black/white transition of their known codes. The tags' official images are drawn
where the detected corners' homography puts them in the undistorted camera image (``marker_template``),
blurred as the camera blurs, and aligned to it by the enhanced correlation coefficient
(``cv2.findTransformECCWithMask``: a homography, free of gain and offset), which weighs all of those edges.
The camera's blur is not known: a sharp template fitted to a blurred image shrinks each black square (a
blurred convex corner fades), so the template is blurred by each of ``TEMPLATE_BLUR_PX`` and the best
correlating alignment is kept. Only the printed tags count: what lies around and between them (a backing
board, the background) is not known.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from app.vision.tag_images import CELLS_BLACK_SQUARE, CELLS_WITH_BORDER, tag_cells

UPSAMPLE = 8  # texels per tag cell of the drawn tag images
SUPERSAMPLE = 4  # the template is drawn this many times finer than the image, then averaged down
MASK_INSET_PX = 3.0  # the template counts from this far inside each printed tag's outer edge (work pixels)
MIN_CELL_PX = 6.0  # larger tags are aligned on the image averaged down to about this many pixels per cell
CROP_MARGIN_PX = 6  # work pixels
TEMPLATE_BLUR_PX = (0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.7, 2.0)  # Gaussian sigmas tried (work pixels)
ECC_ITERATIONS = 60
ECC_EPSILON = 1e-7
# An alignment that moves a corner further than this from where the detector put it is not trusted.
MAX_CORNER_SHIFT_PX = 1.0


@dataclass(frozen=True)
class PlaneTag:
    """One tag of a planar marker in the marker's plane: ``A_plane_tag`` (2 x 3) maps the tag frame's
    (x, y) in metres to plane coordinates (a, b) in metres; ``size_m`` is its black square's edge."""

    id: int
    size_m: float
    A_plane_tag: np.ndarray

    def printed_corners(self, inset_m: float = 0.0) -> np.ndarray:
        """The printed tag's corners (4 x 2, plane metres), white border included, ``inset_m`` inside."""
        half_m = self.size_m * CELLS_WITH_BORDER / CELLS_BLACK_SQUARE / 2.0 - inset_m
        xy = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * half_m
        return xy @ self.A_plane_tag[:, :2].T + self.A_plane_tag[:, 2]


def marker_template(
    tags: Sequence[PlaneTag], H_image_plane: np.ndarray, size: tuple[int, int], inset_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(template, mask)``: the tags' official images (float32, 0 black .. 255 white) drawn through
    ``H_image_plane`` (plane metres to pixels) into an image of ``size`` (width, height), antialiased, and
    the mask (uint8) of its pixels ``inset_m`` inside some printed tag."""
    width, height = size
    fine = np.diag([SUPERSAMPLE, SUPERSAMPLE, 1.0])
    # Pixel centres are integers: a fine pixel's centre lies at (i + 0.5) / SUPERSAMPLE - 0.5 of the image's.
    fine[:2, 2] = (SUPERSAMPLE - 1) / 2.0
    drawn = np.full((height * SUPERSAMPLE, width * SUPERSAMPLE), -1.0, np.float32)
    mask = np.zeros((height, width), np.uint8)
    for tag in tags:
        cells = np.kron(tag_cells(tag.id), np.ones((UPSAMPLE, UPSAMPLE), np.uint8)).astype(np.float32)
        texel_m = tag.size_m / CELLS_BLACK_SQUARE / UPSAMPLE
        half_m = tag.size_m * CELLS_WITH_BORDER / CELLS_BLACK_SQUARE / 2.0
        # Texel (column j, row i) has its centre at tag (x, y) = -half + (j + 0.5, i + 0.5) * texel.
        A_tag_texel = np.array([[texel_m, 0.0, texel_m / 2 - half_m], [0.0, texel_m, texel_m / 2 - half_m], [0, 0, 1]])
        H = fine @ H_image_plane @ np.vstack((tag.A_plane_tag, (0.0, 0.0, 1.0))) @ A_tag_texel
        cv2.warpPerspective(cells, H, drawn.shape[::-1], drawn, cv2.INTER_LINEAR, cv2.BORDER_TRANSPARENT)
        inset = cv2.perspectiveTransform(tag.printed_corners(inset_m)[None], H_image_plane)[0]
        cv2.fillConvexPoly(mask, np.round(inset * 16).astype(np.int32), 255, cv2.LINE_8, 4)
    # Around the tags: white, as their borders (masked out, but the blur reaches a little inside).
    drawn[drawn < 0] = 255.0
    template = cv2.resize(drawn, (width, height), interpolation=cv2.INTER_AREA)
    return template, mask


def align_marker(
    ideal_image: np.ndarray, tags: Sequence[PlaneTag], H_image_plane: np.ndarray, corners_plane: np.ndarray
) -> np.ndarray | None:
    """``H_image_plane`` (plane metres to ideal pixels, 3 x 3) refined by aligning the tags' template to
    ``ideal_image`` (8-bit, undistorted); None if the alignment fails or moves one of ``corners_plane``
    (N x 2, plane metres) further than ``MAX_CORNER_SHIFT_PX`` from where ``H_image_plane`` puts it."""
    printed = np.concatenate([cv2.perspectiveTransform(t.printed_corners()[None], H_image_plane)[0] for t in tags])
    corners_px = cv2.perspectiveTransform(corners_plane[None], H_image_plane)[0]
    px_per_m = np.sqrt(cv2.contourArea(cv2.convexHull(printed.astype(np.float32))) / _printed_area_m2(tags))
    # Large tags are aligned on the image averaged down (as well, and faster): ``step`` pixels a work pixel.
    step = max(int(px_per_m * min(t.size_m for t in tags) / CELLS_BLACK_SQUARE // MIN_CELL_PX), 1)
    lo = np.maximum(np.floor(printed.min(axis=0)) - CROP_MARGIN_PX * step, 0).astype(int)
    hi = np.minimum(np.ceil(printed.max(axis=0)) + CROP_MARGIN_PX * step + 1, ideal_image.shape[::-1]).astype(int)
    width, height = (hi - lo) // step
    crop = ideal_image[lo[1] : lo[1] + height * step, lo[0] : lo[0] + width * step].astype(np.float32)
    crop = cv2.resize(crop, (width, height), interpolation=cv2.INTER_AREA) if step > 1 else crop
    # A work pixel averages step x step image pixels: its centre lies at step * i + (step - 1) / 2 of theirs.
    offset = (step - 1) / 2.0
    T_work_image = np.array([[1.0, 0.0, -lo[0] - offset], [0.0, 1.0, -lo[1] - offset], [0, 0, step]]) / step
    T_work_image[2, 2] = 1.0
    H_work_plane = T_work_image @ H_image_plane
    template, mask = marker_template(tags, H_work_plane, (width, height), MASK_INSET_PX * step / px_per_m)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, ECC_ITERATIONS, ECC_EPSILON)
    crop_mask = np.full(crop.shape, 255, np.uint8)
    best: tuple[float, np.ndarray] | None = None
    warp = np.eye(3, dtype=np.float32)
    for blur_px in TEMPLATE_BLUR_PX:  # each alignment starts from the one before: a few iterations each
        blurred = cv2.GaussianBlur(template, (0, 0), blur_px)
        try:
            rho, warp = cv2.findTransformECCWithMask(
                blurred, crop, mask, crop_mask, warp.copy(), cv2.MOTION_HOMOGRAPHY, criteria, 1
            )
        except cv2.error:
            continue
        if best is None or rho > best[0]:
            best = (rho, warp)
    if best is None:
        return None
    H = np.linalg.inv(T_work_image) @ best[1].astype(float) @ H_work_plane
    if np.max(np.linalg.norm(cv2.perspectiveTransform(corners_plane[None], H)[0] - corners_px, axis=1)) > (
        MAX_CORNER_SHIFT_PX
    ):
        return None
    return H / H[2, 2]


def _printed_area_m2(tags: Sequence[PlaneTag]) -> float:
    points = np.concatenate([t.printed_corners() for t in tags]).astype(np.float32)
    return float(cv2.contourArea(cv2.convexHull(points)))
