"""A whole inspection mission headless on the simulated site: the Scout, its gateway, a detector, the pipeline.

:class:`SimulatedInspectionSite` is the :class:`~app.inspection.mission.InspectionSite` of the simulated
storey (``sim.bim_world``: a seeded share of components missing, thermostats as distractors, pallets the
map lacks): the simulated Scout drives through its :class:`~app.robots.scout.gateway.ScoutGateway`; at a goal it
takes a window of frames, the lidar's frontal range at each and the detector's boxes, and one frame rendered
by ``sim.bim_world.render_view`` as evidence (at a quarter of the camera's resolution, which keeps its field of
view: rendering the full 1280 x 960 frame takes seconds).

:class:`SimulatedDetector` is NOT a trained model: a seeded, documented noise model of an installation
detector working on what the camera sees (``project_components``), kept to judge the pipeline alone, and
labelled ``simulated`` in everything it produces. Per frame, every installed component seen at least
``min_visible_share`` gets its class's box, around the part of it in view as a trained model boxes it (where a
wall or the side of its opening hides a strip, not the whole outline: ``project_components``'s
``visible_boxes``), with Gaussian jitter on each edge (``jitter_px``), dropped with
``dropout``; confidences are uniform in ``confidence``; a distractor (the thermostat, a look-alike of a
switch) is taken for a switch with ``lookalike_rate`` (a wall crack for nothing); and with
``false_box_rate`` a frame gets one false box of a random class at a random place, confidence in
``false_confidence`` (transient: stabilisation drops it).

:class:`YoloDetector` is the real one: the registry's installation model (``models/registry.yaml``, through
``app.detection.registry`` as the detect worker loads it) on each frame of the window rendered by
``render_view`` (at half the camera's resolution, with its own sensor noise), so that Table III is measured
with YOLO on what the camera sees, its large doors and windows boxed again on the mirrored and shrunk frame
(``app.detection.tta``), and with the task's ROI model its second look where the BIM expects each of the goal's
items (``app.detection.roi.look_again``); ``detector`` in the result names the models.

:func:`inspect_mission` runs the mission (``app.inspection.mission``) and measures it against the site's
truth: each item's status, the localisation error, and the paper's Table III numbers for the detector's
frames alone (``yolo_only``, the middle frame of each goal's window, the frame model's own boxes before any
second look: the issue's output contract names the column after the paper's plain YOLOv3 whichever detector
runs, and ``detector`` says which one it was) against the pipeline.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any, Literal

import cv2
import numpy as np
import trimesh

from app.bim.building import Building, Component
from app.bim.goals import LIES_FLAT, items_to_inspect, lies_flat, room_to_turn, turning_room
from app.bim.maps import occupancy_grid
from app.core.problems import InputError
from app.detection.cli import ultralytics_output_on_stderr
from app.detection.detector import Box, Detector
from app.detection.onnx_detector import OnnxDetector
from app.detection.registry import Registry, Task, load_registry, load_task_detector
from app.detection.roi import look_again
from app.detection.tta import FUSED_CLASSES, own_and_fused
from app.geometry.transforms import inv
from app.inspection.findings import Finding
from app.inspection.localise import T_base_lidar
from app.inspection.mission import (
    FrameWindow,
    GoalOutcome,
    merged_findings,
    region_legs,
    visit_goal,
)
from app.inspection.second_look import boxes_to_look_at
from app.inspection.stabilise import DetectedFrame, iou_matrix
from app.navigation.costmap import clearance_m
from app.navigation.grid import OccupancyGrid
from app.robots.scout.drive import Pose2D, T_from_pose
from app.robots.scout.gateway import GoalStatus, ScoutGateway
from app.robots.scout.lidar import PlanarLidar
from app.vision.camera import Camera
from sim.bim_world import (
    BimWorld,
    ComponentView,
    SiteTruth,
    WallCrack,
    bim_world,
    obstacles_grid,
    project_components,
    render_view,
    site_truth,
)
from sim.inspection_data import IMAGE_SCALE, scout_camera
from sim.render import Imaging
from sim.scout import SimulatedScout

DETECTOR_CLASSES = ("door", "window", "switch", "outlet", "board")
INSTALLATION = "installation"
EVIDENCE_SCALE = 0.25
Navigation = Literal["gateway", "placed"]


SET_DOWN_NOWHERE = "the simulated Scout cannot be set down near the leg's start"
LOOKALIKES = frozenset({"thermostat"})  # the distractors a simulated installation detector takes for a switch


@dataclass(frozen=True)
class SimulatedDetector:
    """The noise model above (not a trained detector: ``kind`` is always ``"simulated"``)."""

    jitter_px: float = 1.5
    dropout: float = 0.1
    confidence: tuple[float, float] = (0.55, 0.95)
    lookalike_rate: float = 0.9
    false_box_rate: float = 0.1
    false_confidence: tuple[float, float] = (0.25, 0.5)
    min_visible_share: float = 0.35
    """The share of an item's face in view (``project_components``' samples) it is boxed from: a trained model
    tells a door by its upper or lower part, leaf and frame across its width (duplex: doors behind a landing's
    guard rail, 48-50 % in view). Under the BIM filter's ``min_partial_share`` (0.4), which calls an item
    missing from a view of that much with no box there: the BIM's part and the drawn site's differ by a few
    per cent (duplex: one door's 50.8 % by the BIM is 47.7 % drawn)."""
    kind: str = "simulated"

    def detect(self, views: Sequence[ComponentView], camera: Camera, rng: np.random.Generator) -> list[Box]:
        """One frame's boxes for the components and distractors ``views`` shows."""
        boxes = []
        for view in views:
            if not view.installed or view.visible_share < self.min_visible_share:
                continue
            if not view.in_bim and view.kind not in LOOKALIKES:
                continue  # a crack looks like no component
            rate = 1.0 - self.dropout if view.in_bim else self.lookalike_rate
            if rng.random() >= rate:
                continue
            kind = view.kind if view.in_bim else "switch"
            xyxy = np.add(view.box_px, rng.normal(0.0, self.jitter_px, 4))
            boxes.append(Box(kind, float(rng.uniform(*self.confidence)), tuple(float(v) for v in xyxy)))
        if rng.random() < self.false_box_rate:
            w, h = rng.uniform(40, 200, 2)
            x, y = rng.uniform(0, camera.width - w), rng.uniform(0, camera.height - h)
            kind = str(rng.choice(DETECTOR_CLASSES))
            boxes.append(Box(kind, float(rng.uniform(*self.false_confidence)), (x, y, x + w, y + h)))
        return boxes

    needs_image = False

    def boxes(
        self, views: Sequence[ComponentView], image: np.ndarray | None, camera: Camera, rng, expected: Sequence = ()
    ) -> list[Box]:
        """One frame's boxes: from what the camera sees (``views``); no image is rendered for it (nor does it
        look again at ``expected`` boxes: it boxes small items as large ones)."""
        return self.detect(views, camera, rng)

    def plain_and_looked(
        self, views: Sequence[ComponentView], image: np.ndarray | None, camera: Camera, rng, expected: Sequence = ()
    ) -> tuple[list[Box], list[Box]]:
        """One frame's boxes twice: it takes no second look, so plain YOLO's column is its own boxes."""
        boxes = self.boxes(views, image, camera, rng, expected)
        return boxes, boxes


class YoloDetector:
    """A trained task model (``app.detection.registry.load_task_detector``: the detect worker's ONNX Runtime on
    the checkpoint's export, or Ultralytics on the ``.pt``) on the frames the site renders with
    ``sim.bim_world.render_view``: each at ``FRAME_SCALE`` of the camera's resolution (the Scout's 1280 x 960
    at half, as the synthetic training views are: the model sees 224 to 416 px anyway) with its own sensor
    noise; the boxes are scaled back to the camera's pixels. ``kind`` names the model. With the task's ROI
    model (``roi``), the regions where the BIM expects the goal's items (``expected``) are looked at again
    (``app.detection.roi``): switches, outlets and boards by the ROI model, doors and windows by the frame's
    model on a tighter crop, each where its region fits the frame whole. With ``augment`` the pipeline's doors
    and windows are the frame model's boxes fused with their twins on the mirrored and shrunk frame
    (``app.detection.tta``); plain YOLO's are the single pass either way."""

    needs_image = True

    def __init__(
        self,
        detector: Detector | OnnxDetector,
        kind: str,
        roi: Detector | OnnxDetector | None = None,
        augment: bool = False,
    ) -> None:
        self.detector, self.kind, self.roi, self.augment = detector, kind, roi, augment

    @classmethod
    def of_task(cls, task: str = "installation", registry: Registry | None = None) -> YoloDetector:
        """The registry's model of ``task`` (refused with the registry's error when it has no weights), with
        its ROI model when the task names one with weights, augmented when it boxes doors or windows."""
        registry = registry or load_registry()
        onnx = onnx_available()
        the_task = registry.task(task)
        roi_model = the_task.roi_model
        with ultralytics_output_on_stderr():  # the first load exports to ONNX, which logs on stdout (--json)
            detector = load_task_detector(the_task, onnx=onnx)
            roi = None
            if roi_model is not None and roi_model.checkpoint is not None:
                roi_task = Task(the_task.name, roi_model, roi_model.classes, the_task.min_confidence)
                roi = load_task_detector(roi_task, onnx=onnx)
        suffix = f" + roi:{roi_model.name}" if roi is not None and roi_model is not None else ""
        augment = bool(set(FUSED_CLASSES) & set(the_task.model.classes))  # a doors and windows model
        return cls(detector, f"yolo:{the_task.model.name}{suffix}{' (onnx)' if onnx else ''}", roi, augment)

    def boxes(
        self, views: Sequence[ComponentView], image: np.ndarray | None, camera: Camera, rng, expected: Sequence = ()
    ) -> list[Box]:
        """The model's boxes on the frame ``image``, looked at again around the ``expected`` items."""
        return self.plain_and_looked(views, image, camera, rng, expected)[1]

    def plain_and_looked(
        self,
        views: Sequence[ComponentView],
        image: np.ndarray | None,
        camera: Camera,
        rng,
        expected: Sequence[tuple[str, Sequence[float]]] = (),
    ) -> tuple[list[Box], list[Box]]:
        """The model's boxes on the frame ``image`` (rendered smaller than ``camera``), in ``camera``'s pixels:
        the frame model's own single pass (plain YOLO) and the pipeline's: with ``augment`` its doors and windows
        fused with their twins (``app.detection.tta.own_and_fused``), then with the ROI model looked at again
        around the ``expected`` items (kind and box, ``camera``'s pixels)."""
        assert image is not None, "the site renders a frame for a YOLO detector"
        scale = camera.width / image.shape[1]

        def in_camera(boxes: Sequence[Box]) -> list[Box]:
            return [Box(b.class_name, b.confidence, tuple(float(v) * scale for v in b.box_px)) for b in boxes]  # type: ignore[misc]

        if self.augment:
            own, looked = own_and_fused(self.detector.detect_batch, image)
        else:
            own = looked = self.detector.detect(image)
        if self.roi is not None and expected:
            in_image = [(kind, [c / scale for c in box]) for kind, box in expected]
            looked = look_again(image, looked, in_image, self.detector, self.roi)
        return in_camera(own), in_camera(looked)


def trained_task_detectors(tasks: Sequence[str] = ("wall_defects",), registry: Registry | None = None):
    """The YOLO detectors of those of ``tasks`` whose registry model has trained weights, by task."""
    registry = registry or load_registry()
    return {t: YoloDetector.of_task(t, registry) for t in tasks if registry.task(t).has_weights}


FRAME_SCALE = IMAGE_SCALE
FRAME_IMAGING = Imaging(noise_sigma=3.0)
"""A frame's optics and sensor on the mission: the renderer's defaults with a camera's noise, which differs
frame to frame (the robot stands still while it takes a window)."""
SiteDetector = SimulatedDetector | YoloDetector


def onnx_available() -> bool:
    """Whether ONNX Runtime and the exporter are installed (the detect worker's backend; else Ultralytics)."""
    import importlib.util

    return all(importlib.util.find_spec(name) is not None for name in ("onnxruntime", "onnx"))


def frontal_range_m(ranges: np.ndarray, angles_rad: np.ndarray, half_width_rad: float = np.radians(25.0)) -> float:
    """The range D to the wall ahead, from the rays within ``half_width_rad`` of ahead: each return's depth
    along the axis (``r cos(angle)``) in 0.1 m bins, the median of the fullest bin (the wall's plane, which
    most of them hit). Ray 0 alone passes through an open doorway, which is what a door's goal faces."""
    ahead = np.abs(np.angle(np.exp(1j * angles_rad))) <= half_width_rad
    depth = ranges[ahead] * np.cos(angles_rad[ahead])
    depth = depth[np.isfinite(depth)]
    if not len(depth):
        return float("inf")
    bins = np.floor(depth / 0.1)
    values, counts = np.unique(bins, return_counts=True)
    fullest = values[np.argmax(counts)]
    return float(np.median(depth[np.abs(bins - fullest) <= 1]))


class SurfaceLidar:
    """The lidar's frontal fan cast against the simulated site's drawn surfaces (trimesh's ray casting) rather
    than the navigation grid the simulated Scout's ring sees: the grid puts a wall's face at its cells' edge,
    up to a cell (5 cm) off, which the eq. 6 depth would inherit; the RS-LiDAR-16 measures the wall itself.
    A missing door or window (drawn as a dark pane in its opening) is no surface: the rays pass through."""

    def __init__(self, world: BimWorld, lidar: PlanarLidar, half_width_rad: float = np.radians(25.0)) -> None:
        solid = np.array([i < 0 or world.items[i].installed for i in world.quad_item], bool)
        corners = world.corners[solid].reshape(-1, 3)
        first = 4 * np.arange(int(solid.sum()))[:, None]
        faces = np.concatenate([first + np.array([0, 1, 2]), first + np.array([0, 2, 3])])
        self.mesh = trimesh.Trimesh(corners, faces, process=False)
        self.lidar = lidar
        ahead = np.abs(np.angle(np.exp(1j * lidar.angles_rad))) <= half_width_rad
        self.angles_rad = lidar.angles_rad[ahead]

    def fan(self, T_building_lidar: np.ndarray) -> np.ndarray:
        """The fan's ranges (metres, ``inf``: no return) from the lidar at ``T_building_lidar``, noise-free."""
        directions = np.column_stack([np.cos(self.angles_rad), np.sin(self.angles_rad), np.zeros_like(self.angles_rad)])
        directions = directions @ T_building_lidar[:3, :3].T
        origins = np.repeat(T_building_lidar[None, :3, 3], len(directions), axis=0)
        hits, rays, _ = self.mesh.ray.intersects_location(origins, directions, multiple_hits=False)
        ranges = np.full(len(directions), np.inf)
        ranges[rays] = np.linalg.norm(hits - origins[rays], axis=1)
        ranges[(ranges < self.lidar.range_min_m) | (ranges > self.lidar.range_max_m)] = np.inf
        return ranges

    def noisy(self, ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One reading of ``ranges`` with the lidar's Gaussian range noise."""
        return ranges + rng.normal(0.0, self.lidar.range_sigma_m, len(ranges))


def turning_start(grid: OccupancyGrid, start: Pose2D) -> Pose2D:
    """``start``, or where the map leaves it nearest room to turn in place (the goal planner's start only
    keeps the Scout's centre off the walls; its rectangle may still touch one)."""
    x, y = room_to_turn(grid, np.array(start[:2], dtype=float), turning_room(grid))
    return Pose2D(float(x), float(y), start.yaw_rad)


class SimulatedInspectionSite:
    """The simulated storey with the Scout in it (see the module docstring). ``navigation="placed"`` sets the
    Scout at each goal instead of driving it there: it judges the pipeline alone where the gateway cannot yet
    drive a storey; every result says which was used."""

    def __init__(
        self,
        world: BimWorld,
        start: Pose2D,
        camera: Camera,
        detector: SiteDetector,
        seed: int = 0,
        navigation: Navigation = "gateway",
        started_at: datetime | None = None,
        task_detectors: Mapping[str, SiteDetector] | None = None,
    ) -> None:
        self.world, self.camera, self.detector, self.navigation = world, camera, detector, navigation
        self.task_detectors = dict(task_detectors or {})  # the checklist's other tasks' models, on the same frames
        self.frame_camera = scout_camera(FRAME_SCALE * camera.width / scout_camera(1.0).width)
        self.map = occupancy_grid(world.building, world.storey.name)
        world_grid = obstacles_grid(world, self.map)
        start = turning_start(world_grid, start)
        self.scout = SimulatedScout(world_grid, start, seed=seed)
        self.gateway = ScoutGateway(self.scout, self.map, start)
        self._clearance_m = clearance_m(self.map)
        self.surface_lidar = SurfaceLidar(world, self.scout.lidar)
        self.rng = np.random.default_rng(seed)
        self.seq = 0
        self.started_at = started_at or datetime.now(UTC)
        self.evidence_camera = scout_camera(EVIDENCE_SCALE * camera.width / scout_camera(1.0).width)
        self.looks: list[tuple[FrameWindow, list[ComponentView], list[DetectedFrame]]] = []  # see take_window
        self.T_building_map = np.eye(4)  # the navigation map lies on the storey's floor
        self.T_building_map[2, 3] = world.storey.elevation_m

    def point_camera(self, tilt_rad: float) -> None:
        """Tilt the Scout's PTZ camera by ``tilt_rad`` (positive: down); a Scout placed anew keeps it."""
        self.scout.tilt_rad = tilt_rad

    def drive_to(self, pose: Pose2D) -> str | None:
        if self.navigation == "placed":
            if not self._room_at(pose):
                return "no path: goal_in_collision"
            tilt_rad = self.scout.tilt_rad
            try:
                self.scout = SimulatedScout(self.scout.world, pose, seed=int(self.rng.integers(2**31)))
            except ValueError:  # an obstacle the map lacks (a pallet) stands there
                return "no path: goal_in_collision"
            self.scout.tilt_rad = tilt_rad
            self.gateway = ScoutGateway(self.scout, self.map, pose)
            return None
        outcome = self.gateway.run_goal(pose, self.scout.advance)
        return None if outcome.status is GoalStatus.reached else (outcome.reason or str(outcome.status))

    def _expected(self, items: Sequence[Component], T_building_camera: np.ndarray) -> list:
        detector = self.detector
        if not isinstance(detector, YoloDetector) or detector.roi is None:
            return []
        return boxes_to_look_at(items, self.camera, T_building_camera)

    def _room_at(self, pose: Pose2D) -> bool:
        """Whether the Scout's centre may stand at ``pose`` on the map (its half width clear of the walls), as
        the gateway's route planner asks of a goal: a placed Scout never stands in a wall."""
        cell = self.map.cell_of(np.array(pose[:2]))
        if not self.map.inside(cell):
            return False
        return bool(self._clearance_m[tuple(cell)] >= self.gateway.config.route_radius_m)

    def take_window(self, count: int, look_at: Sequence[Component] = ()) -> FrameWindow:
        """A window of ``count`` frames from where the Scout stands, its camera at the present pan and tilt;
        the installation detector looks again where the BIM expects each of ``look_at`` from the pose the
        Scout believes it has (:func:`~app.inspection.second_look.boxes_to_look_at`). Kept in ``looks`` with
        what the camera truly saw and the frames as the frame model alone boxed them (plain YOLO)."""
        T_base_camera = self.scout.ptz.T_base_camera(self.scout.pan_rad, self.scout.tilt_rad)
        T_true = self.T_building_map @ self.scout.T_building_camera()
        T_believed = self.T_building_map @ T_from_pose(self.gateway.pose) @ T_base_camera
        views = project_components(self.world, self.camera, T_true, visible_boxes=True)
        expected = self._expected(look_at, T_believed)
        T_building_lidar = self.T_building_map @ self.scout.T_building_base() @ T_base_lidar(self.scout.lidar)
        fan = self.surface_lidar.fan(T_building_lidar)
        frames, plain, ranges, readings = [], [], [], []
        detectors = {INSTALLATION: self.detector, **self.task_detectors}
        task_frames: dict[str, list[DetectedFrame]] = {task: [] for task in self.task_detectors}
        for _ in range(count):
            image = None
            if any(d.needs_image for d in detectors.values()):
                seed = int(self.rng.integers(2**31))
                image = render_view(self.world, self.frame_camera, T_true, imaging=FRAME_IMAGING, seed=seed)
            for task, detector in detectors.items():
                if task != INSTALLATION:
                    task_frames[task].append(
                        DetectedFrame(self.seq, detector.boxes(views, image, self.camera, self.rng))
                    )
                    continue
                own, boxes = detector.plain_and_looked(views, image, self.camera, self.rng, expected)
                frames.append(DetectedFrame(self.seq, boxes))
                plain.append(DetectedFrame(self.seq, own))
            readings.append(self.surface_lidar.noisy(fan, self.rng))
            ranges.append(frontal_range_m(readings[-1], self.surface_lidar.angles_rad))
            self.seq += 1
        image = render_view(self.world, self.evidence_camera, T_true, seed=self.seq)
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 85])
        assert ok
        captured = self.started_at + timedelta(seconds=self.gateway.time_s)
        window = FrameWindow(
            frames,
            ranges,
            self.camera,
            T_believed,
            inv(T_base_lidar(self.scout.lidar)) @ T_base_camera,
            self.gateway.pose,
            T_base_camera,
            self.evidence_camera,
            jpeg.tobytes(),
            captured,
            self.surface_lidar.angles_rad,
            readings,
            task_frames,
        )
        self.looks.append((window, views, plain))
        return window


