"""A mission in the pipeline's words: what the runner does at each goal point, with no database or robot API.

The mission runner (``workers.mission``) and ``insitu sim inspect`` share this core. A mission is a checklist's
components, storey by storey, their goal points (``app.bim.goals.goal_points``, in visit order) and, per goal, a
visit: the robot is driven to the goal through an :class:`InspectionSite` (the Scout's gateway), takes a
window of frames with the installation model's detections and the lidar's frontal ranges, and
:func:`app.inspection.goal_point.inspect_goal` turns them into verdicts; then the fine manoeuvre (eqs. 8-12,
:func:`look_closely`) turns and moves the robot toward the view the goal was planned for and detects again,
until under 2 degrees and 5 cm. A goal the robot could not reach makes its items ``unreachable`` with
navigation's reason. The checklist's other tasks (defects, materials, PPE) are found in the same windows
(:func:`task_sightings`) and merged across goals (:func:`merged_findings`). What a visit decided is a
:class:`GoalOutcome`, which the runner stores before it drives on, so a mission resumes at the first goal
without one. The Scout takes no stairs: a mission's legs (:func:`region_legs`) are its storeys
(:func:`storey_legs`) and the parts of each it must be set down in, each from its own start.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import datetime
from functools import cached_property
from typing import Protocol

import numpy as np

from app.bim.building import Building, Component, Element
from app.bim.goals import Goal, GoalPlan, ViewingCamera, goal_points, storey_regions
from app.bim.goals import default_start as goals_start
from app.bim.maps import occupancy_grid
from app.bim.visibility import Occluders
from app.detection.detector import Box
from app.geometry.transforms import inv
from app.inspection.bim_filter import FilterThresholds, face_recess_m, unreachable
from app.inspection.findings import Finding, Sighting, merge_findings
from app.inspection.goal_point import GoalInspection, inspect_goal
from app.inspection.localise import FrontalFan, depth_along_axis_m, depth_from_frontal_range_m, localise
from app.inspection.manoeuvre import FineManoeuvre, fine_manoeuvre, manoeuvre_done
from app.inspection.ppe import WorkerPpe, locate_worker, workers_ppe
from app.inspection.report import (
    Evidence,
    FindingReport,
    ItemReport,
    WorkerPpeReport,
    finding_report,
    item_report,
    worker_report,
)
from app.inspection.stabilise import DetectedFrame, stabilise
from app.inspection.verdicts import ItemVerdict
from app.navigation.grid import OccupancyGrid
from app.robots.scout.drive import Pose2D
from app.vision.camera import Camera

X = np.array([1.0, 0.0, 0.0])  # a false detection has no BIM face: a placeholder normal
WINDOW_FRAMES = 15  # frames taken standing at a goal: the stabilisation window
FINE_STEPS = 3  # fine manoeuvres at most per goal: from a goal within the planner's reach, two suffice
DECIDED = frozenset({"installed", "not_installed"})
MISSION_THRESHOLDS = FilterThresholds(min_coverage=0.001)
"""The BIM filter's thresholds on a mission: an item under the camera's level (an outlet 0.25 m above the
floor) is framed only from far enough that it covers about 0.0015 of the image, a box of some 40 px, which
the installation model still finds; the default 0.002 left every such item ``needs_review``."""


def min_height_px(camera: Camera, thresholds: FilterThresholds = MISSION_THRESHOLDS) -> float:
    """The least height in pixels a goal may see an item at for the BIM filter to judge it: a square face
    that tall covers the filter's ``min_coverage`` of the image (a smaller view is ``needs_review``)."""
    return float(np.ceil(np.sqrt(thresholds.min_coverage * camera.width * camera.height)))


