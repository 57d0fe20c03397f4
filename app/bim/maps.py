"""Occupancy maps of a storey from its BIM, and the ROS ``map_server`` files that carry them.

The second paper (section III.C.1) turns the BIM's floor plan into the robot's navigation map instead of
scanning the site first. Here a cell is occupied when any physical element of the storey has solid in the
*band* from the floor + 5 cm to the robot's height above that cell: one horizontal plane would miss low
obstacles (a kerb, a pallet of tiles) and overhangs (a table top, a low beam) that stop a robot all the same.
The grid's origin is in the building frame, so the map needs no hand alignment (the paper aligned by hand).

How a solid's band is rasterised without a loop over triangles: the projection of (solid within the band)
is the projection of its surface clipped to the band, together with its cross-section at the band's
bottom (the columns that are inside the solid over the whole band). Surface pieces are filled by scanline
(cell centres) and their outlines drawn with ``cv2.polylines`` (so a face seen edge-on, a wall's side,
still marks the cells it crosses); the cross-section is filled by even-odd scanline over the segments where
each element's triangles cross the band's bottom. Both run as NumPy over all triangles at once.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml

from app.bim.building import Building, Element, Storey
from app.core.problems import InputError
from app.navigation.grid import OccupancyGrid

ROBOT_HEIGHT_M = 1.0
"""The Scout 2.0's body is about 0.35 m high, but the paper's robot carries its PTZ camera and lidar on a mast
(about 1.0-1.3 m at the camera): what it must pass under is the mast. 1.0 m keeps table tops and window sills
in the map while a door's head (2 m) and ceilings stay out."""

FLOOR_CLEARANCE_M = 0.05
"""The band starts this far above the storey's floor, above floor finishes and slab tolerances."""

NON_PHYSICAL_CLASSES = frozenset(
    {
        "IfcSpace",
        "IfcOpeningElement",
        "IfcOpeningStandardCase",
        "IfcVoidingFeature",
        "IfcAnnotation",
        "IfcSite",
        "IfcGrid",
        "IfcVirtualElement",
        "IfcSpatialZone",
        "IfcExternalSpatialElement",
        "IfcBuilding",
        "IfcBuildingStorey",
        "IfcZone",
    }
)
"""IFC classes whose geometry is no matter a robot can bump into."""

DOOR_CLASSES = frozenset({"IfcDoor", "IfcDoorStandardCase"})

STAIR_CLASSES = frozenset({"IfcStair", "IfcStairFlight"})
RISER_M = 0.25
"""A flight of another storey that comes up to within this of a storey's floor ends at that floor: the floor
has a hole over it (the stairwell), which a wheeled robot must keep out of."""

MAP_VERSION = 2
"""Raised whenever the same ``Building`` gives a different map, so that maps stored under an older rule are
rendered again (the API keeps a model's maps in a folder named by it). 2: elements of other storeys that
stand in the band count, and the stairwells over other storeys' flights (duplex's Level 2 gained two Level 1
walls, four stair railings and two stairwells)."""

FREE_VALUE, OCCUPIED_VALUE = 254, 0  # map_server's trinary image values with negate 0
_MAX_CELLS = 200_000_000  # refuse a map larger than this (a hostile extent or a too fine resolution)
_SUBPIXEL_BITS = 8  # fixed-point bits of the outline coordinates handed to OpenCV