@dataclass
class _Tally:
    """Table III's counts for one detector: false detections, misdetections, confidences and coverages."""

    false_detections: int = 0
    misdetections: int = 0
    confidences: list[float] | None = None
    coverages: list[float] | None = None

    def summary(self) -> dict[str, Any]:
        conf, cov = self.confidences or [], self.coverages or []
        return {
            "false_detections": self.false_detections,
            "misdetections": self.misdetections,
            "mean_confidence": round(float(np.mean(conf)), 4) if conf else None,
            "coverage": round(float(np.mean(cov)), 5) if cov else None,
        }


def _tally_frame(tally: _Tally, boxes: Sequence[Box], views: Sequence[ComponentView], items: set[str], image_px: float):
    """The detector alone on one frame: a box is right when it overlaps (IoU >= 0.5) an installed checklist
    item of its class that the frame shows; an item shown without such a box is a misdetection."""
    shown = SimulatedDetector.min_visible_share  # as much of it as a detector tells it by
    truth = [v for v in views if v.in_bim and v.installed and v.guid in items and v.visible_share >= shown]
    hit: set[str] = set()
    for box in boxes:
        same = [v for v in truth if v.kind == box.class_name and v.guid not in hit]
        ious = iou_matrix([box.box_px], [v.box_px for v in same])[0] if same else np.zeros(0)
        if len(ious) and ious.max() >= 0.5:
            hit.add(same[int(np.argmax(ious))].guid)
            tally.confidences.append(box.confidence)
            x1, y1, x2, y2 = box.box_px
            tally.coverages.append((x2 - x1) * (y2 - y1) / image_px)
        else:
            tally.false_detections += 1
    tally.misdetections += len({v.guid for v in truth} - hit)


