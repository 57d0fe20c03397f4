"""What a robot's camera sees of a component from a pose on the floor: framing, occlusion, size in pixels.

A component's *face* is the rectangle a robot looks at, `width_m` by `height_m`: a door's or window's midway
through its wall's opening, a wall-mounted item's front. Camera poses come as `T_building_camera`, the optical
frame (x right, y down, z forward) in the building frame. A face point counts as seen when it projects inside
the image and the segment from the camera to it meets no element of the building other than the item itself;
hits inside the item's own volume (its host wall when the wall was not cut by an opening) do not count either,
but the sides of a wall's opening do: seen obliquely, they hide part of a door or window.
:func:`visible_part` gives the part of a face a camera sees (the bounding rectangle, on the face, of its samples
seen), which a detector boxes and the BIM filter judges a partly hidden item from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from app.bim.building import Component, Element
from app.vision.camera import Camera

FACE_SAMPLES_PER_SIDE = 5  # 25 face points, at the centres of a 5 x 5 grid (inset by a tenth of each side)
# Elements that are no obstacle to sight: spaces, openings and other virtual or annotation geometry.
NOT_OCCLUDING = frozenset(
    {"IfcSpace", "IfcOpeningElement", "IfcOpeningStandardCase", "IfcVirtualElement", "IfcAnnotation", "IfcGrid"}
)
_BOX_MARGIN_M = 0.02  # hits this far in front of or behind the item's own box belong to it
_SKIP_M = 1e-4  # how far past an ignored hit a ray goes on
_MAX_SKIPS = 8  # ignored hits followed along one ray before it counts as blocked


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass(frozen=True)
class Face:
    """The rectangle of a component a robot looks at, in the building frame."""

    centre: np.ndarray  # (3,)
    normal: np.ndarray  # (3,) horizontal, out of the face
    right: np.ndarray  # (3,) horizontal, along the face, to the right as seen from the front
    corners: np.ndarray  # (4, 3): bottom-left, bottom-right, top-right, top-left as seen from the front
    points: np.ndarray  # (FACE_SAMPLES_PER_SIDE**2, 3) sample points on it


def fills_opening(component: Component) -> bool:
    """Doors and windows sit in their wall's opening; other components are mounted on a wall's face."""
    return component.ifc_class.startswith(("IfcDoor", "IfcWindow"))


def face_of(component: Component, samples_per_side: int = FACE_SAMPLES_PER_SIDE) -> Face:
    """The face of `component` a robot looks at: a door's or window's midway through its opening (where its
    leaf or pane is, as the simulated site draws it), a wall-mounted item's front."""
    normal = _unit(np.array([component.normal[0], component.normal[1], 0.0], dtype=float))
    right = np.array([normal[1], -normal[0], 0.0])  # seen from the front, looking along -normal
    up = np.array([0.0, 0.0, 1.0])
    out_m = 0.0 if fills_opening(component) else component.depth_m / 2
    centre = np.asarray(component.position, dtype=float) + normal * out_m + up * component.height_m / 2
    half_w, half_h = component.width_m / 2, component.height_m / 2
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    corners = centre + signs[:, :1] * half_w * right + signs[:, 1:] * half_h * up
    steps = (np.arange(samples_per_side) + 0.5) / samples_per_side * 2 - 1  # cell centres in [-1, 1]
    su, sv = np.meshgrid(steps, steps)
    points = centre + su.reshape(-1, 1) * half_w * right + sv.reshape(-1, 1) * half_h * up
    return Face(centre, normal, right, corners, points)


def pixels_of(points_building: np.ndarray, T_building_camera: np.ndarray, camera: Camera) -> np.ndarray:
    """Pixels (P, N, 2) of building-frame points (N, 3) from camera poses (P, 4, 4); NaN behind the camera."""
    T = np.asarray(T_building_camera, dtype=float).reshape(-1, 4, 4)
    R, t = T[:, :3, :3], T[:, :3, 3]
    points = np.asarray(points_building, dtype=float).reshape(-1, 3)
    p_camera = np.einsum("pji,pnj->pni", R, points[None] - t[:, None])  # R^T (X - t) per pose
    return camera.project(p_camera.reshape(-1, 3)).reshape(len(T), len(points), 2)


def inside_image(uv: np.ndarray, camera: Camera) -> np.ndarray:
    """Whether pixels (..., 2) lie in the image (its edges are half a pixel beyond the outer pixel centres)."""
    u, v = uv[..., 0], uv[..., 1]
    with np.errstate(invalid="ignore"):
        return (u >= -0.5) & (u <= camera.width - 0.5) & (v >= -0.5) & (v <= camera.height - 0.5)


