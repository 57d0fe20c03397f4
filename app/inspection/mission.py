"""A mission in the pipeline's words: what the runner does at each goal point, with no database or robot API.

The mission runner (``workers.mission``) and ``insitu sim inspect`` share this core. A mission is a checklist's
components on one storey, their goal points (``app.bim.goals.goal_points``, in visit order) and, per goal, a
visit: the robot is driven to the goal through an :class:`InspectionSite` (the Scout's gateway), takes a
window of frames with the installation model's detections and the lidar's frontal ranges, and
:func:`app.inspection.goal_point.inspect_goal` turns them into verdicts. A goal the robot could not reach
makes its items ``unreachable`` with navigation's reason. What a visit decided is a :class:`GoalOutcome`,
which the runner stores before it drives on, so a mission resumes at the first goal without one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from datetime import datetime
from typing import Protocol

import numpy as np

from app.bim.building import Building, Component
from app.bim.goals import Goal, GoalPlan, ViewingCamera, goal_points
from app.bim.goals import default_start as goals_start
from app.bim.maps import occupancy_grid
from app.inspection.bim_filter import FilterThresholds, unreachable
from app.inspection.goal_point import inspect_goal
from app.inspection.report import Evidence, ItemReport, item_report
from app.inspection.stabilise import DetectedFrame
from app.inspection.verdicts import ItemVerdict
from app.navigation.grid import OccupancyGrid
from app.robots.scout.drive import Pose2D
from app.vision.camera import Camera

X = np.array([1.0, 0.0, 0.0])  # a false detection has no BIM face: a placeholder normal
WINDOW_FRAMES = 15  # frames taken standing at a goal: the stabilisation window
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
        return goal_points(self.building, items, self.grid, self.viewing, start_xy=start_xy, storey=self.storey)

    def closer(self, where_xy: Callable[[], Sequence[float]]) -> CloserGoals:
        """Goals for items on their own (no sharing), from where the robot stands then."""
        alone = replace(self.viewing, sharing_radius_m=0.0)

        def goals(items: Sequence[Component]) -> Sequence[Goal]:
            return goal_points(
                self.building, items, self.grid, alone, start_xy=where_xy(), storey=self.storey, travel="straight"
            ).goals

        return goals


def goal_of_json(source: dict) -> Goal:
    """A goal as ``Goal.to_json`` wrote it (a stored mission's plan)."""
    return Goal(tuple(source["pose"]), list(source["items"]), dict(source["coverage"]), dict(source["height_px"]))


@dataclass(frozen=True)
class FrameWindow:
    """What the robot took standing at one goal: the detector's boxes per frame, the lidar's frontal range at
    each frame (metres), the camera and its pose (eq. 7's chain, from the robot's own localisation), the
    camera in the lidar's frame, and one frame as evidence (JPEG, taken by ``evidence_camera`` at the same
    pose) with its capture time."""

    frames: list[DetectedFrame]
    frontal_ranges_m: list[float]
    camera: Camera
    T_building_camera: np.ndarray
    T_lidar_camera: np.ndarray
    evidence_camera: Camera
    evidence_jpeg: bytes
    captured_at: datetime


class InspectionSite(Protocol):
    """The robot at work as the runner needs it (``sim.inspection_mission.SimulatedInspectionSite``)."""

    def drive_to(self, pose: Pose2D) -> str | None:
        """Drive to ``pose`` (building frame); None once reached, else navigation's reason."""
        ...

    def take_window(self, count: int) -> FrameWindow: ...


CloserGoals = Callable[[Sequence[Component]], Sequence[Goal]]
"""Goals for items that need a closer look, each item on its own (``app.bim.goals.goal_points`` of them)."""


@dataclass(frozen=True)
class GoalOutcome:
    """One goal's result: a verdict per item it serves (in its order), false detections, and the evidence."""

    goal_index: int
    verdicts: list[ItemVerdict]
    false_detections: list[ItemVerdict]
    window: FrameWindow | None  # None: the goal was not reached


def visit_goal(
    site: InspectionSite,
    goal_index: int,
    goal: Goal,
    items: Sequence[Component],
    closer: CloserGoals | None = None,
    window_frames: int = WINDOW_FRAMES,
) -> GoalOutcome:
    """Drive to ``goal`` and judge ``items`` (the components it serves) from a window of frames there. Items
    left ``needs_review`` get one closer look: ``closer`` plans goals for them alone (each as near as its
    face fits the image) and their verdicts there replace the first ones."""
    outcome = _judge(site, goal_index, goal, items, window_frames)
    review = [c for c, v in zip(items, outcome.verdicts, strict=True) if v.status == "needs_review"]
    if closer is None or not review:
        return outcome
    verdicts = {v.guid: v for v in outcome.verdicts}
    false_detections = list(outcome.false_detections)
    by_guid = {c.guid: c for c in review}
    window = outcome.window
    for second in closer(review):
        look = _judge(site, goal_index, second, [by_guid[g] for g in second.items], window_frames)
        verdicts.update({v.guid: v for v in look.verdicts if look.window is not None})
        false_detections += look.false_detections
        window = look.window or window
    return GoalOutcome(goal_index, [verdicts[c.guid] for c in items], false_detections, window)


def _judge(site: InspectionSite, goal_index: int, goal: Goal, items: Sequence[Component], frames: int) -> GoalOutcome:
    reason = site.drive_to(Pose2D(*goal.pose))
    if reason is not None:
        return GoalOutcome(goal_index, unreachable(items, f"goal not reached: {reason}"), [], None)
    window = site.take_window(frames)
    result = inspect_goal(
        window.frames,
        window.frontal_ranges_m,
        items,
        window.camera,
        window.T_building_camera,
        window.T_lidar_camera,
        visible_share=goal.coverage,
        thresholds=MISSION_THRESHOLDS,
    )
    guids = {c.guid for c in items}
    return GoalOutcome(
        goal_index,
        [v for v in result.verdicts if v.guid in guids],
        [v for v in result.verdicts if v.guid not in guids],
        window,
    )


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
    lines = [item_report(by_guid[v.guid], v, observed_at, evidence_of(v, outcome.window)) for v in outcome.verdicts]
    for v in outcome.false_detections:
        kind = v.guid.split(":")[1]
        detected = Component(v.guid, kind, f"a {kind} the BIM does not list", None, np.zeros(3), 0.0, 0.0, 0.0, X)
        lines.append(item_report(detected, v, observed_at, evidence_of(v, outcome.window)))
    return lines
