"""The simulated inspection site built from a BIM: what is really there, and what the Scout's camera sees of it.

The second paper (section III.C.1, Fig. 4) generates its 3D simulation world from the BIM; here that world is
one storey of a :class:`~app.bim.building.Building`, drawn with the project's renderer (``sim.render``):

- :class:`SiteTruth` says what the site holds, as the BIM does not: per component GUID whether it is
  installed (a seeded share of places is missing; components the BIM holds twice at one place are one
  object, installed or missing together), *distractors* (things on walls that look like components where the
  BIM has none, such as the paper's thermal controller), *wall cracks* (thin dark branching lines in the
  plaster beside components, :class:`WallCrack`) and *unmapped obstacles* (a pallet) as footprints;
- :func:`bim_world` turns the storey into textured quads: every wall's (and column's) planar faces split into
  trapezoids around their openings, other elements by their larger planar faces (a table's top, not its
  curved legs), slabs replaced by a floor and a ceiling, the parts of a component left to it, and each
  component as the truth says (a door leaf with handles or an empty dark opening, a framed window or none, a
  switch plate or a bare back box, a grey distribution board or a box with loose cables);
- :func:`render_view` renders the BGR image of a camera at ``T_building_camera`` (optical frame: x right,
  y down, z forward; the transform maps camera coordinates to the building frame) under the renderer's
  lighting, blur and noise; :func:`project_components` gives each visible component's pixel box in that view
  and the share of its face the camera sees (the ground truth for detector labels and goal-point checks);
- :func:`obstacles_grid` adds the unmapped obstacles to a map: the simulator's lidar sees them, the
  navigation map does not.

Openings without a component (a door removed from the truth's BIM) stay open: the view through them ends at
the rooms' own walls, as every surface of the storey is drawn. A missing door or window is drawn as a dark
pane in its opening, so the detector sees an empty opening rather than the next room.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import cv2
import numpy as np

from app.bim.building import Building, Component, Element, Storey, component_kind
from app.bim.coincident import coincident_groups, group_of
from app.bim.maps import (
    FLOOR_CLEARANCE_M,
    ROBOT_HEIGHT_M,
    occupancy_grid,
    rasterise_band,
    standing_in,
    storey_named,
)
from app.bim.visibility import FACE_SAMPLES_PER_SIDE, VISIBLE_PART_SAMPLES_PER_SIDE, seen_extent
from app.geometry.transforms import apply, inv
from app.navigation.grid import OccupancyGrid
from app.vision.camera import Camera
from sim.bim_textures import (
    TEXELS_PER_M,
    component_texture,
    crack_texture,
    pallet_texture,
    surface_patch,
    surface_size,
    surface_texture,
)
from sim.render import Imaging, Renderer, Scene, TexturedQuad

Z = np.array([0.0, 0.0, 1.0])
SURFACE_CLASSES = frozenset({"IfcWall", "IfcWallStandardCase", "IfcColumn", "IfcCurtainWall"})
"""Walls and columns, drawn face by face in plaster; other elements (furniture, stairs, railings) show only
their planar faces of ``_MIN_FURNITURE_FACE_M2`` or more (a table's top, not its curved legs)."""
_MIN_FURNITURE_FACE_M2 = 0.02
FLOOR_CLASSES = frozenset({"IfcSlab", "IfcCovering", "IfcRoof", "IfcFooting", "IfcPile"})
"""Slabs, finishes, roofs and foundations: the floor and ceiling quads stand for them."""
_EPS_M = 1e-4  # planes and heights closer than this are one
_MIN_EDGE_M = 0.002  # a trapezoid's side shorter than this (a gable's apex) is widened to it
_TEXELS_PER_ITEM_M = 400  # component textures: texels per metre of their face


@dataclass(frozen=True)
class WallItem:
    """A thing on a wall that the BIM does not list (a distractor): placed like a component (``position``:
    bottom centre, midway through its depth; ``normal`` out of its face)."""

    name: str
    kind: str  # a texture kind of sim.bim_textures: "thermostat"
    position: np.ndarray
    normal: np.ndarray
    width_m: float
    height_m: float
    depth_m: float


@dataclass(frozen=True)
class WallCrack:
    """A crack in a wall face's plaster, drawn as a decal 1 mm off the face: ``face`` (TL, TR, BR, BL, building
    frame) is the rectangle tightly around it, ``normal`` out of the wall. ``plane_left_m`` and ``plane_top_m``
    are the rectangle's top-left in the wall face's plane coordinates (so the decal continues the face's
    plaster), ``strokes`` the crack's polylines, each ``(points, width_m)`` with points in metres from the
    rectangle's top-left (x right, y down), and ``darkness`` how much of the plaster's light the crack takes
    (0: none, 1: black)."""

    name: str
    face: np.ndarray
    normal: np.ndarray
    plane_left_m: float
    plane_top_m: float
    strokes: tuple[tuple[np.ndarray, float], ...]
    darkness: float

    @property
    def size_m(self) -> tuple[float, float]:
        return float(np.linalg.norm(self.face[1] - self.face[0])), float(np.linalg.norm(self.face[3] - self.face[0]))


@dataclass(frozen=True)
class Obstacle:
    """An obstacle the map lacks, standing on the floor: ``footprint_xy`` (4 x 2, counter-clockwise,
    building frame, metres) and its height."""

    name: str
    footprint_xy: np.ndarray
    height_m: float


@dataclass
class SiteTruth:
    """What the simulated site holds: per component GUID whether it is installed, the distractors on its
    walls and the obstacles on its floor."""

    installed: dict[str, bool]
    distractors: list[WallItem] = field(default_factory=list)
    obstacles: list[Obstacle] = field(default_factory=list)
    cracks: list[WallCrack] = field(default_factory=list)

    @property
    def missing(self) -> list[str]:
        return sorted(guid for guid, there in self.installed.items() if not there)


PALLET_M = (1.2, 0.8, 0.144)  # a EUR pallet: length, width, height
THERMOSTAT_M = (0.09, 0.12, 0.025)  # the paper's thermal controller: width, height, depth


def site_truth(
    building: Building,
    storey: str,
    *,
    missing_share: float = 0.3,
    distractors: int = 1,
    obstacles: int = 1,
    cracks: int = 0,
    seed: int = 0,
) -> SiteTruth:
    """A seeded site for ``storey``: ``missing_share`` of its components' places not installed, ``distractors``
    thermostats on wall faces that face the building's inside, away from every component, ``obstacles``
    pallets on free floor inside (at least 0.3 m from walls and each other) and ``cracks`` wall cracks
    beside components (:func:`_place_cracks`). The cracks are drawn last, so a site's other contents are
    the same for a seed whatever their number.

    A place is one component, or a coincident group (:func:`app.bim.coincident.coincident_groups`: the BIM
    holds one object there twice), which is one physical object: its members are installed or missing
    together, as a camera sees them. Without such groups the places are the components, drawn as before."""
    rng = np.random.default_rng(seed)
    level = storey_named(building, storey)
    components = [c for c in building.components if c.storey == storey]
    guids = sorted(c.guid for c in components)
    groups = group_of(coincident_groups(components))
    place = {g: groups[g].guids[0] if g in groups else g for g in guids}
    places = sorted(set(place.values()))
    drawn = set(rng.choice(places, size=round(missing_share * len(places)), replace=False)) if places else set()
    missing = {g for g in guids if place[g] in drawn}
    grid = occupancy_grid(building, storey)
    inside = _inside(building, storey, grid)
    placed = _place_distractors(building, level, distractors, grid, inside, rng)
    return SiteTruth(
        {g: g not in missing for g in guids},
        placed,
        _place_obstacles(grid, inside, obstacles, rng),
        _place_cracks(building, level, cracks, grid, inside, placed, rng),
    )


def _inside(building: Building, storey: str, grid: OccupancyGrid) -> np.ndarray:
    """Free cells of ``grid`` that the outside does not reach with every door closed (all free cells when
    the closed storey still leaks, e.g. a doorway without a door)."""
    closed = occupancy_grid(building, storey, doors="closed")
    _, labels = cv2.connectedComponents((~closed.occupied).astype(np.uint8), connectivity=4)
    border = np.unique(np.r_[labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    inside = ~np.isin(labels, border) & ~closed.occupied
    return inside if inside.any() else ~grid.occupied


def _wall_faces(building: Building, level: Storey) -> list[_PlanarFace]:
    """The storey's upright wall (and column) faces of more than 1 m2."""
    return [
        face
        for e in _storey_elements(building, level.name)
        if e.ifc_class in SURFACE_CLASSES
        for face in _planar_faces(e.vertices, e.faces)
        if abs(face.normal[2]) < 1e-3 and face.area_m2 > 1.0
    ]


def _place_distractors(
    building: Building, level: Storey, count: int, grid: OccupancyGrid, inside: np.ndarray, rng: np.random.Generator
) -> list[WallItem]:
    width, height, depth = THERMOSTAT_M
    faces = _wall_faces(building, level)
    area = np.array([f.area_m2 for f in faces])
    taken = [c.position[:2] for c in building.components if c.storey == level.name]
    items: list[WallItem] = []
    for _ in range(50 * count):
        if len(items) == count or not faces:
            break
        face = faces[rng.choice(len(faces), p=area / area.sum())]
        lo, hi = face.uv.min(axis=(0, 1)), face.uv.max(axis=(0, 1))
        r = rng.uniform(lo[0] + 0.2, hi[0] - 0.2) if hi[0] - lo[0] > 0.4 else lo[0]
        z = level.elevation_m + rng.uniform(1.3, 1.5)
        corners = np.array([[r + dr * width / 2, z + dz * height / 2] for dr in (-1, 1) for dz in (-1, 1)])
        point = face.point(r, z)
        front = grid.cell_of(point[:2] + face.normal[:2] * 0.3)
        if not (
            face.contains(corners)
            and grid.inside(front)
            and inside[tuple(front)]
            and all(np.linalg.norm(point[:2] - t) >= 0.6 for t in taken)
        ):
            continue
        position = point + face.normal * depth / 2 - Z * height / 2
        items.append(WallItem(f"distractor-{len(items)}", "thermostat", position, face.normal, width, height, depth))
        taken.append(point[:2])
    return items


CRACK_LENGTH_M = (0.25, 0.9)  # the main line's length
CRACK_WIDTH_M = (0.0015, 0.005)  # its width where it starts (it tapers to a third; branches are thinner)
CRACK_DARKNESS = (0.45, 0.85)


def crack_strokes(rng: np.random.Generator, heading_rad: float) -> list[tuple[np.ndarray, float]]:
    """A crack's polylines (metres, from its start; x right, y down, as a wall is seen): a main line of
    ``CRACK_LENGTH_M`` wandering from ``heading_rad`` in jagged 1.5 cm steps, thinning along, and up to three
    branches leaving it at 25 to 60 degrees, a third to two thirds as long. Each polyline is split into
    pieces of one width each (a line thinning along is several strokes)."""

    def wander(start: np.ndarray, heading: float, length_m: float, width_m: float) -> list[tuple[np.ndarray, float]]:
        steps = max(3, round(length_m / 0.015))
        turns = heading + np.cumsum(rng.normal(0.0, 0.25, steps)) + rng.normal(0.0, 0.05) * np.arange(steps)
        points = start + np.cumsum(0.015 * np.column_stack([np.cos(turns), np.sin(turns)]), axis=0)
        points = np.vstack([start, points + rng.normal(0.0, 0.0015, points.shape)])  # the jagged edge
        pieces = 4
        cut = np.linspace(0, steps, pieces + 1).round().astype(int)
        return [
            (points[a : b + 1], width_m * (1.0 - 0.67 * k / (pieces - 1)))
            for k, (a, b) in enumerate(itertools.pairwise(cut))
        ]

    length, width = rng.uniform(*CRACK_LENGTH_M), rng.uniform(*CRACK_WIDTH_M)
    strokes = wander(np.zeros(2), heading_rad, length, width)
    main = np.vstack([p for p, _ in strokes])
    for _ in range(rng.integers(0, 4)):
        at = main[rng.integers(len(main) // 5, len(main) - 1)]
        side = rng.choice([-1.0, 1.0]) * np.radians(rng.uniform(25.0, 60.0))
        strokes += wander(at, heading_rad + side, length * rng.uniform(0.33, 0.67), width * rng.uniform(0.35, 0.6))
    return strokes


def _place_cracks(
    building: Building,
    level: Storey,
    count: int,
    grid: OccupancyGrid,
    inside: np.ndarray,
    distractors: list[WallItem],
    rng: np.random.Generator,
) -> list[WallCrack]:
    """``count`` cracks in the plaster of wall faces that face the building's inside, each starting 5 to
    40 cm beside a component on its host wall (where cracks start: at openings and boxes cut into a wall)
    at 0.3 to 2 m above the floor, running up or down at 20 to 70 degrees off the vertical; clear of every
    component, distractor and other crack by 3 cm."""
    if count <= 0:
        return []
    faces = _wall_faces(building, level)
    components = [c for c in building.components if c.storey == level.name]
    cracks: list[WallCrack] = []
    taken: list[tuple[_PlanarFace, np.ndarray]] = []  # (face, r/z box) of what a crack must keep clear of
    for face in faces:
        for c in components:
            taken.append((face, _rz_box(face, c.position, c.normal, c.width_m, c.height_m, c.depth_m)))
        for d in distractors:
            taken.append((face, _rz_box(face, d.position, d.normal, d.width_m, d.height_m, d.depth_m)))
    for _ in range(50 * count):
        if len(cracks) == count or not components or not faces:
            break
        c = components[rng.integers(len(components))]
        hosts = [f for f in faces if abs(f.normal @ c.normal) > 0.95 and abs((c.position - f.origin) @ f.normal) < 0.4]
        if not hosts:
            continue
        face = hosts[rng.integers(len(hosts))]
        side = rng.choice([-1.0, 1.0])
        r0 = (c.position - face.origin) @ face.right + side * (c.width_m / 2 + rng.uniform(0.05, 0.4))
        z0 = level.elevation_m + rng.uniform(0.3, 2.0)
        heading = np.pi / 2 + rng.choice([-1.0, 1.0]) * np.radians(rng.uniform(20.0, 70.0))  # from the vertical
        strokes = crack_strokes(rng, heading if rng.random() < 0.5 else heading + np.pi)
        points = np.vstack([p for p, _ in strokes])
        step = 1.0 / TEXELS_PER_M  # the box on the plaster's texel grid, so its decal continues the plaster
        left = np.floor((r0 + points[:, 0].min() - 0.005) / step) * step
        right = np.ceil((r0 + points[:, 0].max() + 0.005) / step) * step
        top = np.ceil((z0 - points[:, 1].min() + 0.005) / step) * step
        bottom = np.floor((z0 - points[:, 1].max() - 0.005) / step) * step
        box = np.array([left, bottom, right, top])
        corners = np.array([[left, bottom], [left, top], [right, bottom], [right, top]])
        front = grid.cell_of(face.point((left + right) / 2, (bottom + top) / 2)[:2] + face.normal[:2] * 0.3)
        if not (
            face.contains(corners)
            and grid.inside(front)
            and inside[tuple(front)]
            and bottom > level.elevation_m + 0.05
            and not any(f is face and _overlap(box, other, 0.03) for f, other in taken)
        ):
            continue
        shift = np.array([r0 - left, top - z0])  # strokes from the box's top-left
        placed = tuple((p + shift, w) for p, w in strokes)
        quad = np.array([face.point(left, top), face.point(right, top), face.point(right, bottom),
                         face.point(left, bottom)]) + face.normal * 0.001  # fmt: skip
        darkness = float(rng.uniform(*CRACK_DARKNESS))
        cracks.append(WallCrack(f"crack-{len(cracks)}", quad, face.normal, left, top, placed, darkness))
        taken.append((face, box))
    return cracks


def _rz_box(
    face: _PlanarFace, position: np.ndarray, normal: np.ndarray, width_m: float, height_m: float, depth_m: float
) -> np.ndarray:
    """The r/z box (``r_min, z_min, r_max, z_max``) a component or item takes on ``face``'s plane, when it
    sits in or on that wall (parallel and within its depth plus 0.4 m of it); an empty box otherwise."""
    if abs(face.normal @ normal) < 0.95 or abs((position - face.origin) @ face.normal) > depth_m / 2 + 0.4:
        return np.array([np.inf, np.inf, -np.inf, -np.inf])
    r = (position - face.origin) @ face.right
    return np.array([r - width_m / 2, position[2], r + width_m / 2, position[2] + height_m])


def _overlap(a: np.ndarray, b: np.ndarray, margin_m: float) -> bool:
    return bool(a[0] < b[2] + margin_m and b[0] < a[2] + margin_m and a[1] < b[3] + margin_m and b[1] < a[3] + margin_m)


def _place_obstacles(grid: OccupancyGrid, inside: np.ndarray, count: int, rng: np.random.Generator) -> list[Obstacle]:
    length, width, height = PALLET_M
    placed: list[Obstacle] = []
    free = (~grid.occupied).astype(np.uint8)
    for k in range(count):
        clearance_m = cv2.distanceTransform(free, cv2.DIST_L2, 5) * grid.resolution_m
        cells = np.argwhere((clearance_m >= np.hypot(length, width) / 2 + 0.3) & inside)
        if not len(cells):
            break
        centre = grid.centre_of(cells[rng.integers(len(cells))])
        yaw = rng.uniform(0.0, np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [length / 2, width / 2]
        footprint = centre + corners @ np.array([[c, s], [-s, c]])
        placed.append(Obstacle(f"pallet-{k}", footprint, height))
        cv2.fillPoly(free, [grid.cell_of(footprint)[:, ::-1].astype(np.int32)], 0)
    return placed


def obstacles_grid(world: BimWorld, grid: OccupancyGrid) -> OccupancyGrid:
    """A copy of ``grid`` with the world's unmapped obstacles in it, cut over the same band as the maps."""
    out = OccupancyGrid(grid.occupied.copy(), grid.resolution_m, grid.origin_xy)
    level = world.storey.elevation_m
    solids = [_prism(o.name, o.footprint_xy, level, level + o.height_m) for o in world.truth.obstacles]
    if solids:
        rasterise_band(out, solids, level + FLOOR_CLEARANCE_M, level + ROBOT_HEIGHT_M)
    return out


# ---- the world as quads ------------------------------------------------------------------------------


@dataclass(frozen=True)
class SiteItem:
    """A component or distractor as drawn: its front face (TL, TR, BR, BL in the building frame, as seen
    from its front) and whether it is installed."""

    guid: str  # the component's GUID, or the distractor's name
    ifc_class: str | None  # None for a distractor
    kind: str
    installed: bool
    face: np.ndarray
    normal: np.ndarray
    double_sided: bool


@dataclass(frozen=True)
class ComponentView:
    """One component (or distractor) in one view: its pixel box ``(u_min, v_min, u_max, v_max)`` clipped
    to the image, and ``visible_share``, the share of its face inside the image and not hidden."""

    guid: str
    ifc_class: str | None
    kind: str
    installed: bool
    box_px: tuple[float, float, float, float]
    visible_share: float

    @property
    def in_bim(self) -> bool:
        return self.ifc_class is not None


@dataclass
class BimWorld:
    """One storey of the simulated site: its quads, the items drawn among them and the truth they follow."""

    building: Building
    storey: Storey
    truth: SiteTruth
    scene: Scene
    items: list[SiteItem]
    quad_item: np.ndarray  # per quad of the scene: the index of the item it draws, or -1
    _renderers: dict[tuple, Renderer] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.corners = np.array([q.corners_world for q in self.scene.quads]).reshape(-1, 4, 3)
        self.double_sided = np.array([q.double_sided for q in self.scene.quads], bool)


def bim_world(building: Building, storey: str, truth: SiteTruth | None = None) -> BimWorld:
    """The simulated site of ``storey`` as the truth says (by default every component installed, nothing else)."""
    level = storey_named(building, storey)
    truth = truth or SiteTruth({c.guid: True for c in building.components if c.storey == storey})
    components = {c.guid: c for c in building.components if c.storey == storey}
    elements = [
        e
        for e in _storey_elements(building, storey)
        if e.guid not in components and not any(_part_of(e, c) for c in components.values())
    ]
    floor_z, ceiling_z = level.elevation_m, _ceiling_m(building, level, elements)
    quads: list[TexturedQuad] = []
    for element in elements:
        if element.ifc_class in SURFACE_CLASSES:
            quads += _surface_quads(element)
        elif element.ifc_class not in FLOOR_CLASSES and element.vertices[:, 2].max() <= ceiling_z + 0.1:
            quads += _surface_quads(element, "furniture", min_area_m2=_MIN_FURNITURE_FACE_M2)
    extent = np.concatenate([e.vertices[:, :2] for e in elements] or [np.zeros((1, 2))])
    quads += _floor_and_ceiling(extent.min(axis=0) - 0.5, extent.max(axis=0) + 0.5, floor_z, ceiling_z)
    quad_item = [-1] * len(quads)
    items = [_component_item(c, truth.installed.get(c.guid, True)) for c in components.values()]
    items += [_distractor_item(d) for d in truth.distractors]
    drawings = [_item_quads(item) for item in items]
    items += [SiteItem(k.name, None, "wall_crack", True, k.face, k.normal, False) for k in truth.cracks]
    drawings += [[_crack_quad(k)] for k in truth.cracks]
    for index, drawn in enumerate(drawings):
        quads += drawn
        quad_item += [index] * len(drawn)
    for obstacle in truth.obstacles:
        top, side = pallet_texture("top"), pallet_texture("side")
        drawn = _box_quads(obstacle.footprint_xy, floor_z, floor_z + obstacle.height_m, side, obstacle.name, top)
        quads += drawn
        quad_item += [-1] * len(drawn)
    return BimWorld(building, level, truth, Scene(quads, background=(40, 40, 40)), items, np.array(quad_item))


def render_view(
    world: BimWorld, camera: Camera, T_building_camera: np.ndarray, *, imaging: Imaging | None = None, seed: int = 0
) -> np.ndarray:
    """The BGR image (uint8, H x W x 3) ``camera`` takes at ``T_building_camera``; deterministic per ``seed``."""
    key = (camera.K.tobytes(), camera.dist.tobytes(), camera.width, camera.height)
    if key not in world._renderers:
        world._renderers[key] = Renderer(camera)
    renderer = world._renderers[key]
    T_camera_building = inv(T_building_camera)
    seen = _in_view(world, renderer, T_camera_building) if world.scene.quads else []
    return renderer.render(Scene(seen, world.scene.background), T_camera_building, imaging, seed=seed, channels=3)


def _in_view(world: BimWorld, renderer: Renderer, T_camera_building: np.ndarray) -> list[TexturedQuad]:
    """The quads that can show in the view: not wholly outside one side of the renderer's canvas frustum or
    nearer than its near plane, and not turned away (unless double-sided). All quads at once."""
    corners = world.corners @ T_camera_building[:3, :3].T + T_camera_building[:3, 3]  # (Q, 4, 3) camera
    x, y, z = corners[..., 0], corners[..., 1], corners[..., 2]
    (fx, fy), (cx, cy) = np.diag(renderer.canvas_K)[:2], renderer.canvas_K[:2, 2]
    width, height = renderer.canvas_size
    outside = (z <= renderer.near_m).all(axis=1)
    for plane in (
        (x - (width - cx) / fx * z),
        ((-cx - 1) / fx * z - x),
        (y - (height - cy) / fy * z),
        ((-cy - 1) / fy * z - y),
    ):
        outside |= (plane > 0).all(axis=1)
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 3] - corners[:, 0])
    away = np.einsum("ij,ij->i", normal, corners[:, 0]) <= 0
    keep = ~outside & (~away | world.double_sided)
    return [world.scene.quads[i] for i in np.flatnonzero(keep)]


def project_components(
    world: BimWorld,
    camera: Camera,
    T_building_camera: np.ndarray,
    *,
    samples: int = FACE_SAMPLES_PER_SIDE,
    visible_boxes: bool = False,
) -> list[ComponentView]:
    """Every component and distractor the camera sees at ``T_building_camera``: its face's pixel box (the
    image of its outline, distortion included, clipped to the image; with ``visible_boxes``, of the outline
    of the part of it no other quad hides, :func:`_unhidden_part`, as a trained detector boxes what it sees
    where a wall or a jamb hides a strip) and the share of ``samples`` x ``samples`` points on its face
    (cell centres, as goal points sample a face: ``app.bim.visibility``) that are in the image and not
    hidden by another quad of the world."""
    T_camera_building = inv(T_building_camera)
    eye = T_building_camera[:3, 3]
    occluders = world.corners
    views = []
    for index, item in enumerate(world.items):
        centre = item.face.mean(axis=0)
        if not item.double_sided and item.normal @ (eye - centre) <= 0:
            continue  # seen from behind
        if np.isnan(camera.project(apply(T_camera_building, item.face))).any():
            continue  # partly behind the camera
        part = _unhidden_part(eye, item.face, occluders[world.quad_item != index]) if visible_boxes else item.face
        if part is None:
            continue
        outline = _face_points(part, np.linspace(0.0, 1.0, 9), edges_only=True)
        uv = camera.project(apply(T_camera_building, outline))
        lo = np.clip(uv.min(axis=0), 0.0, [camera.width - 1, camera.height - 1])
        hi = np.clip(uv.max(axis=0), 0.0, [camera.width - 1, camera.height - 1])
        if (hi <= lo).any():
            continue
        inner = _face_points(item.face, (np.arange(samples) + 0.5) / samples)
        inner_uv = camera.project(apply(T_camera_building, inner))
        in_image = (
            (inner_uv[:, 0] >= -0.5)
            & (inner_uv[:, 0] <= camera.width - 0.5)
            & (inner_uv[:, 1] >= -0.5)
            & (inner_uv[:, 1] <= camera.height - 0.5)
        )
        hidden = _hidden(eye, inner, occluders[world.quad_item != index])
        share = float(np.mean(in_image & ~hidden))
        if share > 0:
            box = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
            views.append(ComponentView(item.guid, item.ifc_class, item.kind, item.installed, box, share))
    return views


# ---- geometry ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _PlanarFace:
    """One plane of an element's mesh: its triangles in plane coordinates (r right, u up as seen from the
    front, i.e. from the side the normal points to)."""

    normal: np.ndarray
    origin: np.ndarray
    right: np.ndarray
    up: np.ndarray
    uv: np.ndarray  # (T, 3, 2)

    @property
    def area_m2(self) -> float:
        e1, e2 = self.uv[:, 1] - self.uv[:, 0], self.uv[:, 2] - self.uv[:, 0]
        return float(np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum() / 2)

    def point(self, r: float, z: float) -> np.ndarray:
        """The point of a vertical face at plane coordinate ``r`` and building height ``z`` (its u)."""
        return self.origin + r * self.right + z * self.up

    def contains(self, uv: np.ndarray) -> bool:
        """Whether every point (N x 2 plane coordinates) lies on the face (inside one of its triangles)."""
        a, b, c = self.uv[:, 0], self.uv[:, 1], self.uv[:, 2]

        def side(p: np.ndarray, q: np.ndarray) -> np.ndarray:
            return (q[:, 0] - p[:, 0]) * (uv[:, None, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (uv[:, None, 0] - p[:, 0])

        s1, s2, s3 = side(a, b), side(b, c), side(c, a)
        inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
        return bool(inside.any(axis=1).all())


def _planar_faces(vertices: np.ndarray, faces: np.ndarray) -> list[_PlanarFace]:
    """The mesh's triangles grouped by the plane they lie in."""
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1)
    keep = length > 1e-9
    tri, n = tri[keep], n[keep] / length[keep, None]
    offset = np.einsum("ij,ij->i", n, tri[:, 0])
    keys = np.c_[np.round(n * 1e3), np.round(offset / _EPS_M / 10)].astype(np.int64)
    _, group = np.unique(keys, axis=0, return_inverse=True)
    out = []
    for g in range(group.max() + 1 if len(group) else 0):
        members = tri[group.ravel() == g]
        normal = n[group.ravel() == g].mean(axis=0)
        normal /= np.linalg.norm(normal)
        vertical = abs(normal[2]) < 0.9
        reference = Z if vertical else np.array([0.0, 1.0, 0.0])
        up = reference - normal * (normal @ reference)
        up /= np.linalg.norm(up)
        right = np.cross(up, normal)
        origin = normal * float(np.mean(members @ normal))
        if vertical:  # plane coordinate u is then the building height
            origin = origin - up * (origin @ up)
        rel = members - origin
        out.append(_PlanarFace(normal, origin, right, up, np.stack([rel @ right, rel @ up], axis=-1)))
    return out


def _trapezoids(uv: np.ndarray) -> list[np.ndarray]:
    """The union of triangles (T, 3, 2) as trapezoids (TL, TR, BR, BL in plane coordinates, u up): one per
    run of covered r in each strip between consecutive heights of the corners (no corner lies inside a
    strip, so each run's sides are straight)."""
    levels = np.unique(np.round(uv[:, :, 1].ravel() / _EPS_M)) * _EPS_M
    a, b = uv, np.roll(uv, -1, axis=1)  # the three edges of every triangle
    out = []
    for u0, u1 in itertools.pairwise(levels):
        low, high = np.minimum(a[:, :, 1], b[:, :, 1]), np.maximum(a[:, :, 1], b[:, :, 1])
        spans = (low <= u0 + _EPS_M / 2) & (high >= u1 - _EPS_M / 2) & (high - low > _EPS_M / 2)
        rows = np.flatnonzero(spans.sum(axis=1) == 2)  # triangles across this strip: two edges span it
        if not len(rows):
            continue
        ea, eb, es = a[rows], b[rows], spans[rows]
        mid, bottom, top = (_edge_r(ea, eb, es, u) for u in (0.5 * (u0 + u1), u0, u1))
        k = np.arange(len(rows))
        left_edge, right_edge = np.nanargmin(mid, axis=1), np.nanargmax(mid, axis=1)
        left, right = mid[k, left_edge], mid[k, right_edge]
        runs: list[list[int]] = []  # [first triangle, triangle reaching furthest right]
        for i in np.argsort(left):
            if runs and left[i] <= right[runs[-1][1]] + _EPS_M:
                if right[i] > right[runs[-1][1]]:
                    runs[-1][1] = i
            else:
                runs.append([i, i])
        for i, j in runs:
            tl, tr = top[i, left_edge[i]], top[j, right_edge[j]]
            bl, br = bottom[i, left_edge[i]], bottom[j, right_edge[j]]
            (tl, tr), (bl, br) = _widened(tl, tr), _widened(bl, br)
            out.append(np.array([[tl, u1], [tr, u1], [br, u0], [bl, u0]]))
    return out


def _edge_r(a: np.ndarray, b: np.ndarray, spans: np.ndarray, u: float) -> np.ndarray:
    """Where each spanning edge (a to b, plane coordinates) is at height ``u``: r, NaN for the others."""
    t = (u - a[:, :, 1]) / np.where(spans, b[:, :, 1] - a[:, :, 1], 1.0)
    return np.where(spans, a[:, :, 0] + t * (b[:, :, 0] - a[:, :, 0]), np.nan)


def _widened(left: float, right: float) -> tuple[float, float]:
    """A side of a trapezoid, widened to ``_MIN_EDGE_M`` when shorter (an apex), so the quad stays a quad."""
    if right - left >= _MIN_EDGE_M:
        return left, right
    centre = (left + right) / 2
    return centre - _MIN_EDGE_M / 2, centre + _MIN_EDGE_M / 2


def _surface_quads(element: Element, material: str = "plaster", min_area_m2: float = 0.0) -> list[TexturedQuad]:
    """The element's planar faces of at least ``min_area_m2``, as trapezoids of the material."""
    quads = []
    for face in _planar_faces(element.vertices, element.faces):
        if face.area_m2 < min_area_m2:
            continue
        for trap in _trapezoids(face.uv):
            corners = face.origin + trap[:, :1] * face.right + trap[:, 1:] * face.up
            left, top = trap[:, 0].min(), trap[:, 1].max()
            texture = surface_patch(material, left, top, np.ptp(trap[:, 0]), np.ptp(trap[:, 1]))
            quads.append(TexturedQuad(corners, texture, gain=_gain(face.normal), name=element.guid))
    return quads


def _gain(normal: np.ndarray) -> float:
    """Brightness of a surface facing ``normal`` under a light from above and one side."""
    light = np.array([0.45, 0.3, 0.84])
    return float(0.8 + 0.2 * normal @ light)


def _box_quads(footprint: np.ndarray, z0: float, z1: float, side, name: str, top=None) -> list[TexturedQuad]:
    """The top and the four sides of a prism over a counter-clockwise footprint (4 x 2)."""
    quads = []
    for k in range(4):
        a, b = footprint[k], footprint[(k + 1) % 4]
        corners = np.array([[*a, z1], [*b, z1], [*b, z0], [*a, z0]])
        outward = np.array([b[1] - a[1], a[0] - b[0], 0.0]) / max(np.linalg.norm(b - a), 1e-12)
        quads.append(TexturedQuad(corners, side, gain=_gain(outward), name=name))
    p = footprint
    top_corners = np.array([[*p[3], z1], [*p[2], z1], [*p[1], z1], [*p[0], z1]])
    quads.append(TexturedQuad(top_corners, top or side, gain=_gain(Z), name=name))
    return quads


def _floor_and_ceiling(lo: np.ndarray, hi: np.ndarray, floor_z: float, ceiling_z: float) -> list[TexturedQuad]:
    w, d = surface_size(hi[0] - lo[0]), surface_size(hi[1] - lo[1])
    floor = np.array(
        [[lo[0], hi[1], floor_z], [hi[0], hi[1], floor_z], [hi[0], lo[1], floor_z], [lo[0], lo[1], floor_z]]
    )
    ceiling = floor[[3, 2, 1, 0]] + [0.0, 0.0, ceiling_z - floor_z]
    return [
        TexturedQuad(floor, surface_texture("concrete", w, d), gain=0.95, name="floor"),
        TexturedQuad(ceiling, surface_texture("ceiling", w, d), gain=0.7, name="ceiling"),
    ]


def _prism(name: str, footprint: np.ndarray, z0: float, z1: float) -> Element:
    """A closed mesh of the prism over a counter-clockwise footprint (4 x 2), as a BIM element."""
    vertices = np.r_[np.c_[footprint, np.full(4, z0)], np.c_[footprint, np.full(4, z1)]]
    faces = [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7]]
    for k in range(4):
        j = (k + 1) % 4
        faces += [[k, j, 4 + j], [k, 4 + j, 4 + k]]
    return Element(name, "IfcBuildingElementProxy", name, None, None, vertices, np.array(faces, np.int32))


def _face_corners(position: np.ndarray, normal: np.ndarray, width_m: float, height_m: float) -> np.ndarray:
    """TL, TR, BR, BL of an upright face whose bottom centre is ``position``, seen from ``normal``'s side."""
    right = np.cross(Z, normal)
    half = right * width_m / 2
    top = Z * height_m
    return np.array([position - half + top, position + half + top, position + half, position - half])


def _component_item(component: Component, installed: bool) -> SiteItem:
    """A component's drawn face: doors and windows midway through their wall's opening, a wall-mounted
    item's front face, or, not installed, its bare back box on the wall (the size of a 75 mm box, or the
    whole board's recess)."""
    kind = component_kind(component.ifc_class)
    n, half_depth = component.normal, component.depth_m / 2
    if kind in ("door", "window"):
        face = _face_corners(component.position, n, component.width_m, component.height_m)
        return SiteItem(component.guid, component.ifc_class, kind, installed, face, n, True)
    face = _face_corners(component.position + n * (half_depth + 0.002), n, component.width_m, component.height_m)
    if not installed:
        centre = face.mean(axis=0)
        scale = 1.0 if kind == "board" else min(1.0, 0.075 / max(component.width_m, component.height_m))
        face = centre + (face - centre) * scale - n * component.depth_m
    return SiteItem(component.guid, component.ifc_class, kind, installed, face, n, False)


def _distractor_item(item: WallItem) -> SiteItem:
    face = _face_corners(
        item.position + item.normal * (item.depth_m / 2 + 0.002), item.normal, item.width_m, item.height_m
    )
    return SiteItem(item.name, None, item.kind, True, face, item.normal, False)


def _item_quads(item: SiteItem) -> list[TexturedQuad]:
    """The quads that draw one item as it is: installed or not."""
    width = float(np.linalg.norm(item.face[1] - item.face[0]))
    height = float(np.linalg.norm(item.face[3] - item.face[0]))
    size = (max(8, round(width * _TEXELS_PER_ITEM_M)), max(8, round(height * _TEXELS_PER_ITEM_M)))
    if item.kind in ("door", "window") or item.installed:
        texture = component_texture(item.kind, item.installed, *size)
        quads = [TexturedQuad(item.face, texture, double_sided=item.double_sided, name=item.guid)]
        if item.kind == "door" and item.installed:
            quads += [_handle(item, side) for side in (1.0, -1.0)]
        return quads
    texture = component_texture("board" if item.kind == "board" else "bare", False, *size)
    return [TexturedQuad(item.face, texture, name=item.guid)]


def _crack_quad(crack: WallCrack) -> TexturedQuad:
    """A crack's decal: the plaster its wall face shows there, at a texel a millimetre, with the crack in it."""
    width_m, height_m = crack.size_m
    texture = crack_texture(crack.plane_left_m, crack.plane_top_m, width_m, height_m, crack.strokes, crack.darkness)
    return TexturedQuad(crack.face, texture, gain=_gain(crack.normal), name=crack.name)


def _handle(item: SiteItem, side: float) -> TexturedQuad:
    """A door handle 1 cm off the leaf (``side`` +1: in front, -1: behind), 0.12 m in from the leaf's right
    edge (as seen from the front), 1 m above the floor."""
    right = (item.face[1] - item.face[0]) / np.linalg.norm(item.face[1] - item.face[0])
    centre = item.face[2] - right * 0.12 + Z * 1.0 + item.normal * 0.01 * side
    across, high = right * 0.06 * side, Z * 0.012  # seen from behind, its right is the leaf's left
    corners = np.array([centre - across + high, centre + across + high, centre + across - high, centre - across - high])
    return TexturedQuad(corners, component_texture("handle", True, 16, 8), name=item.guid)


def _face_points(face: np.ndarray, steps: np.ndarray, edges_only: bool = False) -> np.ndarray:
    """Points of a quad face at plane coordinates ``steps`` x ``steps`` (0..1 from TL), or only its outline."""
    s, t = np.meshgrid(steps, steps)
    s, t = s.ravel(), t.ravel()
    if edges_only:
        on_edge = (s == steps[0]) | (s == steps[-1]) | (t == steps[0]) | (t == steps[-1])
        s, t = s[on_edge], t[on_edge]
    tl, tr, _, bl = face
    return tl + s[:, None] * (tr - tl) + t[:, None] * (bl - tl)


def _unhidden_part(eye: np.ndarray, face: np.ndarray, quads: np.ndarray) -> np.ndarray | None:
    """The part of a quad ``face`` (TL, TR, BR, BL) that ``quads`` leave in sight of ``eye``, as a quad: the
    bounding rectangle of its unhidden samples on a ``VISIBLE_PART_SAMPLES_PER_SIDE`` grid
    (:func:`app.bim.visibility.seen_extent`); None when all are hidden. Only the quads whose bounding boxes
    meet that of the eye and the face can hide it."""
    n = VISIBLE_PART_SAMPLES_PER_SIDE
    points = _face_points(face, (np.arange(n) + 0.5) / n)  # rows downward from TL, columns rightward
    span = np.vstack([face, eye[None]])
    near = (quads.min(axis=1) <= span.max(axis=0)).all(axis=1) & (quads.max(axis=1) >= span.min(axis=0)).all(axis=1)
    extent = seen_extent(~_hidden(eye, points, quads[near]).reshape(n, n))
    if extent is None:
        return None
    c0, c1, r0, r1 = extent
    tl, tr, _, bl = face
    right, down = tr - tl, bl - tl
    return np.array([tl + c * right + r * down for c, r in ((c0, r0), (c1, r0), (c1, r1), (c0, r1))])


def _hidden(eye: np.ndarray, points: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Whether the segment from ``eye`` to each point crosses one of ``quads`` (Q, 4, 3) before it (more than
    5 mm before: the point's own surface does not hide it). Moller-Trumbore over both triangles of every quad."""
    tri = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    direction = points - eye  # (S, 3): t = 1 at the point
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(direction[:, None, :], e2[None])  # (S, T, 3)
    det = np.einsum("stk,tk->st", p, e1)
    ok = np.abs(det) > 1e-12
    inv_det = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = eye - tri[:, 0]  # (T, 3)
    u = np.einsum("stk,tk->st", p, s) * inv_det
    q = np.cross(s, e1)  # (T, 3)
    v = np.einsum("sk,tk->st", direction, q) * inv_det
    t = np.einsum("tk,tk->t", e2, q)[None, :] * inv_det
    margin = 1.0 - 0.005 / np.linalg.norm(direction, axis=1)[:, None]
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6) & (t < margin)
    return hit.any(axis=1)


def _storey_elements(building: Building, storey: str) -> list[Element]:
    """The elements the site of ``storey`` draws: those that stand in its space up to the next storey's floor
    (:func:`app.bim.maps.standing_in` over the band from ``FLOOR_CLEARANCE_M`` above its floor to that much
    below the next floor, 3 m without one), the map's rule, but another storey's slabs, which the floor and
    ceiling quads stand for. Duplex's Level 2 draws the two Level 1 walls up to the roof, one the host of a
    Level 2 door, which the BIM's visibility (``app.bim.visibility.Occluders``, every element) sees hiding
    the door's edges and top."""
    level = storey_named(building, storey)
    above = [s.elevation_m for s in building.storeys if s.elevation_m > level.elevation_m]
    height_m = min(above, default=level.elevation_m + 3.0) - level.elevation_m
    return [
        e
        for e in standing_in(building, storey, (FLOOR_CLEARANCE_M, height_m - FLOOR_CLEARANCE_M))
        if e.storey in (storey, None) or e.ifc_class not in FLOOR_CLASSES
    ]


def _part_of(element: Element, component: Component, margin_m: float = 0.02) -> bool:
    """Whether a (non-wall) element lies within a component's box: a part of it, as IfcOpenHouse builds its
    windows from members and plates; the component's own drawing replaces it."""
    if element.ifc_class in SURFACE_CLASSES:
        return False
    right = np.cross(Z, component.normal)
    rel = element.vertices - component.position
    half = np.array([component.width_m / 2, component.depth_m / 2]) + margin_m
    across, through, up = rel @ right, rel @ component.normal, rel[:, 2]
    return bool(
        (np.abs(across) <= half[0]).all()
        and (np.abs(through) <= half[1]).all()
        and (up >= -margin_m).all()
        and (up <= component.height_m + margin_m).all()
    )


def _ceiling_m(building: Building, level: Storey, elements: list[Element]) -> float:
    """The ceiling's height: the lowest top of the storey's walls taller than 2 m, no higher than the next
    storey's floor (the floor + 2.7 m without such walls)."""
    above = [s.elevation_m for s in building.storeys if s.elevation_m > level.elevation_m + 2.0]
    tops = [
        e.vertices[:, 2].max()
        for e in elements
        if e.ifc_class in SURFACE_CLASSES and e.vertices[:, 2].max() - level.elevation_m > 2.0
    ]
    ceiling = min(tops) if tops else level.elevation_m + 2.7
    return min([ceiling, *above])
