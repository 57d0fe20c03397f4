"""Adaptive quad decimation for one camera's stream of frames: detect as coarsely as the tags in view allow.

AprilTag 3 searches for quads on an image ``decimate`` times smaller and then refines each quad's edges on
the full image, so as long as a tag stays large in the decimated image its corners are as good as at the
configured (base) decimation (on the load benchmark's frames: 0.010 px median corner error at 2, 3, 4 and 5)
and the search costs about 1 / decimate^2. Consecutive frames of a robot's camera show the tags at about the
same size, so the next frame is searched at the coarsest decimation that keeps the smallest tag of this one
at least ``min_side_px`` on a side. What may be missed that way is a tag smaller than the ones seen, or one
new in view; hence:

- a frame at a coarser decimation that loses a tag the previous frame had is searched again at the base
  decimation (the tag left the view, or became too small: both are then settled);
- every ``full_every``-th frame is searched at the base decimation, so a new small tag is found within that
  many frames.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from app.vision.tags import DEFAULT_DECIMATE, TagDetection

MIN_SIDE_PX = 20.0  # a tag's shortest side in the decimated image: 2.5 pixels per cell of tag36h11's 8 x 8
MAX_DECIMATE = 6
FULL_EVERY = 10  # once a second at 10 fps


def shortest_side_px(detection: TagDetection) -> float:
    """The shortest of the four sides of a detected tag, in full-image pixels."""
    corners = detection.corners_px
    return float(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1).min())


@dataclass
class AdaptiveDecimation:
    """The decimation choice for one stream of frames (one robot's camera); not thread-safe."""

    base: float = DEFAULT_DECIMATE
    min_side_px: float = MIN_SIDE_PX
    max_decimate: int = MAX_DECIMATE
    full_every: int = FULL_EVERY
    _next: float = field(default=0.0, init=False)
    _seen: frozenset[int] = field(default=frozenset(), init=False)
    _since_full: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        self._next = self.base

    def decimation(self) -> float:
        """The decimation to search the next frame at."""
        return self.base if self._since_full + 1 >= self.full_every else self._next

    def detect(self, detect: Callable[[float], list[TagDetection]]) -> tuple[list[TagDetection], float]:
        """Run ``detect(decimate)`` on this frame as the policy says (once, or twice when a coarse search lost a
        tag), learn from what it found; the detections and the decimation that found them."""
        decimate = self.decimation()
        detections = detect(decimate)
        if decimate > self.base and not self._seen <= {d.id for d in detections}:
            decimate = self.base
            detections = detect(decimate)
        self.observe(detections, decimate)
        return detections, decimate

    def observe(self, detections: Sequence[TagDetection], decimate: float) -> None:
        """Learn the tags found in a frame searched at ``decimate``."""
        self._since_full = 0 if decimate <= self.base else self._since_full + 1
        self._seen = frozenset(d.id for d in detections)
        if not detections:
            self._next = self.base
            return
        smallest = min(shortest_side_px(d) for d in detections)
        coarsest = int(smallest // self.min_side_px)
        self._next = float(min(max(coarsest, self.base), self.max_decimate))
