"""The wall's NURBS surface: evaluation and its latitudinal section curves (one per course height).

A NURBS surface is a rational tensor-product B-spline: ``S(u, v) = sum N_i(u) M_j(v) w_ij P_ij / sum N_i(u)
M_j(v) w_ij``. SciPy's B-spline basis (``BSpline.design_matrix``, exactly ``degree + 1`` non-zero basis
values per parameter) does the basis; the rational sum is done here in homogeneous coordinates, vectorised
over every sample at once. ``u`` runs along the wall and ``v`` up it (knot vectors clamped).

Guide curves extruded to a height (polyline, circular arc, NURBS curve) become the same kind of surface,
degree 1 in ``v``, so the layout has one path for both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline

# Parameter samples per block length along each section; enough that chord length equals arc length to
# well under a micrometre per block on the curvatures a block wall can have.
SAMPLES_PER_BLOCK = 16
_V_GRID = 33  # v samples per u used to bracket a course height before refining
_REFINE_ITERATIONS = 30


def basis_rows(x: np.ndarray, knots: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """For each parameter in ``x``: the indices (N, degree + 1) of its non-zero basis functions and their
    values (N, degree + 1)."""
    lo, hi = knots[degree], knots[-degree - 1]
    m = BSpline.design_matrix(np.clip(np.asarray(x, dtype=float), lo, hi), knots, degree)
    return m.indices.reshape(-1, degree + 1), m.data.reshape(-1, degree + 1)


@dataclass(frozen=True)
class NurbsSurface:
    """A clamped NURBS surface: control points (n_u, n_v, 3) in metres, weights (n_u, n_v), knots."""

    degree_u: int
    degree_v: int
    control_points_m: np.ndarray
    weights: np.ndarray
    knots_u: np.ndarray
    knots_v: np.ndarray

    @property
    def u_range(self) -> tuple[float, float]:
        return float(self.knots_u[self.degree_u]), float(self.knots_u[-self.degree_u - 1])

    @property
    def v_range(self) -> tuple[float, float]:
        return float(self.knots_v[self.degree_v]), float(self.knots_v[-self.degree_v - 1])

    def _homogeneous(self) -> np.ndarray:
        """(n_u, n_v, 4): w P and w."""
        w = self.weights[:, :, None]
        return np.concatenate([self.control_points_m * w, w], axis=2)

    def columns(self, u: np.ndarray) -> np.ndarray:
        """(N, n_v, 4): the homogeneous v-curve coefficients at each ``u``, so that the surface along
        ``u[k]`` is the rational curve ``sum_j M_j(v) C[k, j]``."""
        index, value = basis_rows(u, self.knots_u, self.degree_u)
        return np.einsum("nm,nmjc->njc", value, self._homogeneous()[index])

    def evaluate_columns(self, columns: np.ndarray, which: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Points (N, 3) at ``v[k]`` on column ``which[k]`` of :meth:`columns`."""
        index, value = basis_rows(v, self.knots_v, self.degree_v)
        h = np.einsum("nm,nmc->nc", value, columns[np.asarray(which)[:, None], index])
        return h[:, :3] / h[:, 3:4]

    def evaluate(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Points (N, 3) at the parameter pairs ``(u[k], v[k])``."""
        u = np.atleast_1d(np.asarray(u, dtype=float))
        return self.evaluate_columns(self.columns(u), np.arange(len(u)), np.atleast_1d(v))

    def control_polygon_length_m(self) -> float:
        """Length of the longest row of control points along u: a bound on the wall's length."""
        steps = np.diff(self.control_points_m, axis=0)
        return float(np.linalg.norm(steps, axis=2).sum(axis=0).max())


@dataclass(frozen=True)
class Sections:
    """Section curves at K heights, sampled at the same N u values: points (K, N, 3), arc length (K, N)
    and the v parameter of each point (K, N)."""

    heights_m: np.ndarray
    u: np.ndarray
    points_m: np.ndarray
    arc_length_m: np.ndarray
    v: np.ndarray


def points_near(surface: NurbsSurface, u: np.ndarray, z_m: np.ndarray, v_guess: np.ndarray) -> np.ndarray:
    """Surface points (N, 3) at parameter ``u[k]`` and height ``z_m[k]``, found by the secant method from a
    close guess of their v (interpolated from a section's samples)."""
    columns = surface.columns(u)
    which = np.arange(len(u))
    lo, hi = surface.v_range

    def height_error(v: np.ndarray) -> np.ndarray:
        return surface.evaluate_columns(columns, which, v)[:, 2] - z_m

    v0 = np.clip(v_guess, lo, hi)
    v1 = np.clip(v0 + 1e-6 * (hi - lo), lo, hi)
    v1 = np.where(v1 == v0, v0 - 1e-6 * (hi - lo), v1)
    f0, f1 = height_error(v0), height_error(v1)
    for _ in range(_REFINE_ITERATIONS):
        if np.max(np.abs(f1)) < 1e-12:
            break
        slope = np.where(f1 != f0, (f1 - f0) / np.where(v1 != v0, v1 - v0, 1), 1.0)
        v_next = np.where(f1 != f0, v1 - f1 / np.where(slope != 0, slope, 1), v1)
        v0, f0 = v1, f1
        v1 = np.clip(v_next, lo, hi)
        f1 = height_error(v1)
    return surface.evaluate_columns(columns, which, v1)


class SectionSolver:
    """Finds, for many ``(u, height)`` pairs, the point of the surface at parameter ``u`` and height ``z``.

    ``z(u, v)`` must rise with ``v`` (the design check makes sure); the root is bracketed on a v grid,
    then refined by the Illinois variant of regula falsi, all pairs at once.
    """

    def __init__(self, surface: NurbsSurface, u: np.ndarray) -> None:
        self.surface = surface
        self.u = np.asarray(u, dtype=float)
        self._columns = surface.columns(self.u)
        self.v_grid = np.linspace(*surface.v_range, _V_GRID)
        index, value = basis_rows(self.v_grid, surface.knots_v, surface.degree_v)
        basis = np.zeros((_V_GRID, self._columns.shape[1]))
        np.put_along_axis(basis, index, value, axis=1)
        h = np.einsum("njc,gj->ngc", self._columns, basis)
        self.z_grid = h[:, :, 2] / h[:, :, 3]

    def rises_with_v(self) -> bool:
        """Does the surface climb along v on every sampled column (v runs up the wall)?"""
        return bool(np.all(np.diff(self.z_grid, axis=1) > 0.0))

    def bottom_top_m(self) -> tuple[float, float]:
        """The highest point of the bottom edge and the lowest point of the top edge: the wall's courses
        lie between them along its whole length."""
        return float(self.z_grid[:, 0].max()), float(self.z_grid[:, -1].min())

    def points_at(self, which: np.ndarray, z_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Surface points (N, 3) on u-sample ``which[k]`` at height ``z_m[k]``, and their v (N,)."""
        which = np.asarray(which)
        z_m = np.asarray(z_m, dtype=float)
        zg = self.z_grid[which]
        k = np.clip((zg < z_m[:, None]).sum(axis=1) - 1, 0, _V_GRID - 2)
        rows = np.arange(len(which))
        v_lo, v_hi = self.v_grid[k], self.v_grid[k + 1]
        f_lo, f_hi = zg[rows, k] - z_m, zg[rows, k + 1] - z_m
        for _ in range(_REFINE_ITERATIONS):
            v = np.where(f_hi != f_lo, v_lo - f_lo * (v_hi - v_lo) / np.where(f_hi != f_lo, f_hi - f_lo, 1), v_lo)
            f = self.surface.evaluate_columns(self._columns, which, v)[:, 2] - z_m
            same_as_lo = np.sign(f) == np.sign(f_lo)
            # Illinois: halve the stale end's value so the bracket shrinks from both sides.
            f_hi = np.where(same_as_lo, f_hi * 0.5, f)
            v_hi = np.where(same_as_lo, v_hi, v)
            f_lo = np.where(same_as_lo, f, f_lo * 0.5)
            v_lo = np.where(same_as_lo, v, v_lo)
            if np.max(np.abs(f)) < 1e-12:
                break
        return self.surface.evaluate_columns(self._columns, which, v), v

    def sections(self, heights_m: np.ndarray) -> Sections:
        """The section curves at every height, sampled on this solver's u values."""
        heights_m = np.asarray(heights_m, dtype=float)
        n = len(self.u)
        which = np.tile(np.arange(n), len(heights_m))
        points, v = self.points_at(which, np.repeat(heights_m, n))
        points = points.reshape(len(heights_m), n, 3)
        steps = np.linalg.norm(np.diff(points, axis=1), axis=2)
        arc = np.concatenate([np.zeros((len(heights_m), 1)), np.cumsum(steps, axis=1)], axis=1)
        return Sections(heights_m, self.u, points, arc, v.reshape(len(heights_m), n))


def sample_count(surface: NurbsSurface, block_length_m: float) -> int:
    """How many u samples a section needs for arc lengths good to the micrometre."""
    spans = len(np.unique(surface.knots_u)) - 1
    by_length = math.ceil(SAMPLES_PER_BLOCK * surface.control_polygon_length_m() / block_length_m)
    return int(min(max(by_length, 32 * spans, 64), 200_000))


def clamped_knots(n_points: int, degree: int, inner: list[float] | None = None) -> np.ndarray:
    """A clamped knot vector on [0, 1]: uniform inner knots unless ``inner`` is given."""
    if inner is None:
        inner = list(np.linspace(0.0, 1.0, n_points - degree + 1)[1:-1])
    return np.array([0.0] * (degree + 1) + list(inner) + [1.0] * (degree + 1))


def extrude(
    curve_xy_m: np.ndarray, weights: np.ndarray, knots: np.ndarray, degree: int, base_z_m: float, height_m: float
):
    """A vertical wall: the plan curve (control points (n, 2), weights, knots) swept from ``base_z_m`` up
    by ``height_m``; degree 1 in v."""
    n = len(curve_xy_m)
    points = np.zeros((n, 2, 3))
    points[:, :, :2] = np.asarray(curve_xy_m, dtype=float)[:, None, :]
    points[:, 0, 2] = base_z_m
    points[:, 1, 2] = base_z_m + height_m
    return NurbsSurface(
        degree_u=degree,
        degree_v=1,
        control_points_m=points,
        weights=np.repeat(np.asarray(weights, dtype=float)[:, None], 2, axis=1),
        knots_u=np.asarray(knots, dtype=float),
        knots_v=np.array([0.0, 0.0, 1.0, 1.0]),
    )


PlanCurve = tuple[np.ndarray, np.ndarray, np.ndarray]  # control points (n, 2), weights (n,), knots


def arc_curve(center_m: tuple[float, float], radius_m: float, start_deg: float, end_deg: float) -> PlanCurve:
    """A circular arc as an exact rational quadratic curve: (control points (n, 2), weights, knots).

    Counter-clockwise from ``start_deg`` to ``end_deg`` (clockwise if end < start), in pieces of at most
    90 degrees; each piece's middle control point sits where the end tangents meet, weight cos(half)."""
    sweep = math.radians(end_deg - start_deg)
    pieces = max(1, math.ceil(abs(sweep) / (math.pi / 2) - 1e-9))
    half = sweep / pieces / 2
    cx, cy = center_m
    points, weights = [], []
    for i in range(pieces):
        a0 = math.radians(start_deg) + i * 2 * half
        if i == 0:
            points.append((cx + radius_m * math.cos(a0), cy + radius_m * math.sin(a0)))
            weights.append(1.0)
        mid, a1 = a0 + half, a0 + 2 * half
        r_mid = radius_m / math.cos(half)
        points += [
            (cx + r_mid * math.cos(mid), cy + r_mid * math.sin(mid)),
            (cx + radius_m * math.cos(a1), cy + radius_m * math.sin(a1)),
        ]
        weights += [math.cos(half), 1.0]
    inner = [k / pieces for k in range(1, pieces) for _ in range(2)]
    return np.array(points), np.array(weights), clamped_knots(len(points), 2, inner)


def polyline_curve(points_xy_m: np.ndarray) -> PlanCurve:
    """A polyline as a degree-1 curve with chord-length knots: (control points, weights, knots)."""
    points = np.asarray(points_xy_m, dtype=float)
    chords = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(chords)]) / chords.sum()
    return points, np.ones(len(points)), clamped_knots(len(points), 1, list(cumulative[1:-1]))
