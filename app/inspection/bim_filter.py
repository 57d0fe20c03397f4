"""BIM-based false detection filtering: localised boxes against the checklist items' rectangles on their walls.

The paper (IV-B, V-B.2): "The component location, dimensions, surface normal are used to calculate the
overlapping of localized values with ground truth in terms of IoU, and the components having IoU lower
than a threshold are filtered out" (Table II: the true switches at IoU 0.53-0.62, the false one at 0).

Here each checklist item's BIM rectangle is its face (:func:`app.bim.visibility.face_of`: centre, width,
height, horizontal normal). Like is compared with like: eq. 6 puts a detected box
(:class:`~app.inspection.localise.LocalisedBox`) at the lidar's D, the face of the wall ahead, while an
item's face may lie behind that face (a window's pane 18 cm into a 36 cm wall) or before it (a switch's
front); so for each item of the box's class that the camera sees it from (its line of sight to the box
within ``max_normal_angle_deg`` of the item's normal) the box is placed again on that item's face
(:func:`at_its_face`, the BIM's :func:`face_recess_m` added to D), and compared with it there: it must lie
near the face (``plane_tolerance_m``: the wall the lidar measured is the item's host wall where the BIM has
it), and its IoU with the item's rectangle is taken on the face.
Boxes and items are paired one to one by IoU (the Hungarian assignment, SciPy); a pair at IoU of at least
``iou_threshold`` confirms the item ``installed``, localised where it was placed on its face. Where the
lidar's ray toward a box stops well before the item (something between, which the camera sees over), the
box is compared with the item's face (or the part of it in view) projected into the image instead and,
confirmed, is not localised. A
box matching no
item is a ``false_detection`` (kept, listed apart). An item with no matching box is ``not_installed`` when
the goal's view of it was good, and ``needs_review`` when it was poor: its expected box in the image (the
BIM face projected from the camera's pose) covers less than ``min_coverage`` of the image, less than
``min_visible_share`` of its face is seen, or the box closest to it is of its class but under
``iou_threshold`` or ``min_confidence``.

Where the goal sees only part of an item (its ``visible_part``, :func:`app.bim.visibility.visible_part`:
the bounding rectangle, on the face, of the face samples in the image and unoccluded; a door behind a
guard rail, past the side of its opening), a detector boxes that part, not the whole outline: the box is
compared with that part's rectangle on the face, the item's position is the box's shifted by the BIM's
offset from that part's centre to the face's, and the view is good enough to call the item missing when
that part holds ``min_partial_share`` of the face. Items seen whole are judged as before.

Items of one class that abut on one plane, aligned (:func:`stacks`: casements one above another in one
opening, duplex's 0.82 x 0.76 m windows three to an opening, 6-7 cm apart), look like one item: a trained
model may box the run of them as one (duplex: the installation YOLOv3-tiny boxed a middle casement with the
one over it; matched to the middle one alone at IoU 0.62, it was placed 19-22 cm off). Each box is also
compared with the rectangle of each run of adjacent members (the part of it in the image); a box that
overlaps a run at ``iou_threshold`` or more, and better than it overlaps any one member, confirms that
run's members (each placed where the box's position puts it in the run), before the one-to-one pairing
of the other boxes and items. A run with a missing member is a different rectangle (a third smaller or
larger): the run that best fits the box is the one confirmed.

Items the BIM holds twice at one place (:mod:`app.bim.coincident`: one kind, faces on one plane at IoU 0.9 or
more; an instance pasted twice) are one object: a detector boxes it once, and the one-to-one pairing gives
that box to one of them. Each member of such a group takes the group's strongest verdict (a box confirming
one confirms all, each ``installed`` and localised against its own face; else doubt about one is doubt about
all), its reason naming its duplicates. In a stack such a place is one member (a run of three casements, the
middle one listed twice, is still a run of three). Items that abut or overlap in part are not grouped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from app.bim.building import Component, Element, component_kind
from app.bim.coincident import coincident_groups, group_of
from app.bim.visibility import Face, VisiblePart, face_of, fills_opening, inside_image, pixels_of, visible_part
from app.core.problems import InputError
from app.inspection.localise import FrontalFan, LocalisedBox, localise_on_plane
from app.inspection.stabilise import iou_matrix
from app.inspection.verdicts import ItemVerdict
from app.vision.camera import Camera

IOU_THRESHOLD = 0.5  # the paper's: Table II's true switches overlap their BIM rectangles at 0.53-0.62


@dataclass(frozen=True)
class FilterThresholds:
    """When a box confirms an item, and when a view is too poor to say an item is missing."""

    iou_threshold: float = IOU_THRESHOLD
    plane_tolerance_m: float = 0.25  # a box this far in front of or behind the item's face is on its wall
    max_normal_angle_deg: float = 75.0
    """The line of sight to a box may be this far off the item's normal: the goal planner's views reach 70
    degrees (`app.bim.goals.ARC_MAX_RAD`, `OPENING_MAX_OFF_NORMAL_RAD`), and the robot's pose at the goal and
    the fine manoeuvre's moves add a little."""
    min_coverage: float = 0.002  # expected box area over image area (a 57 x 43 px box in 1280 x 960)
    min_visible_share: float = 0.8  # of the item's face inside the image (and unoccluded, when known)
    min_partial_share: float = 0.4
    """Where the goal sees part of an item (a ``visible_part``), the share of its face that part must hold for
    a view with no box there to say the item is missing: what a detector still tells a door by, with a
    margin (the simulated one boxes an item from 35 % of its face in view: the BIM's part and the drawn
    site's differ by a few per cent); the goal planner's partial views see more
    (`app.bim.goals.PARTIAL_MIN_SHARE`, 0.45)."""
    min_confidence: float = 0.25


