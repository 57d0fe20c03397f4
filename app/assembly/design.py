"""A designer's wall (the design JSON of ``docs/wall-design.md``), read and checked field by field.

:func:`parse_design` turns the JSON into a :class:`WallDesign` or raises :class:`InputError` listing every
problem with its field path, e.g. ``("surface", "knots_u")`` for a knot vector that does not fit the control
points and degree, or ``("block", "height_m")`` for a non-positive size. The wall is a NURBS ``surface``
or a plan ``guide`` curve (polyline, arc or NURBS) extruded to ``height_m``; both become a
:class:`NurbsSurface`. Geometric checks that need the surface evaluated (the surface must rise along v, be
at least one course high and longer than a block) are made by :func:`app.assembly.layout.lay_out`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.assembly.surface import NurbsSurface, PlanCurve, arc_curve, extrude, polyline_curve
from app.core.problems import InputError, InputProblem

TITLE = "Invalid wall design"
PAPER_BLOCK = {"length_m": 0.17, "depth_m": 0.07, "height_m": 0.02}  # the first paper's MDF block
_FIELDS = {"name", "description", "frame", "block", "gap_m", "surface", "guide", "height_m", "base_z_m", "staging"}
_SURFACE_FIELDS = {"degree_u", "degree_v", "control_points_m", "weights", "knots_u", "knots_v"}
_GUIDE_FIELDS = {
    "polyline": {"kind", "points_m"},
    "arc": {"kind", "center_m", "radius_m", "start_deg", "end_deg"},
    "nurbs": {"kind", "degree", "control_points_m", "weights", "knots"},
}
_STAGED_FIELDS = {"marker_id", "position_m", "yaw_deg"}
FRAME_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-:")


@dataclass(frozen=True)
class BlockSize:
    length_m: float
    depth_m: float
    height_m: float


PAPER_BLOCK_SIZE = BlockSize(**PAPER_BLOCK)


@dataclass(frozen=True)
class StagedBlock:
    """A block waiting in the staging area, known by its marker id; its plan frame is ``block<id>``.
    ``position_m`` / ``yaw_deg``: where it is expected (marker frame on its top face, in the building
    frame), when the designer knows it; the run finds it by its marker anyway."""

    marker_id: int
    position_m: tuple[float, float, float] | None = None
    yaw_deg: float | None = None

    @property
    def frame(self) -> str:
        return f"block{self.marker_id}"


@dataclass(frozen=True)
class WallDesign:
    name: str
    frame: str
    block: BlockSize
    gap_m: float
    surface: NurbsSurface
    staging: tuple[StagedBlock, ...]  # empty: blocks are staged with marker ids 0, 1, 2, ...
    from_guide: bool = False  # the surface was extruded from a guide curve (errors point at "height_m")


# No number of a design (metres, weights, knots) is beyond this: a site is smaller than 1000 km, and lengths
# built from larger coordinates overflow to infinity.
MAX_MAGNITUDE = 1e6


class _Reader:
    """Collects problems while reading typed values out of the JSON."""

    def __init__(self) -> None:
        self.problems: list[InputProblem] = []

    def fail(self, msg: str, *loc: str | int) -> None:
        self.problems.append(InputProblem(msg, tuple(loc)))

    def number(self, value: Any, *loc: str | int, positive: bool = False, minimum: float | None = None) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail("must be a number", *loc)
            return None
        if not math.isfinite(value):
            self.fail("must be a finite number", *loc)
            return None
        if abs(value) > MAX_MAGNITUDE:
            self.fail(f"must be between {-MAX_MAGNITUDE:g} and {MAX_MAGNITUDE:g}", *loc)
            return None
        if positive and value <= 0:
            self.fail("must be greater than 0", *loc)
            return None
        if minimum is not None and value < minimum:
            self.fail(f"must be at least {minimum}", *loc)
            return None
        return float(value)

    def integer(self, value: Any, *loc: str | int, minimum: int = 0) -> int | None:
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            self.fail(f"must be an integer of at least {minimum}", *loc)
            return None
        return value

    def obj(self, value: Any, fields: set[str], *loc: str | int) -> dict[str, Any] | None:
        """An object with no members beyond ``fields`` (a misspelt member is an error, not a default)."""
        if not isinstance(value, dict):
            self.fail("must be an object", *loc)
            return None
        for key in sorted(set(value) - fields, key=str):
            self.fail(f"unknown field (expected one of: {', '.join(sorted(fields))})", *loc, key)
        return value

    def array(self, value: Any, shape_tail: int, *loc: str | int, min_len: int = 1) -> np.ndarray | None:
        """A list of numbers (``shape_tail == 0``) or of ``shape_tail``-vectors, every entry finite."""
        if not isinstance(value, list) or len(value) < min_len:
            self.fail(f"must be a list of at least {min_len} entries", *loc)
            return None
        out, ok = [], True
        for i, item in enumerate(value):
            if shape_tail:
                if not isinstance(item, list) or len(item) != shape_tail:
                    self.fail(f"must be a list of {shape_tail} numbers", *loc, i)
                    ok = False
                    continue
                row = [self.number(x, *loc, i, j) for j, x in enumerate(item)]
                ok = ok and None not in row
                out.append(row)
            else:
                x = self.number(item, *loc, i)
                ok = ok and x is not None
                out.append(x)
        return np.array(out, dtype=float) if ok else None

    def knots(self, value: Any, n_points: int, degree: int, *loc: str | int) -> np.ndarray | None:
        """A clamped, non-decreasing knot vector of ``n_points + degree + 1`` entries."""
        knots = self.array(value, 0, *loc)
        if knots is None:
            return None
        expected = n_points + degree + 1
        if len(knots) != expected:
            self.fail(
                f"needs {expected} knots for {n_points} control points of degree {degree}, got {len(knots)}", *loc
            )
            return None
        if np.any(np.diff(knots) < 0):
            self.fail("must not decrease", *loc)
            return None
        if (
            np.any(knots[: degree + 1] != knots[0])
            or np.any(knots[-degree - 1 :] != knots[-1])
            or knots[0] == knots[-1]
        ):
            self.fail(f"must be clamped: the first and last {degree + 1} knots equal, the two ends different", *loc)
            return None
        inner = knots[degree + 1 : -degree - 1]
        _, counts = np.unique(inner, return_counts=True)
        if np.any(counts > degree) or np.any(np.isin(inner, [knots[0], knots[-1]])):
            self.fail(f"an inner knot may repeat at most {degree} times and lie strictly inside", *loc)
            return None
        return knots


def _surface(r: _Reader, raw: dict[str, Any]) -> NurbsSurface | None:
    loc = ("surface",)
    degree_u = r.integer(raw.get("degree_u"), *loc, "degree_u", minimum=1)
    degree_v = r.integer(raw.get("degree_v"), *loc, "degree_v", minimum=1)
    grid = raw.get("control_points_m")
    if not isinstance(grid, list) or not grid or not all(isinstance(row, list) for row in grid):
        r.fail("must be a grid: a list (along u) of lists (along v) of [x, y, z]", *loc, "control_points_m")
        return None
    rows = [r.array(row, 3, *loc, "control_points_m", i, min_len=2) for i, row in enumerate(grid)]
    if any(row is None for row in rows):
        return None
    if len({len(row) for row in rows}) != 1:
        r.fail("every row along u needs the same number of points along v", *loc, "control_points_m")
        return None
    points = np.stack(rows)
    n_u, n_v = points.shape[:2]
    weights = np.ones((n_u, n_v))
    if raw.get("weights") is not None:
        w_raw = raw["weights"]
        if not isinstance(w_raw, list) or len(w_raw) != n_u:
            r.fail(f"must have the control points' shape without the last axis ({n_u} x {n_v})", *loc, "weights")
            return None
        w_rows = [r.array(row, 0, *loc, "weights", i) for i, row in enumerate(w_raw)]
        if any(row is None for row in w_rows):
            return None
        if any(len(row) != n_v for row in w_rows):
            r.fail(f"must have the control points' shape without the last axis ({n_u} x {n_v})", *loc, "weights")
            return None
        weights = np.stack(w_rows)
        if np.any(weights <= 0):
            r.fail("every weight must be greater than 0", *loc, "weights")
            return None
    if degree_u is None or degree_v is None:
        return None
    for n, degree, name in ((n_u, degree_u, "degree_u"), (n_v, degree_v, "degree_v")):
        if n < degree + 1:
            r.fail(f"degree {degree} needs at least {degree + 1} control points, there are {n}", *loc, name)
            return None
    knots_u = r.knots(raw.get("knots_u"), n_u, degree_u, *loc, "knots_u")
    knots_v = r.knots(raw.get("knots_v"), n_v, degree_v, *loc, "knots_v")
    if knots_u is None or knots_v is None:
        return None
    return NurbsSurface(degree_u, degree_v, points, weights, knots_u, knots_v)


def _polyline(r: _Reader, raw: dict[str, Any], loc: tuple[str, ...]) -> PlanCurve | None:
    points = r.array(raw.get("points_m"), 2, *loc, "points_m", min_len=2)
    if points is None:
        return None
    if np.any(np.linalg.norm(np.diff(points, axis=0), axis=1) == 0):
        r.fail("consecutive points must differ", *loc, "points_m")
        return None
    return polyline_curve(points)


def _arc(r: _Reader, raw: dict[str, Any], loc: tuple[str, ...]) -> PlanCurve | None:
    center = r.array(raw.get("center_m"), 0, *loc, "center_m", min_len=2)
    radius = r.number(raw.get("radius_m"), *loc, "radius_m", positive=True)
    start = r.number(raw.get("start_deg"), *loc, "start_deg")
    end = r.number(raw.get("end_deg"), *loc, "end_deg")
    if center is not None and len(center) != 2:
        r.fail("must be [x, y]", *loc, "center_m")
        return None
    if center is None or radius is None or start is None or end is None:
        return None
    if start == end or abs(end - start) > 360:
        r.fail("the arc must sweep more than 0 and at most 360 degrees", *loc, "end_deg")
        return None
    return arc_curve((center[0], center[1]), radius, start, end)


def _nurbs_curve(r: _Reader, raw: dict[str, Any], loc: tuple[str, ...]) -> PlanCurve | None:
    degree = r.integer(raw.get("degree"), *loc, "degree", minimum=1)
    points = r.array(raw.get("control_points_m"), 2, *loc, "control_points_m", min_len=2)
    if degree is None or points is None:
        return None
    weights = np.ones(len(points))
    if raw.get("weights") is not None:
        weights = r.array(raw["weights"], 0, *loc, "weights")
        if weights is not None and (len(weights) != len(points) or np.any(weights <= 0)):
            r.fail("needs one weight greater than 0 per control point", *loc, "weights")
            weights = None
    if len(points) < degree + 1:
        r.fail(f"degree {degree} needs at least {degree + 1} control points", *loc, "degree")
        return None
    knots = r.knots(raw.get("knots"), len(points), degree, *loc, "knots")
    return None if knots is None or weights is None else (points, weights, knots)


_GUIDE_READERS = {"polyline": _polyline, "arc": _arc, "nurbs": _nurbs_curve}


def _guide(r: _Reader, raw: dict[str, Any], height: Any, base_z: Any) -> NurbsSurface | None:
    """The vertical wall swept by a plan curve from ``base_z_m`` up by ``height_m``."""
    height_m = r.number(height, "height_m", positive=True)
    base_z_m = r.number(0.0 if base_z is None else base_z, "base_z_m")
    kind = raw.get("kind")
    read = _GUIDE_READERS.get(kind) if isinstance(kind, str) else None
    if read is None:
        r.fail('must be "polyline", "arc" or "nurbs"', "guide", "kind")
        return None
    curve = read(r, raw, ("guide",))
    if curve is None or height_m is None or base_z_m is None:
        return None
    points, weights, knots = curve
    return extrude(points, weights, knots, degree=len(knots) - len(points) - 1, base_z_m=base_z_m, height_m=height_m)


def _staging(r: _Reader, raw: Any) -> tuple[StagedBlock, ...]:
    if raw is None:
        return ()
    staging = r.obj(raw, {"blocks"}, "staging")
    if staging is None:
        return ()
    blocks = staging.get("blocks")
    if not isinstance(blocks, list):
        r.fail("must be a list of {marker_id, position_m?, yaw_deg?}", "staging", "blocks")
        return ()
    out, seen = [], set()
    for i, entry in enumerate(blocks):
        item = r.obj(entry, _STAGED_FIELDS, "staging", "blocks", i)
        if item is None:
            continue
        marker_id = r.integer(item.get("marker_id"), "staging", "blocks", i, "marker_id")
        if marker_id in seen:
            r.fail("marker id used twice", "staging", "blocks", i, "marker_id")
        seen.add(marker_id)
        position = None
        if item.get("position_m") is not None:
            p = r.array(item["position_m"], 0, "staging", "blocks", i, "position_m", min_len=3)
            position = None if p is None or len(p) != 3 else (float(p[0]), float(p[1]), float(p[2]))
            if p is not None and len(p) != 3:
                r.fail("must be [x, y, z]", "staging", "blocks", i, "position_m")
        yaw = None if item.get("yaw_deg") is None else r.number(item["yaw_deg"], "staging", "blocks", i, "yaw_deg")
        if marker_id is not None:
            out.append(StagedBlock(marker_id, position, yaw))
    return tuple(out)


def parse_staging(raw: Any) -> tuple[StagedBlock, ...]:
    """Read a staging area on its own (``{"blocks": [{"marker_id", "position_m"?, "yaw_deg"?}]}``)."""
    r = _Reader()
    staging = _staging(r, raw)
    if r.problems:
        raise InputError("Invalid staging area", r.problems)
    return staging


def parse_design(raw: Any) -> WallDesign:
    """Read and check a design JSON object; every problem found is in the one :class:`InputError`."""
    r = _Reader()
    if not isinstance(raw, dict):
        raise InputError.at(TITLE, "a design must be a JSON object")
    r.obj(raw, _FIELDS)
    name = raw.get("name")
    if not isinstance(name, str) or not name.strip() or len(name) > 200:
        r.fail("must be a non-empty name of at most 200 characters", "name")
    frame = raw.get("frame", "building")
    if not isinstance(frame, str) or not frame or not set(frame) <= FRAME_NAME_CHARS:
        r.fail("must be a frame name of letters, digits, '_', '-' or ':'", "frame")
    block_raw = r.obj(raw.get("block", PAPER_BLOCK), set(PAPER_BLOCK), "block") or {}
    sizes = {key: r.number(block_raw.get(key, PAPER_BLOCK[key]), "block", key, positive=True) for key in PAPER_BLOCK}
    gap = r.number(raw.get("gap_m", 0.0), "gap_m", minimum=0.0)
    has_surface, has_guide = raw.get("surface") is not None, raw.get("guide") is not None
    surface = None
    if has_surface == has_guide:
        r.fail('give exactly one of "surface" (NURBS) or "guide" (a curve extruded to height_m)', "surface")
    elif has_surface:
        surface_raw = r.obj(raw["surface"], _SURFACE_FIELDS, "surface")
        surface = _surface(r, surface_raw) if surface_raw is not None else None
    else:
        guide_raw = raw["guide"]
        kind = guide_raw.get("kind") if isinstance(guide_raw, dict) else None
        kind_fields = _GUIDE_FIELDS.get(kind, {"kind"}) if isinstance(kind, str) else {"kind"}
        guide_raw = r.obj(guide_raw, kind_fields, "guide")
        surface = _guide(r, guide_raw, raw.get("height_m"), raw.get("base_z_m")) if guide_raw is not None else None
    staging = _staging(r, raw.get("staging"))
    if r.problems or surface is None:
        raise InputError(TITLE, r.problems or [InputProblem("no usable wall surface", ("surface",))])
    return WallDesign(
        name=name.strip(),
        frame=frame,
        block=BlockSize(**sizes),
        gap_m=gap,
        surface=surface,
        staging=staging,
        from_guide=has_guide,
    )
