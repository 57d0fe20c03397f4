"""Components a BIM holds more than once at one place: one physical object, however many items it lists.

An authoring tool may leave two instances of a family at the same place (Revit's "identical instances in the
same place" warning: a window pasted twice, a door placed again over itself), and an exporter writes both.
No camera tells them apart: a detector boxes the one object once (non-maximum suppression merges the rest), a
site holds it or does not. So items whose faces (:func:`app.bim.visibility.face_of`: a door's or window's
rectangle midway through its opening, a wall-mounted item's front) lie on one plane, facing one way (an
opening's filler either way: the same pane), of one kind, and overlap almost entirely (IoU of the rectangles
at least ``COINCIDENT_IOU``) are one *coincident group*: the BIM import warns about each, the BIM filter
confirms them together, the simulated site draws them installed or missing together.

Items that merely abut (casements one above another in an opening, 6-7 cm apart: the BIM filter's stacks)
or overlap in part are different objects and are never grouped: their rectangles' IoU is 0, or far under.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from app.bim.building import Component, component_kind
from app.bim.visibility import Face, face_of, fills_opening

COINCIDENT_IOU = 0.9
"""The IoU of two items' face rectangles from which they are one object. Duplicates overlap at 1 (to an
exporter's rounding); a duplicate whose family differs by a frame (0.82 against 0.86 m wide, same height)
still at 0.95. Distinct items never come near it: duplex's closest pairs of one kind on one plane, its stacked
0.82 x 0.76 m casements, overlap at 0 (faces 0.83 m apart, centre to centre); two items overlapping at 0.9
could not both be built."""
COINCIDENT_PLANE_M = 0.1
"""Faces this far apart along their normal lie on one plane: two families of one opening's filler put their
panes (a face midway through each one's depth) a few centimetres apart; a wall-mounted item on the other side
of a partition faces the other way."""
PARALLEL_COS = float(np.cos(np.radians(10.0)))  # normals within 10 degrees face one way


@dataclass(frozen=True)
class CoincidentGroup:
    """Items of the BIM at one place: their GUIDs (sorted) and the least IoU of their faces, pair by pair
    along the group's links (each member overlaps another at ``iou`` or more)."""

    guids: tuple[str, ...]
    iou: float

    def others(self, guid: str) -> tuple[str, ...]:
        """The group's GUIDs but ``guid``."""
        return tuple(g for g in self.guids if g != guid)


def face_iou(a: Component, b: Component) -> float:
    """IoU of the two components' face rectangles on their common plane; 0 unless of one kind
    (:func:`~app.bim.building.component_kind`), facing one way (either way for a door or window: the pane in
    the opening is the same) and with faces ``COINCIDENT_PLANE_M`` apart along the normal at most."""
    if component_kind(a.ifc_class) != component_kind(b.ifc_class):
        return 0.0
    return _face_iou(a, face_of(a, samples_per_side=1), b, face_of(b, samples_per_side=1))


def _face_iou(a: Component, fa: Face, b: Component, fb: Face) -> float:
    cos = float(fa.normal @ fb.normal)
    either_way = fills_opening(a) and fills_opening(b)
    if not (cos >= PARALLEL_COS or (either_way and cos <= -PARALLEL_COS)):
        return 0.0
    offset = fb.centre - fa.centre
    if abs(float(offset @ fa.normal)) > COINCIDENT_PLANE_M:
        return 0.0
    r, u = float(offset @ fa.right), float(offset[2])
    overlap_w = max(0.0, min(a.width_m / 2, r + b.width_m / 2) - max(-a.width_m / 2, r - b.width_m / 2))
    overlap_h = max(0.0, min(a.height_m / 2, u + b.height_m / 2) - max(-a.height_m / 2, u - b.height_m / 2))
    inter = overlap_w * overlap_h
    union = a.width_m * a.height_m + b.width_m * b.height_m - inter
    return inter / union if union > 0 else 0.0


def coincident_groups(components: Iterable[Component], iou_threshold: float = COINCIDENT_IOU) -> list[CoincidentGroup]:
    """The groups of two or more components at one place (faces on one plane, one kind, IoU of their
    rectangles at least ``iou_threshold``, linked pair by pair), sorted by their first GUID; items of
    different storeys are never grouped. A KD-tree over the face centres keeps a large model's pairs few:
    at IoU ``t`` each side's overlap holds ``t`` of the longer of the two sides, so the centres lie at most
    ``1 - t`` of the longer sides apart along each axis, and the longer sides are at most ``1 / t`` of either
    rectangle's: within ``(1 - t) / t`` of the largest diagonal, plus the plane's tolerance."""
    items = list(components)
    if len(items) < 2:
        return []
    faces = [face_of(c, samples_per_side=1) for c in items]
    diagonal = max(float(np.hypot(c.width_m, c.height_m)) for c in items)
    radius = (1.0 - iou_threshold) / iou_threshold * diagonal + COINCIDENT_PLANE_M
    parent = list(range(len(items)))

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    links = []
    for i, j in sorted(cKDTree(np.array([f.centre for f in faces])).query_pairs(radius)):
        a, b = items[i], items[j]
        if a.storey != b.storey or component_kind(a.ifc_class) != component_kind(b.ifc_class):
            continue
        iou = _face_iou(a, faces[i], b, faces[j])
        if iou >= iou_threshold:
            links.append((i, j, iou))
    for i, j, _ in links:
        parent[root(i)] = root(j)
    least: dict[int, float] = {}
    for i, _, iou in links:
        least[root(i)] = min(iou, least.get(root(i), 1.0))
    members: dict[int, list[str]] = {}
    for k, item in enumerate(items):
        members.setdefault(root(k), []).append(item.guid)
    groups = [CoincidentGroup(tuple(sorted(guids)), least[k]) for k, guids in members.items() if len(guids) > 1]
    return sorted(groups, key=lambda g: g.guids)


def group_of(groups: Sequence[CoincidentGroup]) -> dict[str, CoincidentGroup]:
    """Per GUID in one of ``groups``, its group."""
    return {guid: group for group in groups for guid in group.guids}


def coincident_warnings(components: Sequence[Component]) -> list[dict[str, Any]]:
    """One entry of ``Building.warnings`` per member of a coincident group: the BIM holds the object at its
    place more than once (worth cleaning in the authoring tool; an inspection judges the members alike)."""
    classes = {c.guid: c.ifc_class for c in components}
    return [
        {
            "guid": guid,
            "ifc_class": classes[guid],
            "message": f"at one place with {', '.join(group.others(guid))} (faces at IoU {group.iou:.2f}): the"
            " BIM holds one object more than once; inspections judge them alike",
        }
        for group in coincident_groups(components)
        for guid in group.guids
    ]
