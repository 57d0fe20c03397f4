"""The pipeline at one goal point: stabilise the detector's frames, localise what is stable, filter it by the BIM.

The second paper's Fig. 6 in order: the installation model's detections over the frames taken at a goal
point are stabilised (moving average, K-means: :mod:`app.inspection.stabilise`), every stable box is placed
in the building by eqs. 6-7 at the lidar's frontal range (:mod:`app.inspection.localise`), and the placed
boxes are compared with the goal's checklist items by IoU on their wall planes
(:mod:`app.inspection.bim_filter`). What comes out is one verdict per item and one per false detection;
the mission (:func:`app.inspection.mission.visit_goal`) then calls
:func:`app.inspection.manoeuvre.fine_manoeuvre` on the stable boxes of the goal's items, and this again from
the fine goal.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from app.bim.building import Component
from app.bim.goals import facing
from app.bim.visibility import Occluders, VisiblePart, visible_part
from app.inspection.bim_filter import FilterThresholds, filter_by_bim
from app.inspection.localise import FrontalFan, LocalisedBox, depth_from_frontal_range_m, localise
from app.inspection.stabilise import (
    DEFAULT_METHOD,
    MIN_SUPPORT,
    DetectedFrame,
    StabilisationMethod,
    StableBox,
    stabilise,
)
from app.inspection.verdicts import ItemVerdict
from app.vision.camera import Camera


@dataclass(frozen=True)
class GoalInspection:
    """What one goal point found: the verdicts (items in checklist order, then false detections), the
    stable boxes, their placement in the building, and the depth of the wall in front (metres)."""

    verdicts: list[ItemVerdict]
    stable: list[StableBox]
    localised: list[LocalisedBox]
    depth_m: float


def inspect_goal(
    frames: Sequence[DetectedFrame],
    frontal_ranges_m: Sequence[float],
    items: Sequence[Component],
    camera: Camera,
    T_building_camera: np.ndarray,
    T_lidar_camera: np.ndarray,
    *,
    visible_share: Mapping[str, float] | None = None,
    occluders: Occluders | None = None,
    recess_m: Mapping[str, float] | None = None,
    fan: FrontalFan | None = None,
    neighbours: Sequence[Component] = (),
    method: StabilisationMethod = DEFAULT_METHOD,
    min_support: float = MIN_SUPPORT,
    thresholds: FilterThresholds = FilterThresholds(),
) -> GoalInspection:
    """The verdicts on ``items`` from ``frames`` taken standing at one pose, ``frontal_ranges_m`` the lidar's
    ray 0 at each frame (their median is D), ``T_building_camera`` eq. 7's chain at the goal and
    ``T_lidar_camera`` the camera in the lidar's frame (the mounts, the PTZ's tilt included: D is then the
    wall's distance along the tilted axis, :func:`~app.inspection.localise.depth_from_frontal_range_m`);
    ``recess_m``: per item GUID, how far its face lies behind its host wall's
    (:func:`app.inspection.bim_filter.face_recess_m`); ``fan``: the lidar's rays ahead, for the range toward
    each box once matched; ``occluders``: the building as a ray-casting scene, with which an item the
    camera sees only in part (:func:`app.bim.visibility.visible_part`: a strip hidden by the side of its
    opening, its lower part by a guard rail) is judged from that part; ``neighbours``: the
    storey's other components whose faces that range may end on
    (:func:`~app.inspection.bim_filter.filter_by_bim`). A door or window is judged by the face the
    camera looks at (goal points may see it from either side of its wall: :func:`app.bim.goals.sides_of`)."""
    items = [facing(item, T_building_camera[:3, 3]) for item in items]
    neighbours = [facing(other, T_building_camera[:3, 3]) for other in neighbours]
    parts: dict[str, VisiblePart] = {}
    for item in items if occluders is not None else ():
        part = visible_part(item, T_building_camera, camera, occluders)
        if part is not None and not part.is_whole(item):
            parts[item.guid] = part
    stable = stabilise(frames, method=method, min_support=min_support)
    depth_m = depth_from_frontal_range_m(frontal_ranges_m, T_lidar_camera)
    localised = [
        localise(b.class_name, b.confidence, b.box_px, depth_m, camera, T_building_camera, b.frame_seq) for b in stable
    ]
    verdicts = filter_by_bim(
        localised,
        items,
        camera,
        T_building_camera,
        visible_share=visible_share,
        visible_part=parts,
        recess_m=recess_m,
        fan=fan,
        neighbours=neighbours,
        thresholds=thresholds,
    )
    return GoalInspection(verdicts, stable, localised, depth_m)