@dataclass(frozen=True)
class MissionPlanner:
    """Goal points of a mission's items on one storey of ``building`` for ``camera`` (the Scout's)."""

    building: Building
    storey: str
    grid: OccupancyGrid
    viewing: ViewingCamera

    @classmethod
    def of(cls, building: Building, storey: str, camera: Camera) -> MissionPlanner:
        viewing = ViewingCamera(camera, min_height_px=min_height_px(camera))
        return cls(building, storey, occupancy_grid(building, storey), viewing)

    def start_xy(self, items: Sequence[Component]) -> np.ndarray:
        """Where the Scout starts when none is known: the storey's main floor, nearest the items."""
        return goals_start(self.grid, self.viewing, items)

    def plan(self, items: Sequence[Component], start_xy: Sequence[float]) -> GoalPlan:
        """The items' goal points in visit order, each item framed at least ``min_height_px`` tall where it can
        be: a goal that shares a small item with a large one (a switch beside a door, framed for the door from
        2 m: 31 px, its expected box under the BIM filter's ``min_coverage``) would leave it ``needs_review``
        and the mission hanging on a second drive to decide it, so such an item gets its own goal (planned
        from the shared goal's pose, right after it; it stays where it was when none frames it better)."""
        plan = goal_points(self.building, items, self.grid, self.viewing, start_xy=start_xy, storey=self.storey)
        return replace(plan, goals=self._framed_large_enough(plan.goals, items))

    def _framed_large_enough(self, goals: Sequence[Goal], items: Sequence[Component]) -> list[Goal]:
        by_guid = {c.guid: c for c in items}
        alone = replace(self.viewing, sharing_radius_m=0.0)
        out: list[Goal] = []
        for goal in goals:
            small = [g for g in goal.items if goal.height_px.get(g, np.inf) < self.viewing.min_height_px]
            if not small or len(small) == len(goal.items):
                out.append(goal)
                continue
            own = goal_points(
                self.building, [by_guid[g] for g in small], self.grid, alone, start_xy=goal.pose[:2], storey=self.storey
            ).goals
            own = [g for g in own if min(g.height_px.values()) > max(goal.height_px[i] for i in g.items)]
            moved = {i for g in own for i in g.items}
            kept = [i for i in goal.items if i not in moved]
            coverage, height_px = {i: goal.coverage[i] for i in kept}, {i: goal.height_px[i] for i in kept}
            out.append(replace(goal, items=kept, coverage=coverage, height_px=height_px))
            out += own
        return out

    def recess_m(self, items: Sequence[Component]) -> dict[str, float]:
        """Per item, how far its face lies behind its host wall's face (:func:`face_recess_m`): what the BIM
        filter adds to the lidar's range D to localise a confirmed item on its own face."""
        hosts: dict[str, Element] = {e.guid: e for e in self.building.elements}
        return {c.guid: face_recess_m(c, hosts.get(c.host_guid or "")) for c in items}

    @cached_property
    def occluders(self) -> Occluders:
        """The building as one ray-casting scene: what hides part of an item from a goal's camera."""
        return Occluders(self.building.elements)

    def on_storey(self, items: Sequence[Component]) -> list[Component]:
        """The ones of ``items`` on the planner's storey (a goal's neighbours: :func:`visit_goal`)."""
        return [c for c in items if (c.storey or "") == self.storey]

    def closer(self, where_xy: Callable[[], Sequence[float]]) -> CloserGoals:
        """Goals for items on their own (no sharing), from where the robot stands then."""
        alone = replace(self.viewing, sharing_radius_m=0.0)

        def goals(items: Sequence[Component]) -> Sequence[Goal]:
            return goal_points(
                self.building, items, self.grid, alone, start_xy=where_xy(), storey=self.storey, travel="straight"
            ).goals

        return goals


def storey_legs(items: Sequence[Component]) -> list[tuple[str, list[Component]]]:
    """The items storey by storey, in the order their storeys first come: a Scout inspects one storey's
    items on its map and is carried to the next (it takes no stairs)."""
    legs: dict[str, list[Component]] = {}
    for item in items:
        legs.setdefault(item.storey or "", []).append(item)
    return list(legs.items())


@dataclass(frozen=True)
class Leg:
    """One leg of a mission: the items of one region of a storey (``region``, its index among
    :func:`~app.bim.goals.storey_regions`), inspected from ``start_xy``, where the Scout is set down (an
    operator carries it there, up the stairs or from the other flat)."""

    planner: MissionPlanner
    region: int
    start_xy: np.ndarray
    items: list[Component]

    def to_json(self) -> dict:
        """The leg as a mission's result tells it: storey, region index, start (m, building frame), items."""
        start = [round(float(v), 3) for v in self.start_xy]
        return {"storey": self.planner.storey, "region": self.region, "start_xy": start, "items": len(self.items)}


