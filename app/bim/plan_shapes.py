"""An element's shapes in plan, for maps, collision checks and ray casts: its oriented box and its footprint.

Both come from the element's world mesh (metres, building frame). The box is upright (its third axis is z) and
turned to the smallest rectangle around the footprint; the footprint is the union of the mesh's triangles
projected on the floor (the whole element, top to bottom: a map that cuts a height band cuts the mesh itself),
so an L-shaped wall stays an L rather than becoming its bounding rectangle.
"""

from __future__ import annotations

import numpy as np
import shapely

from app.bim.building import Element
from app.geometry.obb import OrientedBoxes

MIN_TRIANGLE_AREA_M2 = 1e-10  # projected triangles smaller than this are edge-on faces and add no area


def _yaw_rad(points_xy: np.ndarray) -> float:
    """The direction of the first side of the minimum rotated rectangle around the points."""
    rectangle = shapely.MultiPoint(points_xy).minimum_rotated_rectangle
    if not isinstance(rectangle, shapely.Polygon):
        return 0.0
    coords = np.asarray(rectangle.exterior.coords)
    side = coords[1] - coords[0]
    return float(np.arctan2(side[1], side[0]))


def element_obb(element: Element) -> OrientedBoxes:
    """The element's upright oriented bounding box, as one box of `app.geometry.obb.OrientedBoxes`."""
    yaw = _yaw_rad(element.vertices[:, :2])
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    local = element.vertices @ R  # coordinates along the box's axes
    low, high = local.min(axis=0), local.max(axis=0)
    return OrientedBoxes(centres_m=(R @ ((low + high) / 2))[None], R=R[None], half_extents_m=((high - low) / 2)[None])


def element_footprint(element: Element) -> shapely.Polygon | shapely.MultiPolygon:
    """The element's footprint: the union of its triangles projected on the floor (empty for a flat sheet)."""
    triangles = element.vertices[element.faces][:, :, :2]
    edges = triangles[:, 1:] - triangles[:, :1]
    area = np.abs(edges[:, 0, 0] * edges[:, 1, 1] - edges[:, 0, 1] * edges[:, 1, 0]) / 2
    polygons = shapely.polygons(triangles[area > MIN_TRIANGLE_AREA_M2])
    footprint = shapely.union_all(polygons)
    return footprint if isinstance(footprint, shapely.Polygon | shapely.MultiPolygon) else shapely.Polygon()
