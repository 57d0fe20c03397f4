"""Assembly sequence and the building plan it becomes (the first paper, section 3.3.2).

Blocks go bottom course first and along each course by arc length, so every block's supports are in
place before it. Each block takes nine instructions, the paper's pick-and-place::

    # c0b0 from block100
    Gripper 0                                    open
    Goto block100 0 0 A 0 0 0                    above the staged block, in its own marker frame
    Goto block100 0 0 -h/2 0 0 0                 down to its centre (marker frame on the top face)
    Gripper 1                                    close
    Shift 0 0 A 0 0 0                            lift
    Goto building x y z+A yaw 0 0                above the target, in the building frame
    Goto building x y z yaw 0 0                  down to place (block centre)
    Gripper 0                                    release
    Goto building x y z+A yaw 0 0                retreat

``A`` is the approach height (``approach_m``). A carry (lift to above the target) or a return (retreat to the
next block's approach) whose straight move would pass the tool within ``TRANSFER_MIN_M`` of the robot's A1
axis goes round it through ``Goto building`` waypoints (:func:`waypoints_around_base`). Staged blocks are
used in the order the design's staging area lists them; without one, marker ids 0, 1, 2, ... are assumed.
"""

from __future__ import annotations

import math

import numpy as np

from app.assembly.design import TITLE, StagedBlock, WallDesign
from app.assembly.layout import Layout
from app.assembly.plan_format import Comment, Goto, Gripper, Instruction, Plan, Shift
from app.assembly.site import DEFAULT_SITE, SiteGeometry, default_staging, site_for_wall
from app.core.problems import InputError
from app.geometry.transforms import T_from_xyzabc

APPROACH_M = 0.3
TRANSFER_MIN_M = 1.0  # a carry passing the tool closer than this to the A1 axis goes round it
TRANSFER_RADIUS_M = 1.1  # ... on an arc at least this far out (30 deg chords stay 1.06 m out)
_LEVEL = (0.0, 0.0, 0.0)


def assembly_sequence(layout: Layout) -> np.ndarray:
    """Block indices in building order: bottom course first, along each course by arc length."""
    return np.lexsort((layout.arc_m, layout.course))


def staged_blocks(design: WallDesign, count: int) -> tuple[StagedBlock, ...]:
    """The staged blocks the plan will use, one per wall block."""
    staging = design.staging or tuple(StagedBlock(i) for i in range(count))
    if len(staging) < count:
        raise InputError.at(
            TITLE, f"the wall needs {count} blocks, the staging area has {len(staging)}", "staging", "blocks"
        )
    return staging[:count]


def staged_poses(
    design: WallDesign, layout: Layout, approach_m: float = APPROACH_M, site: SiteGeometry = DEFAULT_SITE
) -> list[tuple[StagedBlock, np.ndarray]]:
    """The staged blocks the plan uses with their ``T_building_marker`` (marker frame on the top face, z
    up): where the design puts them, the others on the site's default staging area
    (:func:`app.assembly.site.default_staging`, refused when it has no room for them)."""
    staging = staged_blocks(design, len(layout))
    unplaced = [s for s in staging if s.position_m is None]
    slots = iter(default_staging(len(unplaced), design.block, (layout.names, layout.boxes()), approach_m, site))
    return [
        (s, next(slots) if s.position_m is None else T_from_xyzabc(s.position_m, (s.yaw_deg or 0.0, 0.0, 0.0)))
        for s in staging
    ]