def occupancy_grid(
    building: Building,
    storey: str,
    *,
    resolution_m: float = 0.05,
    band_m: tuple[float, float] = (FLOOR_CLEARANCE_M, ROBOT_HEIGHT_M),
    doors: Literal["open", "closed"] = "open",
    margin_m: float = 0.5,
) -> OccupancyGrid:
    """The cells of ``storey`` where an element has solid within ``band_m`` (metres above the storey's floor).

    The elements that stand in the storey's space count (:func:`standing_in`: its own, and those of another
    storey or of none that reach into the band, as a wall of the storey below that rises through it does),
    and so does the whole footprint of another storey's flight that comes up to the floor (:func:`stairwells`);
    spaces, openings and other non-physical classes never do. Doors are left out when ``doors="open"``
    (the wall's opening is already cut out of the wall's solid) and drawn when ``"closed"``. The grid covers
    the XY extent of the storey's elements plus ``margin_m``, its origin snapped to a multiple of
    ``resolution_m`` in the building frame so that maps of different storeys line up cell for cell.
    """
    level = storey_named(building, storey).elevation_m
    if not resolution_m > 0:
        raise InputError.at("Invalid map", "must be a positive number of metres", "resolution_m")
    if doors not in ("open", "closed"):
        raise InputError.at("Invalid map", "must be 'open' or 'closed'", "doors")
    z0, z1 = level + band_m[0], level + band_m[1]
    if not z1 > z0:
        raise InputError.at("Invalid map", "the band's top must be above its bottom", "band_m")
    elements = [
        e for e in standing_in(building, storey, band_m) if not (doors == "open" and e.ifc_class in DOOR_CLASSES)
    ]
    extent = [e.vertices[:, :2] for e in elements if e.storey == storey] or [e.vertices[:, :2] for e in elements]
    if not extent:
        raise InputError.at("No map", f"storey {storey!r} has no physical element with geometry", "storey")
    xy = np.concatenate(extent)
    lo = np.round(np.floor((xy.min(axis=0) - margin_m) / resolution_m) * resolution_m, 9)
    shape = np.ceil((xy.max(axis=0) + margin_m - lo) / resolution_m).astype(np.int64)[::-1]  # rows (y), cols (x)
    if int(shape[0]) * int(shape[1]) > _MAX_CELLS:
        raise InputError.at("Invalid map", f"{shape[0]} x {shape[1]} cells is too many", "resolution_m")
    grid = OccupancyGrid(np.zeros(tuple(shape), bool), float(resolution_m), (float(lo[0]), float(lo[1])))
    rasterise_band(grid, elements, z0, z1)
    wells = stairwells(building, storey)
    if wells:  # their whole footprint: their solid from its lowest point up to the band's top
        rasterise_band(grid, wells, min(e.vertices[:, 2].min() for e in wells), z1)
    return grid


def standing_in(building: Building, storey: str, band_m: tuple[float, float]) -> list[Element]:
    """The physical elements that stand in ``storey``'s space: all of its own, and those of another storey
    or of none whose geometry reaches into ``band_m`` (metres above the storey's floor, ends included).

    An IFC holds an element in the storey it starts on: duplex's Level 1 holds two partition walls up to the
    roof (2.6-6.0 m, one the host of a Level 2 door) and four stair railings up to Level 2 + 1.1 m, which a
    robot on Level 2 meets all the same. An element of the storey above that hangs down into the band (a
    beam, a flight reaching down) counts likewise, and so does a slab that reaches in (a landing); the
    floor slab of the storey above, over the robot's band, does not. A flight of the storey below that ends
    at this storey's floor stays out, its treads under the band: the map takes its stairwell apart
    (:func:`stairwells`). Only each mesh's height range is tested;
    :func:`rasterise_band` clips the solids to the band. Spaces, openings, other non-physical classes and
    elements without faces never count."""
    level = storey_named(building, storey).elevation_m
    z0, z1 = level + band_m[0], level + band_m[1]
    return [
        e
        for e in building.elements
        if len(e.faces) and e.ifc_class not in NON_PHYSICAL_CLASSES and (e.storey == storey or _reaches(e, z0, z1))
    ]


def stairwells(building: Building, storey: str) -> list[Element]:
    """The stair flights of other storeys that come up through ``storey``'s floor, or to within ``RISER_M``
    of it: the storey's floor is open over them, and the map marks their whole footprint. Duplex's two
    Level 1 flights end 5 cm under Level 2's floor (3.05 m), under the map's band, where only their guard
    rails stand: the stairwell between a rail and the outer wall was free on Level 2's map, and the start of
    a leg lay in it. A storey's own flights are left to the band, as every element of it: their lower steps
    are in its map, the part a robot passes under is not."""
    level = storey_named(building, storey).elevation_m
    return [
        e
        for e in building.elements
        if e.ifc_class in STAIR_CLASSES
        and e.storey != storey
        and len(e.faces)
        and e.vertices[:, 2].min() < level - RISER_M <= e.vertices[:, 2].max()
    ]