def rectangle_iou(box: LocalisedBox, item: Component, part: VisiblePart | None = None) -> float:
    """IoU of the localised box and the item's face (or ``part`` of it, in the face's plane coordinates), both
    as rectangles on the item's wall plane (its right and up axes); 0 when the box is off the plane. Callers
    check normals and classes."""
    face = face_of(item, samples_per_side=1)
    offset = box.centre_building_m - face.centre
    r, u = float(offset @ face.right), float(offset[2])
    (r0, r1), (u0, u1) = (part.right_m, part.up_m) if part else _whole(item)
    overlap_w = max(0.0, min(r + box.width_m / 2, r1) - max(r - box.width_m / 2, r0))
    overlap_h = max(0.0, min(u + box.height_m / 2, u1) - max(u - box.height_m / 2, u0))
    inter = overlap_w * overlap_h
    union = box.width_m * box.height_m + (r1 - r0) * (u1 - u0) - inter
    return inter / union if union > 0 else 0.0


def _whole(item: Component) -> tuple[tuple[float, float], tuple[float, float]]:
    return (-item.width_m / 2, item.width_m / 2), (-item.height_m / 2, item.height_m / 2)


def _facing(box: LocalisedBox, item: Component, eye: np.ndarray, thresholds: FilterThresholds) -> bool:
    """Whether the camera at ``eye`` sees the item's face from within ``max_normal_angle_deg`` of its normal
    along the line of sight to ``box``: the horizontal direction from the box back to the camera, not the
    camera's heading (eq. 6 gives every box of a view the heading as its normal, and a goal past the side
    of a door's opening, 70 degrees off its normal, looks at the door along that line)."""
    toward_eye = np.array([eye[0] - box.centre_building_m[0], eye[1] - box.centre_building_m[1], 0.0])
    length = float(np.linalg.norm(toward_eye))
    if length < 1e-9:
        return False
    cos_angle = float(np.clip(toward_eye @ face_of(item, samples_per_side=1).normal / length, -1.0, 1.0))
    return math.degrees(math.acos(cos_angle)) <= thresholds.max_normal_angle_deg


def _on_plane(box: LocalisedBox, item: Component, thresholds: FilterThresholds) -> bool:
    """Whether ``box``, placed on the item's face by the lidar's D and the BIM's recess, lies near that face:
    the wall the lidar measured is the item's host wall where the BIM has it."""
    face = face_of(item, samples_per_side=1)
    return abs(float((box.centre_building_m - face.centre) @ face.normal)) <= thresholds.plane_tolerance_m


@dataclass(frozen=True)
class ExpectedView:
    """What the goal's camera should see of an item from the BIM: its face's box in the image (None when
    behind the camera), the box's area over the image's, and the share of the face in view."""

    box_px: tuple[float, float, float, float] | None
    coverage: float
    visible_share: float


def expected_view(item: Component, camera: Camera, T_building_camera: np.ndarray) -> ExpectedView:
    """The item's BIM face projected from ``T_building_camera``: its box clipped to the image and the share
    of its sample points in the image (occlusion is the caller's, through ``visible_share``)."""
    face = face_of(item)
    facing = float((T_building_camera[:3, 3] - face.centre) @ face.normal) > 0
    uv = pixels_of(np.vstack([face.corners, face.points]), T_building_camera, camera)[0]
    if not facing or not np.isfinite(uv).all():
        return ExpectedView(None, 0.0, 0.0)
    share = float(inside_image(uv[4:], camera).mean())
    box = _clipped_box(uv[:4], camera)
    if box is None:
        return ExpectedView(None, 0.0, share)
    area = (box[2] - box[0]) * (box[3] - box[1]) / (camera.width * camera.height)
    return ExpectedView(box, area, share)


