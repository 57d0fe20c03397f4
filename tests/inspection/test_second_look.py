"""Where the detector looks again at a goal's items: each one the camera shows, by kind, at its BIM face's box."""

from __future__ import annotations

import numpy as np
import pytest

from app.bim.building import Component
from app.inspection.bim_filter import expected_view
from app.inspection.second_look import boxes_to_look_at
from app.vision.camera import Camera

CAMERA = Camera(np.array([[1000.0, 0, 640], [0, 1000.0, 480], [0, 0, 1]]), np.zeros(5), 1280, 960)
T_BUILDING_CAMERA = np.array([[0.0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 1.0], [0, 0, 0, 1]])
"""The camera at (0, 0, 1) looking along building +x (camera z), its image's rows down (camera y = -z)."""


def wall_item(guid: str, ifc_class: str, size_m: float, x_m: float, y_m: float = 0.0) -> Component:
    """A square item on the wall ``x_m`` ahead, its face toward the camera, centred at the camera's height."""
    position = np.array([x_m, y_m, 1.0 - size_m / 2])
    return Component(guid, ifc_class, guid, "Flat", position, size_m, size_m, 0.02, np.array([-1.0, 0, 0]))


def test_each_item_in_view_is_looked_at_by_kind_where_the_bim_puts_it() -> None:
    outlet = wall_item("outlet", "IfcOutlet", 0.08, 2.0)  # 40 px tall, straight ahead
    door = wall_item("door", "IfcDoor", 0.9, 2.0, y_m=0.5)  # to the left of it
    behind = wall_item("behind", "IfcOutlet", 0.08, -2.0)  # behind the camera
    aside = wall_item("aside", "IfcSwitchingDevice", 0.08, 2.0, y_m=-3.0)  # 1.5 m right of the image
    boxes = boxes_to_look_at([outlet, door, behind, aside], CAMERA, T_BUILDING_CAMERA)
    assert boxes == [
        (kind, expected_view(c, CAMERA, T_BUILDING_CAMERA).box_px) for kind, c in [("outlet", outlet), ("door", door)]
    ]
    (u0, v0, u1, v1) = boxes[0][1]
    assert np.allclose([(u0 + u1) / 2, (v0 + v1) / 2, v1 - v0], [640, 480, 40], atol=1.0)
    assert boxes[1][1][2] == pytest.approx(640 - 1000 * 0.05 / 2.0, abs=1.0)  # its right edge 0.05 m left, 2 m on