def rasterise_band(grid: OccupancyGrid, elements: list[Element], z0: float, z1: float) -> None:
    """Mark in ``grid`` every cell where one of ``elements`` has solid between heights ``z0`` and ``z1``."""
    triangles = np.concatenate([e.vertices[e.faces] for e in elements])  # (T, 3, 3)
    owner = np.repeat(np.arange(len(elements)), [len(e.faces) for e in elements])
    origin = np.array(grid.origin_xy)

    def to_px(xy: np.ndarray) -> np.ndarray:  # pixel centres at integers: (col, row)
        return (xy - origin) / grid.resolution_m - 0.5

    occupied = grid.occupied.view(np.uint8)
    # The surface within the band: triangles clipped to it, each a convex polygon of up to 5 corners.
    polygons = to_px(_clip_to_band(triangles, z0, z1)[:, :, :2])
    outlines = np.round(polygons * (1 << _SUBPIXEL_BITS)).astype(np.int32)
    cv2.polylines(occupied, list(outlines), True, 1, lineType=cv2.LINE_8, shift=_SUBPIXEL_BITS)
    # Columns inside a solid through the whole band: its cross-section at the bottom, filled even-odd.
    segments, segment_owner = _plane_segments(triangles, owner, z0)
    spans = (
        _convex_spans(polygons, grid.shape[0]),
        _even_odd_spans(to_px(segments[:, :, :2]), segment_owner, grid.shape[0]),
    )
    _fill_spans(occupied, *(np.concatenate([s[k] for s in spans]) for k in range(3)))


def storey_named(building: Building, name: str) -> Storey:
    """The storey called ``name``; otherwise ``InputError`` naming the storeys the model has."""
    for storey in building.storeys:
        if storey.name == name:
            return storey
    known = ", ".join(repr(s.name) for s in building.storeys) or "none"
    raise InputError.at("Unknown storey", f"no storey named {name!r}; the model has {known}", "storey")


def _reaches(element: Element, z0: float, z1: float) -> bool:
    z = element.vertices[:, 2]
    return bool(z.max() >= z0 and z.min() <= z1)