def inspect_mission(
    building: Building,
    guids: Sequence[str] | None = None,
    *,
    storey: str | None = None,
    missing_share: float = 0.3,
    distractors: int = 3,
    obstacles: int = 0,
    cracks: int = 3,
    seed: int = 0,
    detector: SiteDetector | None = None,
    navigation: Navigation = "gateway",
    task_detectors: Mapping[str, SiteDetector] | None = None,
) -> dict[str, Any]:
    """Run a whole mission on a seeded simulated site of ``building`` (``cracks`` wall cracks per storey beside
    its components, which the installation detector must not take for anything) and measure it against the
    truth with ``detector`` (default: the simulated one).
    Items on several storeys (``guids`` that span them, or no ``storey`` on a model with components on
    several) are inspected storey by storey, and a storey region by region (two flats joined only by their
    stairs: :func:`~app.inspection.mission.region_legs`): the Scout is carried to each region's start, each
    storey's site seeded alike (``legs``: each leg's storey, region index, start and items). The detector
    alone (``yolo_only``) is judged on the first window at each planned goal, before the pipeline's fine
    manoeuvre. An ``unreachable`` item carries the ``reason`` (the goal plan's, or navigation's).
    ``uninspectable`` lists the components no ground robot's camera can face (a skylight:
    :func:`app.bim.goals.lies_flat`): without ``guids`` they are left out of the checklist (and of ``items``);
    named in ``guids`` they are ``unreachable`` with the plan's reason ``LIES_FLAT``, and
    ``status_accuracy_inspectable`` is ``status_accuracy`` over the others (``status_accuracy`` counts every item:
    an ``unreachable`` one is never right). ``task_detectors``: models of the checklist's other tasks run on the
    same frames (``wall_defects``: its findings are judged against the site's cracks, :func:`judge_cracks`)."""
    task_detectors = dict(task_detectors or {})
    detector = detector or SimulatedDetector()
    with_components = {c.storey for c in building.components if c.storey}
    if guids is None and storey is None and len(with_components) > 1:
        components = [c for c in building.components if c.storey]
    else:
        storey, components = items_to_inspect(building, guids, storey)
    # Without a checklist, the Scout's is what a ground robot can inspect: a skylight is listed apart.
    left_out = [c.guid for c in components if guids is None and lies_flat(c)]
    components = [c for c in components if c.guid not in left_out]
    if not components:
        raise InputError.at("Nothing to inspect", "only components no ground robot can inspect (skylights)", "items")
    camera = scout_camera(1.0)
    verdicts: dict[str, tuple[str, float | None]] = {}
    reasons: dict[str, str] = {}  # why an item is unreachable: its goal plan's reason, or navigation's
    installed: dict[str, bool] = {}
    yolo, pipeline = _Tally(confidences=[], coverages=[]), _Tally(confidences=[], coverages=[])
    rejected = 0
    crack_tally = _CrackTally()
    legs = region_legs(building, components, camera)
    sites: dict[str, tuple[SiteTruth, BimWorld]] = {}
    for leg_of in legs:
        planner, start_xy, leg, leg_storey = leg_of.planner, leg_of.start_xy, leg_of.items, leg_of.planner.storey
        plan = planner.plan(leg, start_xy)
        reasons.update({u["guid"]: u["reason"] for u in plan.unreachable})
        if leg_storey not in sites:
            truth = site_truth(building, leg_storey, missing_share=missing_share, distractors=distractors,
                               obstacles=obstacles, cracks=cracks, seed=seed)  # fmt: skip
            sites[leg_storey] = truth, bim_world(building, leg_storey, truth)
        truth, world = sites[leg_storey]
        installed.update(truth.installed)
        try:
            site = SimulatedInspectionSite(
                world, Pose2D(*start_xy, 0.0), camera, detector, seed, navigation, task_detectors=task_detectors
            )
        except ValueError:  # the simulated Scout cannot be set down anywhere near the storey's start
            verdicts.update({c.guid: ("unreachable", None) for c in leg})
            reasons.update({c.guid: SET_DOWN_NOWHERE for c in leg if c.guid not in reasons})
            continue
        by_guid = {c.guid: c for c in leg}
        closer = planner.closer(lambda site=site: site.gateway.pose[:2])
        recess = planner.recess_m(leg)
        neighbours = planner.on_storey(components)
        verdicts.update({u["guid"]: ("unreachable", None) for u in plan.unreachable})
        findings: dict[str, list[Finding]] = {}
        for index, goal in enumerate(plan.goals):
            looks = len(site.looks)
            items = [by_guid[g] for g in goal.items]
            outcome: GoalOutcome = visit_goal(
                site, index, goal, items, closer, recess_m=recess, tasks=frozenset(task_detectors),
                neighbours=neighbours, occluders=planner.occluders,
            )  # fmt: skip
            findings = merged_findings(findings, outcome)
            for v in outcome.verdicts:
                verdicts[v.guid] = (v.status, v.localisation_error_m)
                if v.status == "unreachable":
                    reasons[v.guid] = v.reason  # navigation's, the goal not reached
                if v.status == "installed":
                    pipeline.confidences.append(v.confidence)
                    pipeline.coverages.append(v.coverage)
            rejected += len(outcome.false_detections)
            if len(site.looks) > looks:
                _, views, plain = site.looks[looks]
                middle = plain[len(plain) // 2]
                _tally_frame(yolo, middle.boxes, views, set(goal.items), float(camera.width * camera.height))
        if "wall_defects" in task_detectors:
            seen = {
                v.guid for _, views, _ in site.looks for v in views if v.kind == "wall_crack" and v.visible_share >= 0.5
            }
            shown = [k for k in truth.cracks if k.name in seen]
            on_storey = len(truth.cracks) if leg_of.region == 0 else 0  # a storey's cracks count once
            crack_tally.add(judge_cracks(findings.get("defects", []), shown), on_storey)
    rows = []
    for c in components:
        status, error = verdicts.get(c.guid, ("unreachable", None))
        expected = "installed" if installed.get(c.guid, True) else "not_installed"
        rows.append({"guid": c.guid, "truth": expected, "status": status,
                     "localisation_error_m": None if error is None else round(error, 4),
                     **({"reason": reasons[c.guid]} if c.guid in reasons else {})})  # fmt: skip
        if status == "installed" and expected == "not_installed":
            pipeline.false_detections += 1
        if status != "installed" and expected == "installed":
            pipeline.misdetections += 1
    errors = [r["localisation_error_m"] for r in rows if r["localisation_error_m"] is not None]
    right = sum(r["status"] == r["truth"] for r in rows)
    inspectable = [r for r in rows if r.get("reason") != LIES_FLAT]
    return {
        "detector": detector.kind,
        "navigation": navigation,
        "storeys": list(dict.fromkeys(leg.planner.storey for leg in legs)),
        "legs": [leg.to_json() for leg in legs],
        "seed": seed,
        "items": rows,
        "status_accuracy": round(right / len(rows), 4),
        "uninspectable": left_out + [r["guid"] for r in rows if r.get("reason") == LIES_FLAT],
        "status_accuracy_inspectable": (
            round(sum(r["status"] == r["truth"] for r in inspectable) / len(inspectable), 4) if inspectable else None
        ),
        "false_detections_after_filter": pipeline.false_detections,
        "detections_rejected_by_filter": rejected,
        "misdetections": pipeline.misdetections,
        "mean_localisation_error_m": round(float(np.mean(errors)), 4) if errors else None,
        "yolo_only": yolo.summary(),
        "pipeline": pipeline.summary(),
        **({"wall_cracks": crack_tally.summary()} if "wall_defects" in task_detectors else {}),
    }


CRACK_MATCH_M = 0.05  # a finding is a crack's when it lies within this of the crack's rectangle, on its wall


@dataclass(frozen=True)
class CrackJudgement:
    """The wall defects task's findings against the cracks the mission's windows showed: per crack found,
    its finding's distance to the crack's centre; findings that match no such crack."""

    errors_m: dict[str, float]
    missed: list[str]
    false_findings: int


def judge_cracks(findings: Sequence[Finding], cracks: Sequence[WallCrack]) -> CrackJudgement:
    """Each crack is found by the nearest ``wall_crack`` finding whose position lies on its wall (within 10 cm
    of its plane) and within ``CRACK_MATCH_M`` of its rectangle; a finding matching none is false."""
    errors: dict[str, float] = {}
    used: set[int] = set()
    for crack in cracks:
        tl, tr, _, bl = crack.face
        across, down = (tr - tl) / np.linalg.norm(tr - tl), (bl - tl) / np.linalg.norm(bl - tl)
        width_m, height_m = crack.size_m
        best: tuple[float, int] | None = None
        for n, f in enumerate(findings):
            rel = np.asarray(f.position_building_m) - tl
            r, d, off = rel @ across, rel @ down, rel @ crack.normal
            inside = -CRACK_MATCH_M <= r <= width_m + CRACK_MATCH_M and -CRACK_MATCH_M <= d <= height_m + CRACK_MATCH_M
            if n in used or f.class_name != "wall_crack" or abs(off) > 0.1 or not inside:
                continue
            error = float(np.linalg.norm(np.asarray(f.position_building_m) - crack.face.mean(axis=0)))
            if best is None or error < best[0]:
                best = (error, n)
        if best is not None:
            errors[crack.name] = best[0]
            used.add(best[1])
    missed = [k.name for k in cracks if k.name not in errors]
    return CrackJudgement(errors, missed, sum(f.class_name == "wall_crack" for f in findings) - len(used))


@dataclass
class _CrackTally:
    cracks: int = 0
    seen: int = 0
    found: int = 0
    false_findings: int = 0
    errors_m: list[float] = field(default_factory=list)

    def add(self, judged: CrackJudgement, cracks: int) -> None:
        self.cracks += cracks
        self.seen += len(judged.errors_m) + len(judged.missed)
        self.found += len(judged.errors_m)
        self.false_findings += judged.false_findings
        self.errors_m += list(judged.errors_m.values())

    def summary(self) -> dict[str, Any]:
        """Cracks on the storeys, those the windows showed (at least half of one in a frame), those found,
        false findings and the found ones' mean localisation error (finding to crack centre)."""
        return {
            "cracks": self.cracks,
            "seen": self.seen,
            "found": self.found,
            "false_findings": self.false_findings,
            "mean_localisation_error_m": round(float(np.mean(self.errors_m)), 4) if self.errors_m else None,
        }
