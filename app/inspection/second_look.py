"""Where the detector looks again at a goal's items: where the BIM expects each one from the camera's pose.

The frame's model shrinks a 1280 x 960 frame to 416 px, where an outlet framed from 2 m is 14 px tall and not
found, and it misses duplex's upper casements in the whole frame (seed 0: four of them). Each of the goal's
items the camera shows, at its BIM face's box from the pose the robot believes it has
(:func:`~app.inspection.bim_filter.expected_view`), is a region the detector looks at again on a crop of its
own (:mod:`app.detection.roi`: the ROI model for switches, outlets and boards, the frame's model for doors and
windows), where both find them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.bim.building import Component, component_kind
from app.inspection.bim_filter import expected_view
from app.vision.camera import Camera


def boxes_to_look_at(
    items: Sequence[Component], camera: Camera, T_building_camera: np.ndarray
) -> list[tuple[str, tuple[float, float, float, float]]]:
    """Each of ``items`` that ``camera`` at ``T_building_camera`` shows at least partly: its kind
    (``component_kind``) and expected box (``camera``'s pixels)."""
    looks = []
    for item in items:
        box = expected_view(item, camera, T_building_camera).box_px
        if box is not None:
            looks.append((component_kind(item.ifc_class), box))
    return looks
