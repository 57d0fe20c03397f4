"""Second looks at full resolution after a decimated quad search: for the tags too small for it, and at each
tag it found, to pinpoint its corners.

AprilTag 3 at decimate 2 misses tags about 20 px across (their quads are 10 px in the decimated image), at
decimate 4 some up to 100 px (tilted ones); at decimate 1 it finds them but costs about 3x (10x). Small tags
show as compact dark blobs of a tag's size on a brighter surround, which a local-contrast threshold of a
quarter-size image finds in a fraction of the decimated search's time: only the blobs of a size the search may
miss, not inside a tag already found, are searched again, each on a crop of the full image at decimate 1.

A decimated search also places corners less well: AprilTag 3 refines each quad's edges on the full image, but
from a quad fitted in the decimated one, and on a block marker's 56 mm tags the streamed base camera's pose was
5 mm off at decimate 3 (2 mm at decimate 2). Searching a crop around each found tag again at decimate 1,
or for a large tag at the decimation that keeps it 48 px on a side (``pinpointed``), gives its corners as a
whole-image search at decimate 1 does (0.014 px median apart on the load benchmark's hard frames) for a few per
cent of that search's time, since tags cover little of a frame.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import cv2
import numpy as np

# Blob sizes, in pixels of the full image: the black square of a tag the decimated search may miss (up to
# MAX_SIDE_PER_DECIMATE_PX times the decimation: 60 px at decimate 2, 120 px at 4).
MIN_SIDE_PX = 12.0
MAX_SIDE_PER_DECIMATE_PX = 30.0
CONTRAST = 12  # grey levels below the local mean for a pixel to count as dark
SHRINK = 4  # blobs are looked for in an image this many times smaller (noise averaged, 1/16 of the pixels)
MEAN_WINDOW_PX = 9  # in the shrunk image: about twice the largest black square it looks for
MIN_FILL = 0.25  # of its bounding box a tag's dark pixels cover at least (a tilted, turned tag's black border)
MAX_ASPECT = 5.0  # a tag tilted up to ~80 degrees
MARGIN = 0.6  # a crop reaches this fraction of the blob's size beyond it on every side (white border, blur)
MAX_CROPS = 24  # a cluttered frame gets at most this many second looks (largest blobs first)
CROP_BORDER_PX = 3.0  # a tag found with a corner this close to its crop's edge may be a larger one cut by it
# A found tag's crop reaches this fraction of its size, plus PINPOINT_PAD_PX, beyond its corners: its white
# border (an eighth of the black square) and the blur around it.
PINPOINT_MARGIN = 0.25
PINPOINT_PAD_PX = 4.0
# A found tag is found again at the coarsest decimation that keeps its shortest side this long (decimate 1 under
# 96 px, 2 under 144 px, ...): a quad this large is fitted as well as at decimate 1, and a large tag's crop at
# decimate 1 would cost more than the search.
PINPOINT_MIN_SIDE_PX = 48.0


def candidate_boxes(
    gray: np.ndarray, found_corners: Sequence[np.ndarray], decimate: float = 2.0
) -> list[tuple[int, int, int, int]]:
    """Crops ``(x0, y0, x1, y1)`` (full-image pixels, exclusive ends) around dark blobs of a size that a
    search at ``decimate`` may miss, which no tag in ``found_corners`` (each 4 x 2 pixels) covers."""
    small = cv2.resize(gray, (gray.shape[1] // SHRINK, gray.shape[0] // SHRINK), interpolation=cv2.INTER_AREA)
    mean = cv2.blur(small, (MEAN_WINDOW_PX, MEAN_WINDOW_PX))
    dark = cv2.compare(cv2.subtract(mean, small), CONTRAST, cv2.CMP_GE)
    count, _, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
    x, y, w, h, area = (stats[1:, i].astype(float) for i in range(5))
    side = np.maximum(w, h)
    keep = (
        (side >= MIN_SIDE_PX / SHRINK)
        & (side <= MAX_SIDE_PER_DECIMATE_PX * decimate / SHRINK)
        & (area >= MIN_FILL * w * h)
        & (np.maximum(w, h) <= MAX_ASPECT * np.minimum(w, h))
    )
    centres = np.column_stack((x + w / 2, y + h / 2)) * SHRINK
    covered = np.zeros(count - 1, bool)
    for corners in found_corners:
        lo, hi = corners.min(axis=0) - 2.0, corners.max(axis=0) + 2.0
        covered |= np.all((centres >= lo) & (centres <= hi), axis=1)
    boxes = []
    height, width = gray.shape
    for i in np.flatnonzero(keep & ~covered)[np.argsort(-side[keep & ~covered])][:MAX_CROPS]:
        reach = side[i] * SHRINK * (0.5 + MARGIN)  # full-image pixels from the blob's centre
        cx, cy = centres[i]
        boxes.append(
            (
                max(int(cx - reach), 0),
                max(int(cy - reach), 0),
                min(int(np.ceil(cx + reach)) + 1, width),
                min(int(np.ceil(cy + reach)) + 1, height),
            )
        )
    return boxes


def _found_in_crop(
    gray: np.ndarray, box: tuple[int, int, int, int], detect_full: Callable[[np.ndarray], list[dict]]
) -> list[tuple[dict, np.ndarray]]:
    """What ``detect_full`` finds well inside the crop ``box`` of ``gray``: each raw detection and its
    ``lb-rb-rt-lt`` corners in the full image (AprilTag's pixel convention)."""
    x0, y0, x1, y1 = box
    out = []
    for d in detect_full(np.ascontiguousarray(gray[y0:y1, x0:x1])):
        corners = np.asarray(d["lb-rb-rt-lt"], float)
        if corners.min() >= CROP_BORDER_PX and np.all(
            corners.max(axis=0) <= (x1 - x0 - CROP_BORDER_PX, y1 - y0 - CROP_BORDER_PX)
        ):
            out.append((d, corners + np.array([x0, y0])))
    return out


def second_look(
    gray: np.ndarray,
    found_corners: Sequence[np.ndarray],
    detect_full: Callable[[np.ndarray], list[dict]],
    decimate: float = 2.0,
) -> list[tuple[dict, np.ndarray]]:
    """Each tag that ``detect_full`` (AprilTag 3 at decimate 1 on a crop) finds well inside a crop around a
    candidate blob (``candidate_boxes`` after a search at ``decimate``): its raw detection and its
    ``lb-rb-rt-lt`` corners in the full image (AprilTag's pixel convention)."""
    return [
        found
        for box in candidate_boxes(gray, found_corners, decimate)
        for found in _found_in_crop(gray, box, detect_full)
    ]


def pinpoint_decimate(corners: np.ndarray, search_decimate: float) -> float:
    """The decimation to find a tag (``corners``, 4 x 2 pixels) of a search at ``search_decimate`` again at: the
    coarsest whole one that keeps its shortest side ``PINPOINT_MIN_SIDE_PX`` long, 1 at least, and at most the
    search's own (then it needs no pinpointing)."""
    shortest_px = float(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1).min())
    return float(min(max(shortest_px // PINPOINT_MIN_SIDE_PX, 1.0), search_decimate))


def pinpointed(
    gray: np.ndarray, detection: dict, corners: np.ndarray, detect_again: Callable[[np.ndarray], list[dict]]
) -> tuple[dict, np.ndarray]:
    """A tag a decimated search found (its raw ``detection`` and ``lb-rb-rt-lt`` ``corners``, AprilTag's pixel
    convention), found again by ``detect_again`` (AprilTag 3 at ``pinpoint_decimate``) on a crop of ``gray``
    around it: its detection and corners there; as it was if the crop does not show it whole."""
    reach = PINPOINT_MARGIN * float(np.ptp(corners, axis=0).max()) + PINPOINT_PAD_PX
    height, width = gray.shape
    x0, y0 = np.maximum(np.floor(corners.min(axis=0) - reach), 0).astype(int)
    x1, y1 = np.minimum(np.ceil(corners.max(axis=0) + reach) + 1, (width, height)).astype(int)
    for again, again_corners in _found_in_crop(gray, (int(x0), int(y0), int(x1), int(y1)), detect_again):
        if again["id"] == detection["id"]:
            return again, again_corners
    return detection, corners