def region_legs(building: Building, items: Sequence[Component], camera: Camera) -> list[Leg]:
    """The items' legs: storey by storey (:func:`storey_legs`), one per region of the storey the items face
    (two flats joined only by their stairs are two legs), each starting at its region's start."""
    legs = []
    for storey, on_storey in storey_legs(items):
        planner = MissionPlanner.of(building, storey, camera)
        regions = storey_regions(planner.grid, planner.viewing, on_storey)
        legs += [Leg(planner, k, start, part) for k, (start, part) in enumerate(regions)]
    return legs


def goal_of_json(source: dict) -> Goal:
    """A goal as ``Goal.to_json`` wrote it (a stored mission's plan), its camera tilt included."""
    return Goal.from_json(source)


@dataclass(frozen=True)
class FrameWindow:
    """What the robot took standing at one goal: the detector's boxes per frame, the lidar's frontal range at
    each frame (metres), the camera and its pose (eq. 7's chain, from the robot's own localisation), the
    camera in the lidar's frame, the base's pose as the robot believes it (building frame) with the camera
    in the base's frame (what the fine manoeuvre moves), one frame as evidence (JPEG, taken by
    ``evidence_camera`` at the same pose) with its capture time, and the lidar's rays ahead (their directions
    in the lidar's frame, one reading per frame) for the range toward each object; ``task_frames``: per
    other inspection task whose model ran on the same frames (``wall_defects``, ``ppe``...), its boxes."""

    frames: list[DetectedFrame]
    frontal_ranges_m: list[float]
    camera: Camera
    T_building_camera: np.ndarray
    T_lidar_camera: np.ndarray
    pose: Pose2D
    T_base_camera: np.ndarray
    evidence_camera: Camera
    evidence_jpeg: bytes
    captured_at: datetime
    fan_angles_rad: Sequence[float] = ()
    fan_ranges_m: Sequence[Sequence[float]] = ()
    task_frames: Mapping[str, Sequence[DetectedFrame]] = field(default_factory=dict)

    def fan(self) -> FrontalFan | None:
        """The lidar's rays ahead over the window (None when the robot sent only the frontal range)."""
        if not len(self.fan_angles_rad) or not len(self.fan_ranges_m):
            return None
        T_building_lidar = self.T_building_camera @ inv(self.T_lidar_camera)
        return FrontalFan.of(self.fan_angles_rad, self.fan_ranges_m, T_building_lidar)


class InspectionSite(Protocol):
    """The robot at work as the runner needs it (``sim.inspection_mission.SimulatedInspectionSite``)."""

    def point_camera(self, tilt_rad: float) -> None:
        """Tilt the PTZ camera by ``tilt_rad`` (a goal's: positive looking down, 0 level); it stays so."""
        ...

    def drive_to(self, pose: Pose2D) -> str | None:
        """Drive to ``pose`` (building frame); None once reached, else navigation's reason."""
        ...

    def take_window(self, count: int, look_at: Sequence[Component] = ()) -> FrameWindow:
        """``count`` frames from where the robot stands, the detector looking again where the BIM expects each
        of ``look_at`` (the goal's items: :mod:`app.inspection.second_look`)."""
        ...


CloserGoals = Callable[[Sequence[Component]], Sequence[Goal]]
"""Goals for items that need a closer look, each item on its own (``app.bim.goals.goal_points`` of them)."""


@dataclass(frozen=True)
class GoalOutcome:
    """One goal's result: a verdict per item it serves (in its order), false detections, the window each
    verdict was judged from (by GUID; ``window``: the last one taken, None when the goal was not reached),
    how many fine manoeuvres were driven, and what the other tasks' models found there (``found``)."""

    goal_index: int
    verdicts: list[ItemVerdict]
    false_detections: list[ItemVerdict]
    window: FrameWindow | None
    windows: Mapping[str, FrameWindow] = field(default_factory=dict)
    fine_steps: int = 0
    found: TaskSightings | None = None

    def window_of(self, verdict: ItemVerdict) -> FrameWindow | None:
        return self.windows.get(verdict.guid, self.window)