class Occluders:
    """The building's elements as one ray-casting scene (Embree through trimesh when installed)."""

    def __init__(self, elements: list[Element]):
        solid = [e for e in elements if e.ifc_class not in NOT_OCCLUDING and len(e.faces)]
        self.guids = np.array([e.guid for e in solid], dtype=object)
        if not solid:
            self._rays = None
            return
        vertices = [np.asarray(e.vertices, dtype=float) for e in solid]
        # Shift to the model's middle: Embree casts in float32, and georeferenced models sit far from 0.
        self._offset = np.concatenate(vertices).mean(axis=0)
        starts = np.cumsum([0] + [len(v) for v in vertices[:-1]])
        faces = np.concatenate([np.asarray(e.faces, dtype=np.int64) + s for e, s in zip(solid, starts, strict=True)])
        self._face_element = np.repeat(np.arange(len(solid)), [len(e.faces) for e in solid])
        mesh = trimesh.Trimesh(np.concatenate(vertices) - self._offset, faces, process=False)
        self._rays = mesh.ray

    def blocked(self, origins: np.ndarray, targets: np.ndarray, item: Component, own_volume: bool = True) -> np.ndarray:
        """Whether each segment origin -> target (N, 3) meets an element other than `item` before its end
        (hits inside the item's own volume not counted, unless `own_volume` is False)."""
        origins = np.asarray(origins, dtype=float).reshape(-1, 3)
        targets = np.asarray(targets, dtype=float).reshape(-1, 3)
        blocked = np.zeros(len(origins), dtype=bool)
        if self._rays is None or not len(origins):
            return blocked
        directions = targets - origins
        lengths = np.linalg.norm(directions, axis=1)
        directions = directions / np.maximum(lengths, 1e-12)[:, None]
        box = _ItemBox(item)
        travelled = np.zeros(len(origins))
        live = np.arange(len(origins))
        for _ in range(_MAX_SKIPS):
            starts = origins[live] + directions[live] * travelled[live, None] - self._offset
            locations, hit_rays, hit_faces = self._rays.intersects_location(
                starts, directions[live], multiple_hits=False
            )
            rays = live[hit_rays]
            points = locations + self._offset
            t = np.einsum("ij,ij->i", points - origins[rays], directions[rays])
            before_end = t < lengths[rays] - _SKIP_M
            own = self.guids[self._face_element[hit_faces]] == item.guid
            own |= box.contains(points) if own_volume else False
            blocked[rays[before_end & ~own]] = True
            live = rays[before_end & own]  # rays that went through the item's own geometry go on
            if not len(live):
                return blocked
            travelled[live] = t[before_end & own] + _SKIP_M
        blocked[live] = True
        return blocked

    def cut_for(self, item: Component) -> bool:
        """Whether a door's or window's host wall is cut for it: the line along its normal through its face's
        centre, across its depth, meets no other element."""
        face = face_of(item, samples_per_side=1)
        reach = face.normal * (item.depth_m / 2 + _BOX_MARGIN_M)
        return not self.blocked((face.centre + reach)[None], (face.centre - reach)[None], item, own_volume=False)[0]


class _ItemBox:
    """The component's own volume: its depth a little enlarged (its frame, a wall not cut for it), its width
    and height a little reduced, so that the sides of its wall's opening still hide what they hide."""

    def __init__(self, item: Component):
        face = face_of(item, samples_per_side=1)
        self.centre = np.asarray(item.position, dtype=float) + np.array([0.0, 0.0, item.height_m / 2])
        self.axes = np.stack([face.normal, face.right, np.array([0.0, 0.0, 1.0])])
        margin = np.array([_BOX_MARGIN_M, -_BOX_MARGIN_M / 2, -_BOX_MARGIN_M / 2])
        self.half = np.array([item.depth_m, item.width_m, item.height_m]) / 2 + margin

    def contains(self, points: np.ndarray) -> np.ndarray:
        local = (np.asarray(points, dtype=float) - self.centre) @ self.axes.T
        return np.all(np.abs(local) <= self.half, axis=-1)


@dataclass(frozen=True)
class Views:
    """What each of P camera poses sees of one component."""

    framed: np.ndarray  # (P,) bool: the face is before the camera, faces it, and its four corners are in the image
    coverage: np.ndarray  # (P,) share of its face points inside the image and unoccluded
    height_px: np.ndarray  # (P,) the face's height in the image (its corners' vertical extent; 0 behind the camera)


def views_of(
    item: Component,
    T_building_camera: np.ndarray,
    camera: Camera,
    occluders: Occluders | None,
    margin: float = 0.0,
) -> Views:
    """What cameras at `T_building_camera` (P, 4, 4) see of `item` (no occlusion when `occluders` is None).

    The face counts as framed when it fits the image enlarged by `margin` about its centre (the paper's
    scaling factor s: 0.1 keeps a tenth of the item's size around it inside the image).
    """
    face = face_of(item)
    T = np.asarray(T_building_camera, dtype=float).reshape(-1, 4, 4)
    facing = (T[:, :3, 3] - face.centre) @ face.normal > 0
    corners_uv = pixels_of(face.corners, T, camera)
    enlarged = face.centre + (face.corners - face.centre) * (1 + margin)
    framed = facing & inside_image(pixels_of(enlarged, T, camera), camera).all(axis=1)
    seen = _seen_points(item, face, T, camera, occluders)
    before = facing & np.isfinite(corners_uv).all(axis=(1, 2))
    v = np.where(before[:, None], corners_uv[..., 1], 0.0)
    return Views(framed, seen.mean(axis=1), v.max(axis=1) - v.min(axis=1))