def waypoints_around_base(p_from_m: np.ndarray, p_to_m: np.ndarray, base_xy_m: np.ndarray) -> list[np.ndarray]:
    """Plan positions (x, y) to pass through between two tool positions whose straight move would take the
    wrist within :data:`TRANSFER_MIN_M` of the robot's A1 axis (at ``base_xy_m``), where the arm folds up
    against its joint limits: on an arc about the axis, at least :data:`TRANSFER_RADIUS_M` out, at most
    30 deg apart, the shorter way round. Empty when the straight move stays clear."""
    a, b = np.asarray(p_from_m[:2], float) - base_xy_m, np.asarray(p_to_m[:2], float) - base_xy_m
    d = b - a
    t = float(np.clip(-np.dot(a, d) / max(float(np.dot(d, d)), 1e-12), 0.0, 1.0))
    if np.linalg.norm(a + t * d) >= TRANSFER_MIN_M:
        return []
    start, turn = math.atan2(a[1], a[0]), math.atan2(b[1], b[0]) - math.atan2(a[1], a[0])
    turn = (turn + math.pi) % (2 * math.pi) - math.pi
    radius = max(TRANSFER_RADIUS_M, (float(np.linalg.norm(a)) + float(np.linalg.norm(b))) / 2)
    n = max(2, math.ceil(abs(math.degrees(turn)) / 30.0))
    angles = start + turn * np.arange(1, n) / n
    return [base_xy_m + radius * np.array([math.cos(x), math.sin(x)]) for x in angles]


def _via(design: WallDesign, p_from: np.ndarray, p_to: np.ndarray, base_xy: np.ndarray | None, yaw: float) -> list:
    """``Goto`` steps (building frame, at the higher of the two heights, turned to ``yaw``) around the base."""
    if base_xy is None:
        return []
    z = max(float(p_from[2]), float(p_to[2])) * 1000
    points = waypoints_around_base(p_from, p_to, base_xy)
    return [Goto(design.frame, (float(x) * 1000, float(y) * 1000, z), (yaw, 0.0, 0.0)) for x, y in points]


def generate_plan(
    design: WallDesign, layout: Layout, approach_m: float = APPROACH_M, site: SiteGeometry | None = DEFAULT_SITE
) -> Plan:
    """The building plan for a laid-out design (see the module doc for the steps of one block). With a
    ``site``, a carry or a return whose straight move would pass the wrist close by the robot's A1 axis
    goes round it (:func:`waypoints_around_base`), the staged blocks where the design or the site's
    default staging area has them (unknown: straight moves)."""
    if not (math.isfinite(approach_m) and approach_m > 0):
        raise InputError.at(TITLE, "must be a positive number of metres", "approach_m")
    order = assembly_sequence(layout)
    staging = staged_blocks(design, len(order))
    names = layout.names
    up_mm = approach_m * 1000
    grasp_mm = -design.block.height_m / 2 * 1000
    base_xy, picks = None, [None] * len(order)
    if site is not None:
        try:
            picks = [
                T[:3, 3] + [0.0, 0.0, approach_m]
                for _, T in staged_poses(design, layout, approach_m, site_for_wall(layout.boxes(), site))
            ]
            base_xy = site.T_building_base[:2, 3]
        except InputError:  # the site has no room for the staging area: straight moves
            pass
    entries: list[Comment | Instruction] = []
    order_list = order.tolist()
    for k, (block_index, staged) in enumerate(zip(order_list, staging, strict=True)):
        x, y, z = (float(v) * 1000 for v in layout.centres_m[block_index])
        yaw = math.degrees(float(layout.yaw_rad[block_index]))
        above = Goto(design.frame, (x, y, z + up_mm), (yaw, 0.0, 0.0))
        above_m = np.array([x, y, z + up_mm]) / 1000
        carry = [] if picks[k] is None else _via(design, picks[k], above_m, base_xy, yaw)
        back = (
            []
            if k + 1 >= len(order_list) or picks[k + 1] is None
            else _via(design, above_m, picks[k + 1], base_xy, yaw)
        )
        entries += [
            Comment(f"{names[block_index]} from {staged.frame}"),
            Gripper(False),
            Goto(staged.frame, (0.0, 0.0, up_mm), _LEVEL),
            Goto(staged.frame, (0.0, 0.0, grasp_mm), _LEVEL),
            Gripper(True),
            Shift((0.0, 0.0, up_mm), _LEVEL),
            *carry,
            above,
            Goto(design.frame, (x, y, z), (yaw, 0.0, 0.0)),
            Gripper(False),
            above,
            *back,
        ]
    return Plan(tuple(entries))