def visit_goal(
    site: InspectionSite,
    goal_index: int,
    goal: Goal,
    items: Sequence[Component],
    closer: CloserGoals | None = None,
    window_frames: int = WINDOW_FRAMES,
    recess_m: Mapping[str, float] | None = None,
    tasks: frozenset[str] = frozenset(),
    neighbours: Sequence[Component] = (),
    occluders: Occluders | None = None,
) -> GoalOutcome:
    """Drive to ``goal`` and judge ``items`` (the components it serves) from a window of frames there, after
    the fine manoeuvre (:func:`look_closely`). Items left ``needs_review`` get one closer look: ``closer``
    plans goals for them alone (each as near as its face fits the image) and their verdicts there replace
    the first ones. ``recess_m``: per item, how far its face lies behind its host wall's
    (:meth:`MissionPlanner.recess_m`). ``tasks``: the checklist's other tasks (:data:`FINDING_SECTIONS`,
    ``ppe``), whose sightings at the goal's last window come with the outcome (:func:`task_sightings`).
    ``neighbours``: the storey's checklist components (:meth:`MissionPlanner.on_storey`), whose faces a lidar
    return may lie on (:func:`~app.inspection.bim_filter.at_its_face`). ``occluders``: the building
    (:attr:`MissionPlanner.occluders`), to judge an item seen only in part from that part
    (:func:`~app.inspection.goal_point.inspect_goal`)."""
    outcome = look_closely(site, goal_index, goal, items, window_frames, recess_m, neighbours, occluders)
    review = [c for c, v in zip(items, outcome.verdicts, strict=True) if v.status == "needs_review"]
    if closer is None or not review:
        return _with_tasks(outcome, tasks)
    verdicts = {v.guid: v for v in outcome.verdicts}
    windows = {v.guid: outcome.window_of(v) for v in outcome.verdicts}
    false_detections = list(outcome.false_detections)
    by_guid = {c.guid: c for c in review}
    window, steps = outcome.window, outcome.fine_steps
    for second in closer(review):
        chosen = [by_guid[g] for g in second.items]
        look = look_closely(site, goal_index, second, chosen, window_frames, recess_m, neighbours, occluders)
        if look.window is not None:
            verdicts.update({v.guid: v for v in look.verdicts})
            windows.update({v.guid: look.window_of(v) for v in look.verdicts})
        false_detections += look.false_detections
        window, steps = look.window or window, steps + look.fine_steps
    verdict_list = [verdicts[c.guid] for c in items]
    kept = {g: w for g, w in windows.items() if w is not None}
    return _with_tasks(GoalOutcome(goal_index, verdict_list, false_detections, window, kept, steps), tasks)


def _with_tasks(outcome: GoalOutcome, tasks: frozenset[str]) -> GoalOutcome:
    if not tasks or outcome.window is None:
        return outcome
    return replace(outcome, found=task_sightings(outcome.window, tasks))


