"""Synthetic training data (installation, wall defects): the Scout camera's views of the simulated site, labelled.

The second paper trains YOLOv3 on photographs of the site's components; here the project's renderer
(``sim.bim_world``) stands in for the camera. A dataset is a sequence of *sites*, each the BIM's storey as a
seeded :func:`~sim.bim_world.site_truth` holds it (a share of the components not installed, thermostats on
the walls as the paper's look-alike distractors), each seen from ``views_per_site`` poses: a goal point of
``app.bim.goals`` (where the robot stands to frame components) moved back or forth, aside, turned, the camera
raised or lowered and tilted, under varied exposure, vignetting, defocus, motion blur and noise.

Labels come from :func:`~sim.bim_world.project_components`: a component's pixel box when it is installed and
at least ``MIN_VISIBLE_SHARE`` of its face is seen. What is not installed (an empty opening, a bare back box,
a board's recess with loose cables) and the distractors are left unlabelled: they are what the detector must
learn *not* to report. A distractor is no class of its own because the installation task has no use for it:
a thermostat the detector still takes for a switch is the false detection the BIM filter removes (the paper's
Table III), and learning it apart from every component adds a class the mission would only drop.

For the wall defects task (classes ``wall_crack``) each site also has ``CRACKS_PER_SITE`` cracks in its walls'
plaster (:func:`~sim.bim_world.site_truth`), and ``AT_CRACK_SHARE`` of the views face one of them from 0.7 to
1.8 m, the camera tilted toward it; the rest are the installation views, where a crack shows now and then and
components and distractors are the unlabelled look-alikes. A crack is labelled by its box when at least
``MIN_VISIBLE_DEFECT_SHARE`` of it is seen (one cut by the image's edge still looks like a crack).

An installation dataset may also take ``close_up_share`` of its views *close up*: facing a switch, outlet or
board (installed or a bare box) or a thermostat from ``CLOSE_UP_DISTANCE_M``, the distances a mission's own
goal for such an item and its fine manoeuvre see it from; from the goal points' usual distances a switch is
10 to 17 px across (6 to 8 px at 416 px), too small to be learnt. Those close-ups, 0.35 to 2.4 m from the robot's
base and up to 0.6 m aside, still showed most switches 11 to 30 px tall or not at all; *aimed* close-ups
(``close_up_camera_m``) take the distance from the camera and keep the item in view, 20 to 140 px tall for a
switch, and ``close_up_weights`` draws the kinds faced by weight (switches and outlets most).

Every image is a function of the seed and its index, so a dataset is the same for a seed, whatever size it
is cut to. A site's views are all train or all val (every fifth site is val), so no val image shares its
site with a train image. ``python -m sim.inspection_data --out DIR --images N --seed S`` (or ``insitu detect
synth --task installation``) writes one as Ultralytics reads it: ``images/{train,val}``, ``labels/...``,
``data.yaml``.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import yaml

from app.bim.building import Building
from app.bim.goals import ViewingCamera, default_start, goal_points
from app.bim.ifc import read_ifc
from app.bim.maps import occupancy_grid
from app.core.problems import InputError
from app.detection.registry import load_registry
from app.geometry.transforms import inv, make_T
from app.navigation.grid import OccupancyGrid
from app.vision.camera import Camera
from sim.bim_world import (
    BimWorld,
    ComponentView,
    SiteItem,
    WallCrack,
    bim_world,
    project_components,
    render_view,
    site_truth,
)
from sim.render import Imaging

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_FLAT = ROOT / "examples" / "sample-flat.ifc"
SCOUT_CAMERA = ROOT / "examples" / "camera.json"
KINDS = ("door", "window", "switch", "outlet", "board")
"""What the simulated site draws as components (``app.bim.building.component_kind``)."""
DEFECT_KINDS = ("wall_crack",)
"""What it draws that the BIM does not hold and a detector reports (the wall defects task's)."""
CRACKS_PER_SITE = (3, 8)  # a wall-defects dataset's sites: this many cracks (uniform, both ends)
AT_CRACK_SHARE = 0.7  # its views aimed at a crack (the others near goal points, as installation views)
CRACK_DISTANCE_M = (0.6, 1.3)  # a crack view's distance to it, before the move of _camera_near
CLOSE_UP_KINDS = ("switch", "outlet", "board", "thermostat")
"""What a close-up view faces (``close_up_share`` of an installation dataset's views): the small components,
installed or not, and the look-alike thermostats."""
CLOSE_UP_DISTANCE_M = (0.35, 2.4)
"""A close-up's distance: a mission's own goal for a switch stands 0.6 m from it, for an outlet near the floor
2.1 m (a level camera frames it no nearer), for a board 2.7 m (``MissionPlanner.plan`` on the sample flat), and
its fine manoeuvre keeps the item at the height that goal planned: 40 to 250 px of the full 1280 x 960 frame."""
CLOSE_UP_TILT_DEG = 15.0  # a close-up's camera tilted this much either way from facing the item's centre
AIMED_CLOSE_UP_TILT_DEG = 30.0
"""An aimed close-up's camera tilt at most (the Scout's PTZ, ``examples/camera.json``), positive down."""
AIMED_CLOSE_UP_SPAN = 0.7
"""An aimed close-up keeps the item's centre within this share of the half field of view of the image's centre,
both ways: near an edge, as a level camera sees an outlet near the floor, but in view."""
MIN_VISIBLE_SHARE = 0.6  # a component less seen than this is not labelled (nor is it in the image, mostly)
MIN_VISIBLE_DEFECT_SHARE = 0.2  # a crack cut by the image's edge still shows as one: labelled from this share
MIN_BOX_PX = 4.0  # nor is one whose box is narrower or lower than this
IMAGE_SCALE = 0.5  # the Scout camera's 1280 x 960 at half its resolution: the detector sees 416 px anyway
VAL_EVERY_SITE = 5  # every fifth site is val


@dataclass(frozen=True)
class SyntheticView:
    """One labelled image: the camera's pose and exposure, what it saw, and the labels as ``(class_id, box_px)``
    (box ``u_min, v_min, u_max, v_max``)."""

    image: np.ndarray
    T_building_camera: np.ndarray
    imaging: Imaging
    views: list[ComponentView]
    labels: list[tuple[int, tuple[float, float, float, float]]]


@dataclass
class SyntheticSite:
    """The BIM storey the views are taken of, its map and the goal points that frame its components."""

    building: Building
    storey: str
    grid: OccupancyGrid
    goal_poses: np.ndarray  # (G, 3): x, y, yaw of the robot at each goal
    viewing: ViewingCamera
    camera: Camera  # the camera the images are rendered with (the Scout's, scaled)

    @property
    def floor_z_m(self) -> float:
        return next(s.elevation_m for s in self.building.storeys if s.name == self.storey)


def scout_camera(scale: float = IMAGE_SCALE) -> Camera:
    """The Scout's camera (``examples/camera.json``) at ``scale`` of its resolution."""
    source = json.loads(SCOUT_CAMERA.read_text())
    K = np.array(source["K"], float)
    K[:2] *= scale
    width, height = round(source["width"] * scale), round(source["height"] * scale)
    return Camera.from_json({**source, "K": K.tolist(), "width": width, "height": height})


def synthetic_site(building: Building, storey: str, camera: Camera | None = None) -> SyntheticSite:
    """The storey's goal points for every component on it, seen by the Scout's camera (or ``camera``).

    Planned without the goals' preference for items shown tall enough for the detector
    (``ViewingCamera.detector_min_input_px`` 0): the ordinary views, planned as for the shipped models' data
    (``models/train-installation.sh``); the close-ups (``close_up_share``) are the nearer ones."""
    viewing = replace(ViewingCamera.from_json(SCOUT_CAMERA.read_text()), detector_min_input_px=0.0)
    components = [c for c in building.components if c.storey == storey]
    if not components:
        raise InputError.at("Invalid site", f"storey {storey!r} has no components to view", "storey")
    grid = occupancy_grid(building, storey)
    start = default_start(grid, viewing, components)
    plan = goal_points(building, components, grid, viewing, start_xy=start, storey=storey, travel="straight")
    poses = np.array([g.pose for g in plan.goals], float).reshape(-1, 3)
    return SyntheticSite(building, storey, grid, poses, viewing, camera or scout_camera())


def _rotation_x(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _jittered_camera(site: SyntheticSite, rng: np.random.Generator) -> np.ndarray:
    """``T_building_camera`` near a random goal: the robot 0.3 m nearer to 1.2 m further back, up to 0.6 m
    aside (on free floor; the goal itself after 20 tries), turned up to 20 degrees, the camera 0.15 m up or
    down and tilted up to 10 degrees."""
    return _camera_near(site, site.goal_poses[rng.integers(len(site.goal_poses))], rng)


def _camera_at_crack(site: SyntheticSite, crack: WallCrack, rng: np.random.Generator) -> np.ndarray:
    """``T_building_camera`` facing ``crack`` from 0.6 to 1.3 m, then moved up to 0.2 m nearer or 0.3 m back and
    aside: close enough that its 1.5-5 mm width spans about a pixel at the detector's 416 px (the robot comes close
    to inspect a wall's plaster), the camera tilted toward the crack's height (the Scout's camera tilts)."""
    return _camera_facing(site, crack.face, crack.normal, rng, CRACK_DISTANCE_M)


def _camera_at_item(site: SyntheticSite, item: SiteItem, rng: np.random.Generator) -> np.ndarray:
    """``T_building_camera`` facing a small wall item (``item``: a switch, outlet, board or thermostat) from
    ``CLOSE_UP_DISTANCE_M`` as the mission's own goal for it and its fine manoeuvre do, moved and turned as
    :func:`_camera_at_crack`'s, tilted toward the item's height give or take ``CLOSE_UP_TILT_DEG``: the item
    anywhere from the image's centre to near its edge, as a level camera sees an outlet near the floor."""
    return _camera_facing(site, item.face, item.normal, rng, CLOSE_UP_DISTANCE_M, CLOSE_UP_TILT_DEG)


def _camera_aimed_at_item(
    site: SyntheticSite, item: SiteItem, rng: np.random.Generator, distance_m: tuple[float, float]
) -> np.ndarray:
    """``T_building_camera`` of the Scout's camera ``distance_m`` from ``item``'s wall (log-uniform: the item's
    height in pixels spread evenly over its octaves), measured from the camera (0.26 m before the robot's base),
    up to half that distance aside, turned and tilted (within the PTZ's
    ``AIMED_CLOSE_UP_TILT_DEG``) so that the item's centre falls anywhere within ``AIMED_CLOSE_UP_SPAN`` of the
    image's half field of view: the item is always in view, unlike in a close-up of :func:`_camera_at_item`,
    whose robot-base distance and 0.6 m aside lose a switch from 0.35 m. A pose is drawn again (20 tries) while
    the robot's base is not on free floor or the item is too far below or above to be framed (an outlet near the
    floor from 0.3 m)."""
    viewing, camera = site.viewing, site.camera
    centre = item.face.mean(axis=0)
    n = item.normal[:2] / np.linalg.norm(item.normal[:2])
    along = np.array([-n[1], n[0]])
    half_h, half_v = math.atan(camera.width / 2 / camera.fx), math.atan(camera.height / 2 / camera.fy)
    limit = math.radians(AIMED_CLOSE_UP_TILT_DEG)
    floor_z = site.floor_z_m + rng.uniform(-0.1, 0.1)
    for _ in range(20):
        distance = math.exp(rng.uniform(math.log(distance_m[0]), math.log(distance_m[1])))
        camera_xy = centre[:2] + n * distance + along * distance * rng.uniform(-0.5, 0.5)
        to_item = centre[:2] - camera_xy
        yaw = math.atan2(to_item[1], to_item[0]) + AIMED_CLOSE_UP_SPAN * half_h * rng.uniform(-1.0, 1.0)
        base_xy = camera_xy - viewing.T_building_camera(np.array([0.0, 0.0, yaw]), 0.0)[:2, 3]
        rel = inv(viewing.T_building_camera(np.array([*base_xy, yaw]), floor_z)) @ np.r_[centre, 1.0]
        elevation = math.atan2(rel[1], rel[2])  # of the item below the level camera's axis
        cell = site.grid.cell_of(base_xy)
        framed = abs(elevation) <= limit + AIMED_CLOSE_UP_SPAN * half_v
        if framed and site.grid.inside(cell) and not site.grid.occupied[tuple(cell)]:
            break
    tilt = float(np.clip(elevation + AIMED_CLOSE_UP_SPAN * half_v * rng.uniform(-1.0, 1.0), -limit, limit))
    return viewing.T_building_camera(np.array([*base_xy, yaw, tilt]), floor_z)


def _camera_facing(
    site: SyntheticSite,
    face: np.ndarray,
    normal: np.ndarray,
    rng: np.random.Generator,
    distance_m: tuple[float, float],
    tilt_jitter_deg: float = 0.0,
) -> np.ndarray:
    """``T_building_camera`` facing the rectangle ``face`` (its outward ``normal``) from ``distance_m`` (uniform),
    moved as :func:`_camera_near` does (up to 0.2 m nearer or 0.3 m back), tilted toward its centre, then up
    to ``tilt_jitter_deg`` either way."""
    centre = face.mean(axis=0)
    n = normal[:2] / np.linalg.norm(normal[:2])
    goal = np.array([*(centre[:2] + n * rng.uniform(*distance_m)), math.atan2(-n[1], -n[0])])
    T = _camera_near(site, goal, rng, back_m=(-0.2, 0.3))
    rel = inv(T) @ np.r_[centre, 1.0]
    tilt = math.atan2(-rel[1], rel[2])
    if tilt_jitter_deg:
        tilt += math.radians(rng.uniform(-tilt_jitter_deg, tilt_jitter_deg))
    return T @ make_T(_rotation_x(tilt))


def _camera_near(
    site: SyntheticSite, goal: np.ndarray, rng: np.random.Generator, back_m: tuple[float, float] = (-0.3, 1.2)
) -> np.ndarray:
    pose = goal
    for _ in range(20):
        back, aside = rng.uniform(*back_m), rng.uniform(-0.6, 0.6)
        yaw = goal[2]
        xy = (
            goal[:2]
            - back * np.array([math.cos(yaw), math.sin(yaw)])
            + aside * np.array([-math.sin(yaw), math.cos(yaw)])
        )
        cell = site.grid.cell_of(xy)
        if site.grid.inside(cell) and not site.grid.occupied[tuple(cell)]:
            pose = np.array([*xy, yaw + math.radians(rng.uniform(-20.0, 20.0))])
            break
    T = site.viewing.T_building_camera(pose, site.floor_z_m + rng.uniform(-0.15, 0.15))
    return T @ make_T(_rotation_x(math.radians(rng.uniform(-10.0, 10.0))))


def _imaging(rng: np.random.Generator) -> Imaging:
    """Lighting and optics of one exposure: dim to bright, some vignetting, often a little blur, always noise."""
    return Imaging(
        exposure=rng.uniform(0.6, 1.3),
        vignetting=rng.uniform(0.0, 0.4),
        defocus_sigma_px=rng.uniform(0.0, 1.2) if rng.random() < 0.5 else 0.0,
        motion_blur_px=rng.uniform(0.0, 4.0) if rng.random() < 0.3 else 0.0,
        motion_blur_deg=rng.uniform(0.0, 180.0),
        noise_sigma=rng.uniform(1.0, 6.0),
    )


def labels_of(views: Sequence[ComponentView], classes: Sequence[str]) -> list[tuple[int, tuple[float, ...]]]:
    """The labels of a view: installed BIM components and defects of one of ``classes``, seen enough and
    large enough."""
    return [
        (classes.index(v.kind), v.box_px)
        for v in views
        if ((v.in_bim and v.installed) or v.kind in DEFECT_KINDS)
        and v.kind in classes
        and v.visible_share >= (MIN_VISIBLE_DEFECT_SHARE if v.kind in DEFECT_KINDS else MIN_VISIBLE_SHARE)
        and min(v.box_px[2] - v.box_px[0], v.box_px[3] - v.box_px[1]) >= MIN_BOX_PX
    ]


class SyntheticViews:
    """The labelled views of a site for ``seed``: ``view(index)`` is the same image for the same seed and
    index. Site ``index // views_per_site``'s truth is drawn from the seed and that number."""

    def __init__(
        self,
        site: SyntheticSite,
        classes: Sequence[str],
        seed: int,
        views_per_site: int = 10,
        close_up_share: float = 0.0,
        close_up_weights: Mapping[str, float] | None = None,
        close_up_camera_m: tuple[float, float] | None = None,
    ) -> None:
        unknown = [c for c in classes if c not in KINDS + DEFECT_KINDS]
        if unknown:
            raise InputError.at("Invalid classes", f"the simulated site draws no {', '.join(unknown)}", "classes")
        if not 0.0 <= close_up_share <= 1.0:
            raise InputError.at("Invalid dataset", "must be between 0 and 1", "close_up_share")
        weights = dict(close_up_weights) if close_up_weights is not None else None
        if weights is not None and (
            set(weights) - set(CLOSE_UP_KINDS) or min(weights.values(), default=0.0) < 0 or not sum(weights.values())
        ):
            raise InputError.at(
                "Invalid dataset", f"weights >= 0, not all 0, of {', '.join(CLOSE_UP_KINDS)}", "close_up_weights"
            )
        if close_up_camera_m is not None and not 0.0 < close_up_camera_m[0] <= close_up_camera_m[1]:
            raise InputError.at("Invalid dataset", "must be 0 < nearest <= furthest", "close_up_camera_m")
        self.site, self.classes, self.seed, self.views_per_site = site, tuple(classes), seed, views_per_site
        self.close_up_share, self.close_up_weights, self.close_up_camera_m = close_up_share, weights, close_up_camera_m
        self.cracked = "wall_crack" in self.classes
        self._world: tuple[int, BimWorld] | None = None  # views are asked for site by site: keep the last

    def site_of(self, index: int) -> int:
        return index // self.views_per_site

    def is_val(self, index: int) -> bool:
        return self.site_of(index) % VAL_EVERY_SITE == VAL_EVERY_SITE - 1

    def world(self, site_index: int) -> BimWorld:
        """Site ``site_index``'s world: 20 to 50 % of the components not installed, three distractors, and
        for a dataset of wall cracks ``CRACKS_PER_SITE`` of them (none otherwise)."""
        if self._world is not None and self._world[0] == site_index:
            return self._world[1]
        rng = np.random.default_rng([self.seed, site_index, 0])
        missing_share, seed = rng.uniform(0.2, 0.5), int(rng.integers(2**31))
        cracks = int(rng.integers(CRACKS_PER_SITE[0], CRACKS_PER_SITE[1] + 1)) if self.cracked else 0
        truth = site_truth(
            self.site.building,
            self.site.storey,
            missing_share=missing_share,
            distractors=3,
            obstacles=0,
            cracks=cracks,
            seed=seed,
        )
        self._world = (site_index, bim_world(self.site.building, self.site.storey, truth))
        return self._world[1]

    def _close_up_item(self, small: Sequence[SiteItem], rng: np.random.Generator) -> SiteItem:
        """The item a close-up faces: any of ``small`` alike, or with ``close_up_weights`` a kind drawn by its
        weight among the kinds of ``small`` (the site's items of a weight over 0), then one of its items
        (installed or not) alike."""
        if self.close_up_weights is None:
            return small[rng.integers(len(small))]
        kinds = sorted({item.kind for item in small})
        weights = np.array([self.close_up_weights[k] for k in kinds])
        kind = kinds[rng.choice(len(kinds), p=weights / weights.sum())]
        of_kind = [item for item in small if item.kind == kind]
        return of_kind[rng.integers(len(of_kind))]

    def view(self, index: int) -> SyntheticView:
        rng = np.random.default_rng([self.seed, index, 1])
        world = self.world(self.site_of(index))
        weights = self.close_up_weights
        small = [i for i in world.items if i.kind in CLOSE_UP_KINDS and (weights is None or weights.get(i.kind, 0) > 0)]
        if self.cracked and world.truth.cracks and rng.random() < AT_CRACK_SHARE:
            crack = world.truth.cracks[rng.integers(len(world.truth.cracks))]
            T_building_camera = _camera_at_crack(self.site, crack, rng)
        elif self.close_up_share and small and rng.random() < self.close_up_share:
            item = self._close_up_item(small, rng)
            T_building_camera = (
                _camera_at_item(self.site, item, rng)
                if self.close_up_camera_m is None
                else _camera_aimed_at_item(self.site, item, rng, self.close_up_camera_m)
            )
        else:
            T_building_camera = _jittered_camera(self.site, rng)
        imaging = _imaging(rng)
        image = render_view(world, self.site.camera, T_building_camera, imaging=imaging, seed=int(rng.integers(2**31)))
        views = project_components(world, self.site.camera, T_building_camera)
        return SyntheticView(image, T_building_camera, imaging, views, labels_of(views, self.classes))


def yolo_label_lines(labels: Sequence[tuple[int, tuple[float, ...]]], width: int, height: int) -> list[str]:
    """YOLO label rows: class, box centre and size over the image's width and height."""
    rows = []
    for class_id, (u0, v0, u1, v1) in labels:
        x, y, w, h = (u0 + u1) / 2 / width, (v0 + v1) / 2 / height, (u1 - u0) / width, (v1 - v0) / height
        rows.append(f"{class_id} {x:.6f} {y:.6f} {w:.6f} {h:.6f}")
    return rows


def write_dataset(
    out_dir: Path,
    classes: Sequence[str],
    images: int,
    *,
    seed: int = 0,
    ifc: Path = SAMPLE_FLAT,
    storey: str | None = None,
    views_per_site: int = 10,
    close_up_share: float = 0.0,
    close_up_weights: Mapping[str, float] | None = None,
    close_up_camera_m: tuple[float, float] | None = None,
) -> Path:
    """``images`` labelled views of ``ifc``'s storey (default: its first with components) as a YOLO dataset
    under ``out_dir``; the path of its ``data.yaml``. JPEG images (quality 90), deterministic per seed.
    ``close_up_share`` of the views face a switch, outlet, board or thermostat from a mission's distance (with
    ``close_up_weights``, kinds drawn by weight; with ``close_up_camera_m``, aimed from that far, as
    :class:`SyntheticViews` takes them)."""
    if images < 1:
        raise InputError.at("Invalid dataset", "must be at least 1", "images")
    building = read_ifc(ifc, threads=1)  # with threads the elements' order varies, and the drawing with it
    storey = storey or next(s.name for s in building.storeys if any(c.storey == s.name for c in building.components))
    site = synthetic_site(building, storey)
    views = SyntheticViews(site, classes, seed, views_per_site, close_up_share, close_up_weights, close_up_camera_m)
    for index in range(images):
        view = views.view(index)
        write_example(out_dir, views.is_val(index), f"{seed:04d}-{index:06d}", view.image, view.labels)
    source = {"ifc": str(ifc), "storey": storey, "seed": seed, "images": images, "close_up_share": close_up_share}
    if close_up_weights is not None or close_up_camera_m is not None:
        source |= {
            "close_up_weights": dict(close_up_weights) if close_up_weights is not None else None,
            "close_up_camera_m": list(close_up_camera_m) if close_up_camera_m is not None else None,
        }
    return write_data_yaml(out_dir, classes, source)


def write_example(
    out_dir: Path, val: bool, name: str, image: np.ndarray, labels: Sequence[tuple[int, tuple[float, ...]]]
) -> None:
    """One labelled image of a YOLO dataset under ``out_dir``: ``images/{train,val}/NAME.jpg`` (JPEG quality
    90) and its label rows in ``labels/...``."""
    split = "val" if val else "train"
    for part in ("images", "labels"):
        (out_dir / part / split).mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_dir / "images" / split / f"{name}.jpg"), image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    height, width = image.shape[:2]
    rows = yolo_label_lines(labels, width, height)
    (out_dir / "labels" / split / f"{name}.txt").write_text("".join(f"{r}\n" for r in rows))


def write_data_yaml(out_dir: Path, classes: Sequence[str], source: Mapping[str, object]) -> Path:
    """The ``data.yaml`` Ultralytics reads for the dataset under ``out_dir`` (both splits' folders made, an
    empty one too), ``source`` telling how it was made; its path."""
    for part in ("images", "labels"):
        for split in ("train", "val"):
            (out_dir / part / split).mkdir(parents=True, exist_ok=True)
    config = {
        "path": str(out_dir.resolve()),
        "train": "images/train",
        "val": "images/val",
        "names": dict(enumerate(classes)),
        "source": dict(source),
    }
    data_yaml = out_dir / "data.yaml"
    data_yaml.write_text(yaml.safe_dump(config, sort_keys=False))
    return data_yaml


def merge_datasets(data_yaml: Path, datasets: Sequence[Path]) -> Path:
    """One ``data.yaml`` over several datasets of the same classes (Ultralytics takes lists of image folders),
    e.g. one building each; its path."""
    parts = [Path(d).resolve() for d in datasets]
    names = [yaml.safe_load((p / "data.yaml").read_text())["names"] for p in parts]
    if any(n != names[0] for n in names):
        raise InputError.at("Invalid datasets", "their classes differ", "merge")
    config = {
        "train": [str(p / "images" / "train") for p in parts],
        "val": [str(p / "images" / "val") for p in parts],
        "names": names[0],
    }
    data_yaml.write_text(yaml.safe_dump(config, sort_keys=False))
    return data_yaml


def _kind_weights(text: str) -> dict[str, float]:
    """``switch=3,outlet=3,board=1`` as ``{"switch": 3.0, ...}`` (the kinds are checked by SyntheticViews)."""
    try:
        return {kind.strip(): float(weight) for kind, weight in (part.split("=") for part in text.split(","))}
    except ValueError:
        raise argparse.ArgumentTypeError(f"not KIND=WEIGHT,...: {text!r}") from None


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="dataset folder (with --merge: the data.yaml to write)")
    parser.add_argument("--images", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ifc", default=str(SAMPLE_FLAT))
    parser.add_argument("--task", default="installation", choices=("installation", "wall_defects"))
    parser.add_argument(
        "--close-up-share", type=float, default=0.0, help="share of views facing a switch, outlet, board or thermostat"
    )
    parser.add_argument(
        "--close-up-weights",
        type=_kind_weights,
        help="close-ups' kinds by weight, e.g. switch=3,outlet=3,board=1,thermostat=1 (default: every item alike)",
    )
    parser.add_argument(
        "--close-up-camera-m",
        type=float,
        nargs=2,
        metavar=("NEAREST", "FURTHEST"),
        help="aim close-ups from this far, from the camera (default: 0.35-2.4 m from the robot's base, 0.6 m aside)",
    )
    parser.add_argument("--merge", nargs="+", metavar="DATASET", help="only write one data.yaml over these datasets")
    args = parser.parse_args(argv)
    if args.merge:
        print(merge_datasets(Path(args.out), [Path(d) for d in args.merge]))
        return
    classes = load_registry().task(args.task).classes
    data_yaml = write_dataset(
        Path(args.out),
        classes,
        args.images,
        seed=args.seed,
        ifc=Path(args.ifc),
        close_up_share=args.close_up_share,
        close_up_weights=args.close_up_weights,
        close_up_camera_m=tuple(args.close_up_camera_m) if args.close_up_camera_m else None,
    )
    print(data_yaml)


if __name__ == "__main__":
    main()