def _clipped_box(uv: np.ndarray, camera: Camera) -> tuple[float, float, float, float] | None:
    """The box (x1, y1, x2, y2) around projected corners ``uv`` (N, 2) clipped to the image; None when nothing
    of it is left inside."""
    lo = np.clip(uv.min(axis=0), -0.5, [camera.width - 0.5, camera.height - 0.5])
    hi = np.clip(uv.max(axis=0), -0.5, [camera.width - 0.5, camera.height - 0.5])
    return None if (hi <= lo).any() else (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _part_box_px(
    item: Component, part: VisiblePart, camera: Camera, T_building_camera: np.ndarray
) -> tuple[float, float, float, float] | None:
    """The box in the image of ``part`` of the item's face (its corners projected, clipped to the image)."""
    face = face_of(item, samples_per_side=1)
    (r0, r1), (u0, u1) = part.right_m, part.up_m
    corners = [face.centre + r * face.right + np.array([0.0, 0.0, u]) for r in (r0, r1) for u in (u0, u1)]
    uv = pixels_of(np.array(corners), T_building_camera, camera)[0]
    return _clipped_box(uv, camera) if np.isfinite(uv).all() else None


def box_coverage(box_px: Sequence[float], camera: Camera) -> float:
    """The paper's coverage (V-C): a detected box's area over the image's."""
    x1, y1, x2, y2 = box_px
    return max(0.0, (x2 - x1) * (y2 - y1)) / (camera.width * camera.height)


STACK_GAP_M = 0.15
"""Items of one class this close edge to edge (a casement's frame and the transom between: duplex's stacked
casements 6-7 cm apart), their other edges aligned within ``STACK_ALIGN_M``, make a stack (:func:`stacks`)."""
STACK_ALIGN_M = 0.05


@dataclass(frozen=True)
class Stack:
    """A run of adjacent items of one class on one plane (:func:`stacks`), which a detector may box as one:
    its members and the item-like rectangle around them (``union``: the first member with the run's
    centre and size), against which a box is judged."""

    members: tuple[Component, ...]
    union: Component


def stacks(items: Sequence[Component], others: Sequence[Component] = ()) -> list[Stack]:
    """The runs of two or more adjacent items (one above another or side by side, their faces on one plane,
    within ``FACE_HIT_M``, facing one way, of one kind, ``STACK_GAP_M`` apart at most, aligned) that hold one
    of ``items`` at least; ``others`` (the storey's other components) may complete a run. Every contiguous
    run is listed (a stack of three gives two pairs and the three), each once. A place the BIM holds more
    than once (:func:`app.bim.coincident.coincident_groups`) is one member of a run: the item itself, else
    the first of its copies (the others are judged alike with it, :func:`_judged_alike`)."""
    pool = list({c.guid: c for c in [*items, *others]}.values())
    copies = group_of(coincident_groups(pool))
    found: dict[tuple[str, ...], Stack] = {}
    for item in items:
        face = face_of(item, samples_per_side=1)
        kind = component_kind(item.ifc_class)
        rects = {}
        places = {copies[item.guid].guids} if item.guid in copies else set()
        for other in pool:
            place = copies[other.guid].guids if other.guid in copies and other.guid != item.guid else None
            if place in places:
                continue
            f = face_of(other, samples_per_side=1)
            offset = f.centre - face.centre
            if component_kind(other.ifc_class) != kind or not _same_facing(f, face.normal):
                continue
            if abs(float(offset @ face.normal)) > FACE_HIT_M:
                continue
            if place is not None:
                places.add(place)
            r, u = float(offset @ face.right), float(offset[2])
            rects[other.guid] = (
                other,
                (r - other.width_m / 2, r + other.width_m / 2),
                (u - other.height_m / 2, u + other.height_m / 2),
            )
        for along in (1, 0):  # 1: a column (one above another), 0: a row (side by side)
            _, *own = rects[item.guid]
            line = [
                v
                for v in rects.values()
                if all(abs(a - b) <= STACK_ALIGN_M for a, b in zip(v[2 - along], own[1 - along], strict=True))
            ]
            line.sort(key=lambda v: v[1 + along][0])
            runs: list[list[tuple]] = [[line[0]]] if line else []
            for v in line[1:]:
                gap = v[1 + along][0] - runs[-1][-1][1 + along][1]
                if -STACK_ALIGN_M <= gap <= STACK_GAP_M:
                    runs[-1].append(v)
                else:
                    runs.append([v])
            for run in runs:
                for a in range(len(run)):
                    for b in range(a + 2, len(run) + 1):
                        members = run[a:b]
                        if item.guid in {m[0].guid for m in members}:
                            key = tuple(sorted(m[0].guid for m in members))
                            found.setdefault(key, _stack(item, face, members))
    return list(found.values())


def _stack(item: Component, face: Face, members: list[tuple]) -> Stack:
    """The stack of ``members`` (each ``(component, (r0, r1), (u0, u1))`` in ``item``'s face coordinates)."""
    r0, r1 = min(m[1][0] for m in members), max(m[1][1] for m in members)
    u0, u1 = min(m[2][0] for m in members), max(m[2][1] for m in members)
    rc, uc = (r0 + r1) / 2, (u0 + u1) / 2
    position = (
        np.asarray(item.position, float)
        + rc * face.right
        + np.array([0.0, 0.0, uc + item.height_m / 2 - (u1 - u0) / 2])
    )
    union = replace(item, guid=f"stack:{item.guid}", position=position, width_m=r1 - r0, height_m=u1 - u0)
    return Stack(tuple(m[0] for m in members), union)


def filter_by_bim(
    boxes: Sequence[LocalisedBox],
    items: Sequence[Component],
    camera: Camera,
    T_building_camera: np.ndarray,
    *,
    visible_share: Mapping[str, float] | None = None,
    visible_part: Mapping[str, VisiblePart] | None = None,
    recess_m: Mapping[str, float] | None = None,
    fan: FrontalFan | None = None,
    neighbours: Sequence[Component] = (),
    thresholds: FilterThresholds = FilterThresholds(),
) -> list[ItemVerdict]:
    """One verdict per checklist item of this goal (in ``items``' order), then one ``false_detection`` per
    box matching none. ``visible_share``: per item GUID, the share of its face unoccluded from this pose
    when the caller knows it (goal points do); otherwise only the image's edges count. ``visible_part``: per
    item GUID seen only in part, that part of the face as the camera looks at it (goal points give it where
    they see less than their ``min_coverage`` of it); the box is judged against it. ``recess_m``: per item
    GUID, :func:`face_recess_m` of it and its host wall; an item without one gets the host-less rule.
    ``fan``: the lidar's rays ahead, for the range toward each box (:func:`at_its_face`); ``neighbours``: the
    storey's other components (other goals' items: the casement below in the same opening) whose faces that
    ray may end on, besides ``items``."""
    others = [*items, *neighbours]
    eye = T_building_camera[:3, 3]
    recess = [(recess_m or {}).get(item.guid, face_recess_m(item, None)) for item in items]
    views = [expected_view(item, camera, T_building_camera) for item in items]
    parts = [(visible_part or {}).get(item.guid) for item in items]
    expected = [
        view.box_px if part is None else _part_box_px(item, part, camera, T_building_camera)
        for item, view, part in zip(items, views, parts, strict=True)
    ]
    iou = np.zeros((len(boxes), len(items)))
    placed: dict[tuple[int, int], LocalisedBox] = {}
    blocked: dict[tuple[int, int], float] = {}
    for i, box in enumerate(boxes):
        for j, item in enumerate(items):
            if box.class_name != component_kind(item.ifc_class) or not _facing(box, item, eye, thresholds):
                continue
            try:
                on_face = at_its_face(box, item, recess[j], camera, T_building_camera, fan, others=others)
            except InputError:  # the box's sides do not meet the item's plane before the camera: not that item
                continue
            if _on_plane(on_face, item, thresholds):
                placed[i, j] = on_face
                iou[i, j] = rectangle_iou(on_face, item, parts[j])
                continue
            ahead_m = _lidar_blocked_m(box, item, recess[j], T_building_camera, fan, thresholds)
            if ahead_m is not None and expected[j] is not None:
                in_image = float(iou_matrix([box.box_px], [expected[j]])[0, 0])
                if in_image >= thresholds.iou_threshold:  # a box merely overlapping it in the image is no evidence
                    blocked[i, j], iou[i, j] = ahead_m, in_image
    in_stack = _stack_matches(boxes, items, neighbours, placed, iou, camera, T_building_camera, thresholds)
    for j, (i, *_) in in_stack.items():
        iou[i, :], iou[:, j] = 0.0, 0.0  # the box is the stack's: neither it nor its members pair otherwise
    rows, cols = linear_sum_assignment(-iou) if iou.size else (np.array([], int), np.array([], int))
    matched = {int(j): int(i) for i, j in zip(rows, cols, strict=True) if iou[i, j] >= thresholds.iou_threshold}
    mine = {*matched.values(), *(i for i, *_ in in_stack.values())}
    theirs = _neighbours_boxes(boxes, items, neighbours, camera, T_building_camera, thresholds) - mine
    verdicts = []
    for j, item in enumerate(items):
        if j in in_stack and boxes[in_stack[j][0]].confidence >= thresholds.min_confidence:
            i, stack, stack_iou, part = in_stack[j]
            verdicts.append(_installed_in_stack(placed[i, j], item, stack, part, stack_iou, camera))
            continue
        if j in matched and boxes[matched[j]].confidence >= thresholds.min_confidence:
            i = matched[j]
            if (i, j) in blocked:
                verdicts.append(_seen_not_localised(boxes[i], item, float(iou[i, j]), blocked[i, j], camera))
            else:
                verdicts.append(_installed(placed[i, j], item, float(iou[i, j]), camera, parts[j]))
            continue
        view = views[j]
        share = min(view.visible_share, (visible_share or {}).get(item.guid, 1.0))
        if parts[j] is not None:  # judged from the part in view: good when that part is large enough
            view = replace(view, visible_share=1.0)
            share = 1.0 if parts[j].share >= thresholds.min_partial_share else parts[j].share
        near = [
            i
            for i in range(len(boxes))
            if (i not in matched.values() or matched.get(j) == i) and i not in theirs and iou[i, j] > 0
        ]
        verdicts.append(_unmatched(item, view, share, [(boxes[i], float(iou[i, j])) for i in near], thresholds))
    verdicts = _judged_alike(verdicts, items)
    # a matched box of too low a confidence is the item's needs_review evidence; a neighbour's is its own goal's
    used = mine | theirs
    for n, i in enumerate(i for i in range(len(boxes)) if i not in used):
        box = boxes[i]
        verdicts.append(
            ItemVerdict(
                f"false:{box.class_name}:{n}",
                "false_detection",
                box.confidence,
                box_coverage(box.box_px, camera),
                _xyz(box.centre_building_m),
                None,
                box.box_px,
                box.frame_seq,
                f"{box.class_name} at IoU under {thresholds.iou_threshold} with every checklist item",
            )
        )
    return verdicts


STATUS_RANK = {"installed": 2, "needs_review": 1}
"""Which verdict of a coincident group its members take: a box confirming one confirms all; else doubt about
one is doubt about all; else all are ``not_installed``."""


def _judged_alike(verdicts: list[ItemVerdict], items: Sequence[Component]) -> list[ItemVerdict]:
    """The verdicts of ``items`` (in their order), those of a coincident group
    (:func:`app.bim.coincident.coincident_groups`: the BIM holds one object at one place more than once) made
    alike: a detector boxes that object once and one box pairs with one item, so each member takes the
    group's strongest verdict (``STATUS_RANK``: the confirmed one's box, localised against its own face), its
    reason naming its duplicates; a member confirmed itself (a detector boxing each copy) says so too."""
    groups = group_of(coincident_groups(items))
    if not groups:
        return verdicts
    by_guid = {v.guid: v for v in verdicts}
    alike = []
    for item, verdict in zip(items, verdicts, strict=True):
        group = groups.get(item.guid)
        if group is None:
            alike.append(verdict)
            continue
        twins = ", ".join(group.others(item.guid))
        one_object = f"the BIM holds it again at its place as {twins} (faces at IoU {group.iou:.2f})"
        strongest = max((by_guid[g] for g in group.guids), key=lambda v: STATUS_RANK.get(v.status, 0))
        if STATUS_RANK.get(strongest.status, 0) <= STATUS_RANK.get(verdict.status, 0):
            alike.append(replace(verdict, reason=f"{verdict.reason}; {one_object}"))
            continue
        position = strongest.position_building_m
        error = None
        if position is not None and strongest.localisation_error_m is not None:
            error = float(np.linalg.norm(np.asarray(position) - face_of(item, samples_per_side=1).centre))
        reason = f"{one_object}; {strongest.status} as {strongest.guid}: {strongest.reason}"
        alike.append(replace(strongest, guid=item.guid, localisation_error_m=error, reason=reason))
    return alike


def _neighbours_boxes(
    boxes: Sequence[LocalisedBox],
    items: Sequence[Component],
    neighbours: Sequence[Component],
    camera: Camera,
    T_building_camera: np.ndarray,
    thresholds: FilterThresholds,
) -> set[int]:
    """The indices of ``boxes`` that another checklist item of the storey (one of ``neighbours`` not in
    ``items``: another goal's) explains: of its class, at IoU over the threshold in the image with its expected
    box, clipped to the image. Such a box is neither a false detection nor doubt about this goal's items (a
    window cut by the image's edge beside a missing one): that item is judged at its own goal."""
    guids = {item.guid for item in items}
    views = [
        (component_kind(other.ifc_class), view.box_px)
        for other in neighbours
        if other.guid not in guids and (view := expected_view(other, camera, T_building_camera)).box_px is not None
    ]
    if not boxes or not views:
        return set()
    iou = iou_matrix([box.box_px for box in boxes], [px for _, px in views])
    return {
        i
        for i, box in enumerate(boxes)
        if any(kind == box.class_name and iou[i, k] >= thresholds.iou_threshold for k, (kind, _) in enumerate(views))
    }


def _stack_matches(
    boxes: Sequence[LocalisedBox],
    items: Sequence[Component],
    neighbours: Sequence[Component],
    placed: Mapping[tuple[int, int], LocalisedBox],
    iou: np.ndarray,
    camera: Camera,
    T_building_camera: np.ndarray,
    thresholds: FilterThresholds,
) -> dict[int, tuple[int, Stack, float, VisiblePart]]:
    """Per index of ``items`` confirmed as a member of a stack (:func:`stacks`) boxed as one: the box's index,
    the stack, their IoU on the face and the stack's part in the image it was judged against
    (:func:`~app.bim.visibility.visible_part` without occluders). A box goes to the stack it overlaps most,
    when at least ``iou_threshold`` and more than it overlaps any one member (``iou``, boxes x items, for this
    goal's; a neighbour's own rectangle for the others: one window's box beside a missing one is that window's);
    best pairs first, each box and item once."""
    index = {item.guid: j for j, item in enumerate(items)}
    candidates = []
    for stack in stacks(items, neighbours):
        goal_members = [index[m.guid] for m in stack.members if m.guid in index]
        part = visible_part(stack.union, T_building_camera, camera, None)
        if part is None:
            continue
        for i in range(len(boxes)):
            placements = [placed[i, j] for j in goal_members if (i, j) in placed]
            if len(placements) < len(goal_members):
                continue  # not of the stack's class, not facing it, or off its plane
            overlap = rectangle_iou(placements[0], stack.union, None if part.is_whole(stack.union) else part)
            alone = [rectangle_iou(placements[0], m) for m in stack.members if m.guid not in index]
            if overlap >= thresholds.iou_threshold and overlap > max(*alone, *(iou[i, j] for j in goal_members)):
                candidates.append((overlap, i, stack, goal_members, part))
    chosen: dict[int, tuple[int, Stack, float, VisiblePart]] = {}
    taken: set[int] = set()
    for overlap, i, stack, goal_members, part in sorted(candidates, key=lambda c: -c[0]):
        if i not in taken and not any(j in chosen for j in goal_members):
            taken.add(i)
            chosen.update({j: (i, stack, overlap, part) for j in goal_members})
    return chosen


def _installed_in_stack(
    box: LocalisedBox, item: Component, stack: Stack, part: VisiblePart, iou: float, camera: Camera
) -> ItemVerdict:
    """``item`` confirmed by ``box`` (placed on its face) around the run ``stack``, of which the image holds
    ``part``: it lies where the box's centre, that part's, puts it by the BIM's offset from there to its own."""
    union, face = face_of(stack.union, samples_per_side=1), face_of(item, samples_per_side=1)
    r, u = part.centre_m
    part_centre = union.centre + r * union.right + np.array([0.0, 0.0, u])
    centre = box.centre_building_m + (face.centre - part_centre)
    others = ", ".join(m.guid for m in stack.members if m.guid != item.guid)
    return _confirmed(
        item,
        box,
        centre,
        face,
        camera,
        f"{box.class_name} at IoU {iou:.2f} with the run of {len(stack.members)} {box.class_name}s it stands in"
        f" (with {others}), boxed as one",
    )


def _confirmed(
    item: Component, box: LocalisedBox, centre: np.ndarray, face: Face, camera: Camera, reason: str
) -> ItemVerdict:
    """``item`` ``installed``, confirmed by ``box`` and localised at ``centre`` (its error: the distance to the
    centre of ``face``, the item's BIM face)."""
    return ItemVerdict(
        item.guid,
        "installed",
        box.confidence,
        box_coverage(box.box_px, camera),
        _xyz(centre),
        float(np.linalg.norm(centre - face.centre)),
        box.box_px,
        box.frame_seq,
        reason,
    )


def _lidar_blocked_m(
    box: LocalisedBox,
    item: Component,
    recess_m: float,
    T_building_camera: np.ndarray,
    fan: FrontalFan | None,
    thresholds: FilterThresholds,
) -> float | None:
    """How far before the item's face the lidar's ray toward ``box`` stopped, when that is farther than its
    host wall's face and the plane tolerance (something stands between: a counter before a floor-length
    window, which the camera sees over); None otherwise, or without a ray that way."""
    hit = None if fan is None else fan.return_toward(box.centre_building_m - T_building_camera[:3, 3])
    if hit is None:
        return None
    face = face_of(item, samples_per_side=1)
    ahead_m = float((hit - face.centre) @ face.normal)
    return ahead_m if ahead_m > max(recess_m, 0.0) + thresholds.plane_tolerance_m else None


def _seen_not_localised(box: LocalisedBox, item: Component, iou: float, ahead_m: float, camera: Camera) -> ItemVerdict:
    """An item confirmed in the image alone: the box against the BIM face projected from the camera's pose,
    since the lidar's ray toward it stopped ``ahead_m`` before it (no range, so neither position nor error)."""
    return ItemVerdict(
        item.guid,
        "installed",
        box.confidence,
        box_coverage(box.box_px, camera),
        None,
        None,
        box.box_px,
        box.frame_seq,
        f"{box.class_name} at IoU {iou:.2f} with the BIM face in the image; not localised: the lidar's ray"
        f" toward it stops {ahead_m:.2f} m before it",
    )


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def face_recess_m(item: Component, host: Element | None) -> float:
    """How far the item's face (:func:`~app.bim.visibility.face_of`: a door's or window's leaf, a wall-mounted
    item's front) lies behind the face of its host wall on the side it faces, the plane the lidar's D
    measures; negative when in front of it (a switch's front, its depth before the wall). From the host's
    triangles that face the item's way (within 10 degrees) and span its centre along the wall (any facing
    one when none does: a wall drawn in pieces around the opening), the one farthest out; without such a
    host, an opening's leaf is taken flush with its own depth's middle and a mounted item as standing on
    the face."""
    face = face_of(item, samples_per_side=1)
    fallback = item.depth_m / 2.0 if fills_opening(item) else -item.depth_m
    if host is None or not len(host.faces):
        return fallback
    triangles = np.asarray(host.vertices, dtype=float)[np.asarray(host.faces)] - face.centre  # (T, 3, 3)
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    along = triangles @ face.right  # (T, 3): where each corner is along the wall
    facing = (lengths > 1e-12) & (normals @ face.normal > np.cos(np.radians(10.0)) * np.maximum(lengths, 1e-12))
    spanning = (along.min(axis=1) <= 1e-6) & (along.max(axis=1) >= -1e-6)
    planes = (triangles[:, 0] @ face.normal)[facing & spanning if (facing & spanning).any() else facing]
    return float(planes.max()) if len(planes) else fallback


def at_its_face(
    box: LocalisedBox,
    item: Component,
    recess_m: float,
    camera: Camera,
    T_building_camera: np.ndarray,
    fan: FrontalFan | None = None,
    others: Sequence[Component] = (),
) -> LocalisedBox:
    """``box`` localised again on its item's face (:func:`~app.inspection.localise.localise_on_plane`: each
    edge of the face at its own depth, so an oblique view is placed and sized exactly), the face's plane
    from the lidar and the BIM. With ``fan``, the lidar's ray toward the box (the paper's "frontal ray" to
    the object): where the item's face reaches down to the lidar's height (a door's leaf, a floor-length
    window, a low outlet) that ray hits the item itself, so its return lies on the face; where it ends on
    the face of one of ``others`` (the storey's other items, of this goal or another: the pane of the
    window below in a stack of casements, :func:`_face_hit`), the item's face lies where the BIM has it
    from that one's; else it hits the host wall below or beside it, whose face lies ``recess_m`` before the
    item's (:func:`face_recess_m`). Without a fan (or no return that way), eq. 6's depth D along the
    camera's axis is taken as the wall's face. Where the ray (toward the box, or the frontal one D came from)
    went on through the rectangle of one of ``others`` and returned from beyond it (an opening whose window
    is not installed: no pane to stop it), or neither returned and the ray toward the box crossed such a
    rectangle (it left the building there, :func:`_unreturned_end`; D, the fan's fullest depth, may then be
    a wall's beside the opening at another depth), the face is where that ray crossed the opening's plane
    (:func:`_through_opening`). A camera not facing the item's face leaves the box as it was."""
    face = face_of(item, samples_per_side=1)
    R, eye = T_building_camera[:3, :3], T_building_camera[:3, 3]
    if float(R[:, 2] @ face.normal) > -1e-6:
        return box
    on_wall_face = eye + box.depth_m * R[:, 2]
    behind_m = recess_m
    hit = None if fan is None else fan.return_toward(box.centre_building_m - eye)
    ray_end = hit if hit is not None or fan is None else fan.return_toward(R[:, 2])  # else the frontal ray's
    if hit is not None:
        lidar_z = float(fan.T_building_lidar[2, 3])
        below = _face_hit(hit, item, others)
        if abs(lidar_z - float(face.centre[2])) <= item.height_m / 2.0:
            behind_m, ray_end = 0.0, None  # on the item itself
        elif below is not None:
            behind_m, ray_end = float((below.centre - face.centre) @ face.normal), None
        on_wall_face = hit
    if ray_end is None and fan is not None:
        ray_end = _unreturned_end(fan, box.centre_building_m - eye)
    through = None if ray_end is None else _through_opening(fan.T_building_lidar[:3, 3], ray_end, item, others)
    if through is not None:
        on_wall_face, opening = through
        behind_m = float((opening.centre - face.centre) @ face.normal)
    on_item_face = on_wall_face - behind_m * face.normal
    return localise_on_plane(
        box.class_name, box.confidence, box.box_px, on_item_face, face.normal, camera, T_building_camera, box.frame_seq
    )


FACE_HIT_M = 0.05  # a lidar return this near another item's face plane, within its rectangle, is on it
NO_RETURN_M = 1000.0  # a ray without a return is followed this far: beyond any opening it may have gone out of


def _unreturned_end(fan: FrontalFan, direction_building: np.ndarray) -> np.ndarray | None:
    """Far along the lidar's ray toward ``direction_building`` when it has no return (it left the building
    through an opening whose window is missing, or met nothing within range), for :func:`_through_opening`;
    None when that ray returned or lies outside the fan."""
    ray = fan.ray_toward(direction_building)
    if ray is None or np.isfinite(ray[1]):
        return None
    return fan.T_building_lidar[:3, 3] + NO_RETURN_M * ray[0]


def _same_facing(face: Face, normal: np.ndarray) -> bool:
    return float(face.normal @ normal) > np.cos(np.radians(10.0))


def _through_opening(
    origin: np.ndarray, end: np.ndarray, item: Component, others: Sequence[Component]
) -> tuple[np.ndarray, Face] | None:
    """Where the lidar's ray from ``origin`` to its return ``end`` crossed the face of one of ``others`` but
    ``item`` facing its way, inside its BIM rectangle, and went on more than ``FACE_HIT_M`` beyond it (the
    opening of a window or door that is not there), with that face; None when it crossed none so."""
    normal = face_of(item, samples_per_side=1).normal
    for other in others:
        if other.guid == item.guid:
            continue
        face = face_of(other, samples_per_side=1)
        ahead, beyond = float((origin - face.centre) @ face.normal), float((end - face.centre) @ face.normal)
        if not _same_facing(face, normal) or ahead <= 0.0 or beyond >= -FACE_HIT_M:
            continue
        crossing = origin + (end - origin) * ahead / (ahead - beyond)
        offset = crossing - face.centre
        if abs(offset @ face.right) <= other.width_m / 2.0 and abs(offset[2]) <= other.height_m / 2.0:
            return crossing, face
    return None


def _face_hit(hit: np.ndarray, item: Component, others: Sequence[Component]) -> Face | None:
    """The face (:func:`~app.bim.visibility.face_of`) of the first of ``others`` but ``item`` facing its way
    (within 10 degrees) whose BIM rectangle the lidar's return ``hit`` lies on (within ``FACE_HIT_M`` of its
    plane); None when it lies on none (the host wall's face, or nothing the BIM holds)."""
    normal = face_of(item, samples_per_side=1).normal
    for other in others:
        if other.guid == item.guid:
            continue
        face = face_of(other, samples_per_side=1)
        offset = hit - face.centre
        if (
            _same_facing(face, normal)
            and abs(offset @ face.normal) <= FACE_HIT_M
            and abs(offset @ face.right) <= other.width_m / 2.0
            and abs(offset[2]) <= other.height_m / 2.0
        ):
            return face
    return None


def _installed(
    box: LocalisedBox, item: Component, iou: float, camera: Camera, part: VisiblePart | None = None
) -> ItemVerdict:
    """The item confirmed by ``box``; seen in ``part`` only, it lies where the box is shifted by the BIM's
    offset from that part's centre to the face's."""
    face = face_of(item, samples_per_side=1)
    centre, against = box.centre_building_m, "the BIM rectangle"
    if part is not None:
        r, u = part.centre_m
        centre = centre - r * face.right - np.array([0.0, 0.0, u])
        size = f"{part.width_m:.2f} x {part.height_m:.2f} m, {part.share:.0%}"
        against = f"the part of the BIM rectangle in view ({size})"
    return _confirmed(item, box, centre, face, camera, f"{box.class_name} at IoU {iou:.2f} with {against}")


def _unmatched(
    item: Component,
    view: ExpectedView,
    visible_share: float,
    near: list[tuple[LocalisedBox, float]],
    thresholds: FilterThresholds,
) -> ItemVerdict:
    """``needs_review`` for a poor view or a doubtful box near the item, else ``not_installed``."""
    if view.box_px is None or view.coverage < thresholds.min_coverage:
        reason = f"seen too small: expected coverage {view.coverage:.4f} under {thresholds.min_coverage}"
    elif visible_share < thresholds.min_visible_share:
        reason = f"poorly seen: {visible_share:.0%} of its face in view, under {thresholds.min_visible_share:.0%}"
    elif near:
        box, iou = max(near, key=lambda pair: pair[1])
        reason = (
            f"a {box.class_name} at IoU {iou:.2f}, confidence {box.confidence:.2f}: confirming needs IoU"
            f" {thresholds.iou_threshold} and confidence {thresholds.min_confidence}"
        )
    else:
        return ItemVerdict(
            item.guid,
            "not_installed",
            0.0,
            view.coverage,
            None,
            None,
            None,
            None,
            "no consistent detection at a good view",
        )
    best = max(near, key=lambda pair: pair[1])[0] if near else None
    return ItemVerdict(
        item.guid,
        "needs_review",
        best.confidence if best else 0.0,
        view.coverage,
        _xyz(best.centre_building_m) if best else None,
        None,
        best.box_px if best else None,
        best.frame_seq if best else None,
        reason,
    )


def unreachable(items: Sequence[Component], reason: str) -> list[ItemVerdict]:
    """The verdicts of items whose goal the robot never reached (``reason``: why, from navigation)."""
    return [ItemVerdict(item.guid, "unreachable", 0.0, 0.0, None, None, None, None, reason) for item in items]