def look_closely(
    site: InspectionSite,
    goal_index: int,
    goal: Goal,
    items: Sequence[Component],
    window_frames: int = WINDOW_FRAMES,
    recess_m: Mapping[str, float] | None = None,
    neighbours: Sequence[Component] = (),
    occluders: Occluders | None = None,
    max_steps: int = FINE_STEPS,
) -> GoalOutcome:
    """Drive to ``goal``, the camera at its tilt, detect, then the fine manoeuvre (eqs. 8-12) on the goal's
    items' stable boxes: yaw and move toward the view the goal was planned for (each box as tall as
    ``goal.height_px`` says, the anchor height; the tilt kept), drive to the fine goal and detect again, until
    the manoeuvre is under 2 degrees and 5 cm (at most ``max_steps`` times). Each item keeps the latest
    view's verdict, unless that view left it ``needs_review`` where an earlier one decided it; false
    detections are the last view's. A fine goal the robot cannot reach ends the manoeuvre where it stands."""
    site.point_camera(goal.tilt_rad)
    reason = site.drive_to(Pose2D(*goal.pose))
    if reason is not None:
        return GoalOutcome(goal_index, unreachable(items, f"goal not reached: {reason}"), [], None)
    guids = {c.guid for c in items}
    window, inspection = _look(site, goal, items, window_frames, recess_m, neighbours, occluders)
    verdicts = {v.guid: v for v in inspection.verdicts if v.guid in guids}
    windows = dict.fromkeys(verdicts, window)
    steps = 0
    while steps < max_steps:
        manoeuvre = goal_manoeuvre(inspection, list(verdicts.values()), goal, window)
        if manoeuvre is None or manoeuvre_done(manoeuvre) or site.drive_to(manoeuvre.goal) is not None:
            break
        steps += 1
        window, inspection = _look(site, goal, items, window_frames, recess_m, neighbours, occluders)
        for v in inspection.verdicts:
            if v.guid in guids and not (v.status == "needs_review" and verdicts[v.guid].status in DECIDED):
                verdicts[v.guid], windows[v.guid] = v, window
    false_detections = [v for v in inspection.verdicts if v.guid not in guids]
    return GoalOutcome(goal_index, [verdicts[c.guid] for c in items], false_detections, window, windows, steps)


def goal_manoeuvre(
    inspection: GoalInspection, verdicts: Sequence[ItemVerdict], goal: Goal, window: FrameWindow
) -> FineManoeuvre | None:
    """The fine manoeuvre from ``window``'s view on the stable boxes that are the goal's items' evidence
    (installed, or a doubtful box of its class: look-alikes matching no item do not steer), each class's
    anchor height the mean of its items' planned heights at the goal; None without such a box."""
    stable = {b.box_px: b for b in inspection.stable}
    chosen = [(v, stable[v.box_px]) for v in verdicts if v.box_px is not None and v.box_px in stable]
    chosen = [(v, b) for v, b in chosen if v.guid in goal.height_px]
    if not chosen:
        return None
    planned: dict[str, list[float]] = {}
    for v, b in chosen:
        planned.setdefault(b.class_name, []).append(goal.height_px[v.guid])
    anchors = {name: float(np.mean(heights)) for name, heights in planned.items()}
    boxes = [b for _, b in chosen]
    return fine_manoeuvre(boxes, window.camera, inspection.depth_m, anchors, window.pose, window.T_base_camera)


def _look(
    site: InspectionSite,
    goal: Goal,
    items: Sequence[Component],
    frames: int,
    recess_m: Mapping[str, float] | None,
    neighbours: Sequence[Component],
    occluders: Occluders | None,
) -> tuple[FrameWindow, GoalInspection]:
    window = site.take_window(frames, look_at=items)
    inspection = inspect_goal(
        window.frames,
        window.frontal_ranges_m,
        items,
        window.camera,
        window.T_building_camera,
        window.T_lidar_camera,
        visible_share=goal.coverage,
        occluders=occluders,
        recess_m=recess_m,
        fan=window.fan(),
        neighbours=neighbours,
        thresholds=MISSION_THRESHOLDS,
    )
    return window, inspection


FINDING_SECTIONS = {"wall_defects": "defects", "tile_defects": "defects", "materials": "materials"}
"""The tasks whose finds the BIM does not hold, and the report's section for each."""
PPE_TASK = "ppe"


@dataclass(frozen=True)
class TaskSightings:
    """What the other tasks' models found in one window: per report section (``defects``, ``materials``) the
    localised, time-stamped sightings, and the workers with their PPE, located."""

    sightings: dict[str, list[Sighting]]
    workers: list[WorkerPpe]