def _seen_points(
    item: Component, face: Face, T: np.ndarray, camera: Camera, occluders: Occluders | None, own_volume: bool = True
) -> np.ndarray:
    """(P, N): whether each of the face's sample points is in the image of each camera (P, 4, 4) facing the
    face, and (with `occluders`) unoccluded (`Occluders.blocked`'s `own_volume`)."""
    origins = T[:, :3, 3]
    facing = (origins - face.centre) @ face.normal > 0
    seen = inside_image(pixels_of(face.points, T, camera), camera) & facing[:, None]
    if occluders is not None and seen.any():
        pose, point = np.nonzero(seen)
        seen[pose, point] = ~occluders.blocked(origins[pose], face.points[point], item, own_volume)
    return seen


VISIBLE_PART_SAMPLES_PER_SIDE = 20  # a face's visible part to a twentieth of its width and height


def seen_extent(seen: np.ndarray) -> tuple[float, float, float, float] | None:
    """The bounding rectangle of the seen cells of a grid of face samples (`seen`: rows x columns, bool, one
    sample at each cell's centre), each seen cell whole: (first, last) column and (first, last) row as
    fractions 0..1 of the grid's width and height, `(c0, c1, r0, r1)`; None when no sample is seen. A column
    (row) counts when at least half as many of its samples are seen as of the fullest column's (row's): a
    ray now and then slipping between the triangles of a wall at a grazing angle does not widen it."""
    if not seen.any():
        return None
    cols, rows = seen.sum(axis=0), seen.sum(axis=1)
    cols, rows = np.flatnonzero(2 * cols >= cols.max()), np.flatnonzero(2 * rows >= rows.max())
    n_rows, n_cols = seen.shape
    return cols.min() / n_cols, (cols.max() + 1) / n_cols, rows.min() / n_rows, (rows.max() + 1) / n_rows


@dataclass(frozen=True)
class VisiblePart:
    """The part of a component's face a camera sees: the bounding rectangle of its unoccluded in-image face
    samples, in the face's plane about its centre (`right_m` along `Face.right`, `up_m` upward; each a
    (low, high) pair), and the share of the samples seen."""

    right_m: tuple[float, float]
    up_m: tuple[float, float]
    share: float

    @property
    def width_m(self) -> float:
        return self.right_m[1] - self.right_m[0]

    @property
    def height_m(self) -> float:
        return self.up_m[1] - self.up_m[0]

    @property
    def centre_m(self) -> tuple[float, float]:
        """Its centre (right, up) from the face's centre."""
        return (self.right_m[0] + self.right_m[1]) / 2, (self.up_m[0] + self.up_m[1]) / 2

    def is_whole(self, item: Component, tolerance_m: float = 1e-6) -> bool:
        """Whether it is `item`'s whole face."""
        return self.width_m >= item.width_m - tolerance_m and self.height_m >= item.height_m - tolerance_m


def visible_part(
    item: Component,
    T_building_camera: np.ndarray,
    camera: Camera,
    occluders: Occluders | None,
    samples_per_side: int = VISIBLE_PART_SAMPLES_PER_SIDE,
) -> VisiblePart | None:
    """The part of `item`'s face (:func:`face_of`, seen from the side its normal points to) the camera at
    `T_building_camera` (4, 4) sees: face samples on a `samples_per_side` grid in the image and unoccluded
    (as :func:`views_of` counts them; where its wall is cut for it, `Occluders.cut_for`, whatever of the wall
    lies within its volume hides too: an opening narrower than the door the BIM sizes with its casing,
    duplex's 1.02 m doors in 0.86 m openings, hides the leaf's edges midway through the wall), bounded by
    :func:`seen_extent`; None when it sees none of it."""
    return visible_parts(item, np.asarray(T_building_camera, dtype=float).reshape(1, 4, 4), camera, occluders,
                         samples_per_side)[0]  # fmt: skip


def visible_parts(
    item: Component,
    T_building_camera: np.ndarray,
    camera: Camera,
    occluders: Occluders | None,
    samples_per_side: int = VISIBLE_PART_SAMPLES_PER_SIDE,
) -> list[VisiblePart | None]:
    """:func:`visible_part` from each of the camera poses `T_building_camera` (P, 4, 4)."""
    face = face_of(item, samples_per_side)
    T = np.asarray(T_building_camera, dtype=float).reshape(-1, 4, 4)
    own_volume = occluders is None or not (fills_opening(item) and occluders.cut_for(item))
    seen = _seen_points(item, face, T, camera, occluders, own_volume)
    w, h = item.width_m, item.height_m
    parts: list[VisiblePart | None] = []
    for row in seen:
        extent = seen_extent(row.reshape(samples_per_side, samples_per_side))  # rows upward, columns rightward
        if extent is None:
            parts.append(None)
            continue
        c0, c1, r0, r1 = extent
        parts.append(VisiblePart((w * (c0 - 0.5), w * (c1 - 0.5)), (h * (r0 - 0.5), h * (r1 - 0.5)), float(row.mean())))
    return parts