def _clip_to_band(triangles: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """Triangles (T, 3, 3) clipped to ``z0 <= z <= z1`` (Sutherland-Hodgman, all at once): the polygons
    (P, 5, 3) of those that reach into the band, padded by repeating their last corner. Only triangles
    that cross a plane of the band are clipped."""
    z = triangles[:, :, 2]
    low, high = z.min(axis=1), z.max(axis=1)
    within = (low >= z0) & (high <= z1)
    whole = triangles[within][:, [0, 1, 2, 2, 2]]
    polygon = triangles[~within & (high >= z0) & (low <= z1)]
    valid = np.ones(polygon.shape[:2], bool)
    for height, sign in ((z0, 1.0), (z1, -1.0)):
        polygon, valid = _clip_halfspace(polygon, valid, height, sign)
    keep = valid.any(axis=1)
    polygon, valid = polygon[keep], valid[keep]
    order = np.argsort(~valid, axis=1, kind="stable")  # valid corners first, in their order
    polygon = np.take_along_axis(polygon, order[:, :, None], axis=1)[:, :5]
    count = np.minimum(valid.sum(axis=1), 5)
    pad = np.arange(5)[None, :] >= count[:, None]
    last = polygon[np.arange(len(polygon)), count - 1]
    polygon[pad] = np.broadcast_to(last[:, None, :], polygon.shape)[pad]
    return np.concatenate([whole, polygon])


def _clip_halfspace(polygon: np.ndarray, valid: np.ndarray, height: float, sign: float):
    """Clip padded polygons (P, N, 3) with corner mask (P, N) to ``sign * (z - height) >= 0``: (P, 2N, 3)."""
    count = valid.sum(axis=1)
    n = polygon.shape[1]
    k = np.arange(n)
    nxt = np.where(k[None, :] + 1 < count[:, None], k[None, :] + 1, 0)  # the next valid corner, cyclically
    a, b = polygon, np.take_along_axis(polygon, nxt[:, :, None], axis=1)
    da, db = sign * (a[:, :, 2] - height), sign * (b[:, :, 2] - height)
    inside_a, inside_b = da >= 0, db >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(inside_a != inside_b, da / (da - db), 0.0)
    crossing = a + t[:, :, None] * (b - a)
    out = np.stack([a, crossing], axis=2).reshape(len(polygon), 2 * n, 3)
    out_valid = np.stack([valid & inside_a, valid & (inside_a != inside_b)], axis=2).reshape(len(polygon), 2 * n)
    order = np.argsort(~out_valid, axis=1, kind="stable")
    return np.take_along_axis(out, order[:, :, None], axis=1), np.take_along_axis(out_valid, order, axis=1)


def _convex_spans(px: np.ndarray, rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row, first and last column of the cell centres inside each convex polygon (P, K, 2) in pixels."""
    y = px[:, :, 1]
    r0 = np.clip(np.ceil(y.min(axis=1)), 0, rows).astype(np.int64)
    r1 = np.clip(np.floor(y.max(axis=1)), -1, rows - 1).astype(np.int64)
    n = np.maximum(r1 - r0 + 1, 0)
    which = np.repeat(np.arange(len(px)), n)
    row = np.repeat(r0, n) + (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n))
    a = px[which]
    b = np.roll(a, -1, axis=1)
    yr = row[:, None].astype(float)
    dy = b[:, :, 1] - a[:, :, 1]
    hit = (np.minimum(a[:, :, 1], b[:, :, 1]) <= yr) & (yr <= np.maximum(a[:, :, 1], b[:, :, 1])) & (dy != 0)
    t = (yr - a[:, :, 1]) / np.where(hit, dy, 1.0)
    x = a[:, :, 0] + t * (b[:, :, 0] - a[:, :, 0])
    lo = np.where(hit, x, np.inf).min(axis=1)
    hi = np.where(hit, x, -np.inf).max(axis=1)
    ok = hi >= lo
    return row[ok], np.ceil(lo[ok]).astype(np.int64), np.floor(hi[ok]).astype(np.int64)


def _plane_segments(triangles: np.ndarray, owner: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Where triangles cross the plane z = ``height``: segments (S, 2, 3) and the element of each."""
    below = triangles[:, :, 2] < height
    crosses = below.any(axis=1) & ~below.all(axis=1)
    tri, own, below = triangles[crosses], owner[crosses], below[crosses]
    ends = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        straddle = below[:, i] != below[:, j]
        # The lower corner first, so two triangles sharing this edge compute the very same point.
        lower = np.where(below[:, i, None], tri[:, i], tri[:, j])
        upper = np.where(below[:, i, None], tri[:, j], tri[:, i])
        t = (height - lower[:, 2]) / np.where(straddle, upper[:, 2] - lower[:, 2], 1.0)
        ends.append((lower + t[:, None] * (upper - lower), straddle))
    # A crossing triangle has exactly two straddling edges.
    points = np.stack([p for p, _ in ends], axis=1)
    mask = np.stack([s for _, s in ends], axis=1)
    order = np.argsort(~mask, axis=1, kind="stable")[:, :2]
    return np.take_along_axis(points, order[:, :, None], axis=1), own


def _even_odd_spans(px: np.ndarray, owner: np.ndarray, rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Spans of cell centres inside the closed loops each element's segments (S, 2, 2 pixels) make, by
    the even-odd rule per element and row; a row where an element's crossings are odd (an open mesh) is
    left to its outline."""
    y0, y1 = px[:, 0, 1], px[:, 1, 1]
    # Half-open in y: a row counts a segment when min <= row < max, so shared corners count once.
    r0 = np.clip(np.ceil(np.minimum(y0, y1)), 0, rows).astype(np.int64)
    r1 = np.clip(np.ceil(np.maximum(y0, y1)) - 1, -1, rows - 1).astype(np.int64)
    n = np.maximum(r1 - r0 + 1, 0)
    which = np.repeat(np.arange(len(px)), n)
    row = np.repeat(r0, n) + (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n))
    a, b = px[which, 0], px[which, 1]
    x = a[:, 0] + (row - a[:, 1]) / (b[:, 1] - a[:, 1]) * (b[:, 0] - a[:, 0])
    key = owner[which] * np.int64(rows + 1) + row
    order = np.lexsort((x, key))
    key, x, row = key[order], x[order], row[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    even = np.repeat(counts % 2 == 0, counts)
    rank = np.arange(len(key)) - np.repeat(starts, counts)
    first = np.flatnonzero(even & (rank % 2 == 0))
    lo, hi = x[first], x[first + 1]
    return row[first], np.ceil(lo).astype(np.int64), np.floor(hi).astype(np.int64)


def _fill_spans(occupied: np.ndarray, row: np.ndarray, c0: np.ndarray, c1: np.ndarray) -> None:
    """Set ``occupied[row, c0..c1]`` (inclusive, clipped to the grid) for every span, by a difference array."""
    cols = occupied.shape[1]
    c0, c1 = np.clip(c0, 0, cols), np.clip(c1, -1, cols - 1)
    ok = c1 >= c0
    if not ok.any():
        return
    diff = np.zeros((occupied.shape[0], cols + 1), np.int32)
    np.add.at(diff, (row[ok], c0[ok]), 1)
    np.add.at(diff, (row[ok], c1[ok] + 1), -1)
    occupied |= (np.cumsum(diff[:, :cols], axis=1) > 0).astype(np.uint8)


def map_image(grid: OccupancyGrid) -> np.ndarray:
    """The map as map_server draws it: uint8, occupied 0, free 254, first row the highest y."""
    return np.where(grid.occupied[::-1], OCCUPIED_VALUE, FREE_VALUE).astype(np.uint8)


def map_png(grid: OccupancyGrid) -> bytes:
    """The map image (:func:`map_image`) as PNG bytes, for the API and the dashboard."""
    return cv2.imencode(".png", map_image(grid))[1].tobytes()


def map_yaml(grid: OccupancyGrid, image: str) -> dict:
    """The map_server YAML of ``grid`` whose image file is ``image`` (relative to the YAML's folder)."""
    return {
        "image": image,
        "resolution": grid.resolution_m,
        "origin": [grid.origin_xy[0], grid.origin_xy[1], 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "mode": "trinary",
    }


def write_ros_map(grid: OccupancyGrid, directory: str | Path, name: str) -> tuple[Path, Path]:
    """Write ``name.pgm`` (binary P5) and ``name.yaml`` into ``directory`` as ROS ``map_server`` loads them;
    returns their paths. The YAML's ``origin`` is the lower-left corner of the image in the building frame."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    image = map_image(grid)
    pgm, yml = directory / f"{name}.pgm", directory / f"{name}.yaml"
    header = f"P5\n# insitu occupancy map {name}\n{image.shape[1]} {image.shape[0]}\n255\n".encode()
    pgm.write_bytes(header + image.tobytes())
    yml.write_text(yaml.safe_dump(map_yaml(grid, pgm.name), sort_keys=False))
    return pgm, yml


def read_ros_map(yaml_path: str | Path) -> OccupancyGrid:
    """Any map_server map (YAML + PGM/PNG image) as an :class:`OccupancyGrid`, by map_server's rule:
    p = (255 - v) / 255 (or v / 255 with ``negate``), occupied when p > ``occupied_thresh``. Unknown cells
    (between the thresholds) read as free, as Nav2's planner treats them by default (``allow_unknown``);
    maps insitu writes have none. A rotated origin (yaw != 0) is refused."""
    yaml_path = Path(yaml_path)
    try:
        spec = yaml.safe_load(yaml_path.read_text())
    except yaml.YAMLError as exc:
        raise InputError.at("Invalid map YAML", str(exc), str(yaml_path)) from exc
    if not isinstance(spec, dict):
        raise InputError.at("Invalid map YAML", "expected a mapping", str(yaml_path))
    for key in ("image", "resolution", "origin"):
        if key not in spec:
            raise InputError.at("Invalid map YAML", "missing", key)
    origin = spec["origin"]
    if not (isinstance(origin, list) and len(origin) == 3 and all(isinstance(v, int | float) for v in origin)):
        raise InputError.at("Invalid map YAML", "must be [x, y, yaw]", "origin")
    if origin[2] != 0:
        raise InputError.at("Invalid map YAML", "a rotated map (yaw != 0) is not supported", "origin", 2)
    image_path = yaml_path.parent / str(spec["image"])
    image = cv2.imread(str(image_path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError.at("Invalid map YAML", f"cannot read image {image_path}", "image")
    if image.ndim == 3:  # map_server averages the colour channels (an alpha channel is ignored)
        image = image[:, :, :3].mean(axis=2)
    value = image.astype(float)
    mode = spec.get("mode", "trinary")
    if mode == "raw":  # the image holds the occupancy in percent
        p = value / 100.0
    elif spec.get("negate", 0):
        p = value / 255.0
    else:
        p = (255.0 - value) / 255.0
    occupied = p > float(spec.get("occupied_thresh", 0.65))
    return OccupancyGrid(occupied[::-1].copy(), float(spec["resolution"]), (float(origin[0]), float(origin[1])))