def task_sightings(window: FrameWindow, tasks: frozenset[str]) -> TaskSightings:
    """The window's boxes of the checklist's other ``tasks``, stabilised as the installation model's are, each
    stable box placed in the building (eqs. 6-7) at the range of the lidar's ray toward it (a crack's wall, a
    worker's body), or at D without one: defects and materials as sightings at the window's time, PPE boxes
    paired into workers (:func:`app.inspection.ppe.workers_ppe`)."""
    depth_m = depth_from_frontal_range_m(window.frontal_ranges_m, window.T_lidar_camera)
    fan, eye = window.fan(), window.T_building_camera[:3, 3]

    def depth_toward(box_px: Sequence[float]) -> float:
        centre = localise("probe", 1.0, box_px, depth_m, window.camera, window.T_building_camera).centre_building_m
        hit = None if fan is None else fan.return_toward(centre - eye)
        if hit is None:
            return depth_m
        along = depth_along_axis_m(hit, window.T_building_camera)
        return along if along > 0 else depth_m

    sightings: dict[str, list[Sighting]] = {}
    workers: list[WorkerPpe] = []
    for task, frames in window.task_frames.items():
        if task not in tasks:
            continue
        stable = stabilise(frames)
        if task == PPE_TASK:
            boxes = [Box(b.class_name, b.confidence, b.box_px) for b in stable]
            for worker in workers_ppe(boxes):
                located = locate_worker(worker, depth_toward(worker.box_px), window.camera, window.T_building_camera)
                workers.append(located)
        elif task in FINDING_SECTIONS:
            for b in stable:
                box = localise(
                    b.class_name, b.confidence, b.box_px, depth_toward(b.box_px), window.camera,
                    window.T_building_camera, b.frame_seq,
                )  # fmt: skip
                sightings.setdefault(FINDING_SECTIONS[task], []).append(Sighting(box, window.captured_at.timestamp()))
    return TaskSightings(sightings, workers)


def merged_findings(findings: Mapping[str, Sequence[Finding]], outcome: GoalOutcome) -> dict[str, list[Finding]]:
    """``findings`` (per section, from the goals before) with this goal's sightings merged in: a crack seen
    again from the next goal is one finding (:func:`app.inspection.findings.merge_findings`)."""
    merged = {section: list(found) for section, found in findings.items()}
    if outcome.found is not None:
        for section, sightings in outcome.found.sightings.items():
            merged[section] = merge_findings(merged.get(section, []), sightings)
    return merged


def finding_reports(findings: Mapping[str, Sequence[Finding]]) -> dict[str, tuple[FindingReport, ...]]:
    """The report's ``defects`` and ``materials`` lines, each keyed ``<class>:<n>`` within its section."""
    return {
        section: tuple(finding_report(f, f"{f.class_name}:{n}") for n, f in enumerate(findings.get(section, [])))
        for section in ("defects", "materials")
    }


def worker_reports(outcome: GoalOutcome, first_person: int) -> list[WorkerPpeReport]:
    """The report lines of the workers seen at a goal, numbered on from ``first_person``."""
    if outcome.found is None or outcome.window is None:
        return []
    seen = outcome.window.captured_at
    return [worker_report(first_person + n, w, seen) for n, w in enumerate(outcome.found.workers)]


def evidence_of(verdict: ItemVerdict, window: FrameWindow | None) -> Evidence | None:
    """The evidence frame of a verdict: the window's evidence frame, with the verdict's box scaled to it."""
    if window is None:
        return None
    box = None
    if verdict.box_px is not None:
        scale = window.evidence_camera.width / window.camera.width
        box = tuple(float(v) * scale for v in verdict.box_px)
    return Evidence.of(
        verdict.frame_seq or 0,
        window.captured_at,
        window.evidence_camera,
        window.T_building_camera,
        window.evidence_jpeg,
        box,  # type: ignore[arg-type]
    )


def item_reports(outcome: GoalOutcome, items: Sequence[Component], observed_at: datetime) -> list[ItemReport]:
    """The report lines of a goal's items, in order, then its false detections (``ifc_class``: the detector's)."""
    by_guid = {c.guid: c for c in items}
    lines = [
        item_report(by_guid[v.guid], v, observed_at, evidence_of(v, outcome.window_of(v))) for v in outcome.verdicts
    ]
    for v in outcome.false_detections:
        kind = v.guid.split(":")[1]
        detected = Component(v.guid, kind, f"a {kind} the BIM does not list", None, np.zeros(3), 0.0, 0.0, 0.0, X)
        lines.append(item_report(detected, v, observed_at, evidence_of(v, outcome.window)))
    return lines
