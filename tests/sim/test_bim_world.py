"""The simulated inspection site from a BIM: the truth it follows, what the camera sees, where components project."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from app.bim.building import Building, Component, Element
from app.bim.maps import occupancy_grid
from app.geometry.transforms import make_T
from app.vision.camera import Camera
from sim.bim_world import (
    CRACK_WIDTH_M,
    SiteTruth,
    bim_world,
    obstacles_grid,
    project_components,
    render_view,
    site_truth,
)
from sim.render import Imaging
from tests.bim.synthetic import box, wall_with_door

CAMERA = Camera.from_intrinsics(500.0, 500.0, 639.5, 479.5, 1280, 960)
EYE = np.array([2.7, 0.5, 1.0])
# Optical frame looking along +y at the wall: camera x is building +x, camera y is building -z.
T_BUILDING_CAMERA = make_T(np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]), EYE)
NO_NOISE = Imaging()


def pinhole(point: np.ndarray) -> np.ndarray:
    """The pixel of a building point for CAMERA at T_BUILDING_CAMERA, by hand: depth along +y."""
    x, y, z = point - EYE
    return np.array([639.5 + 500.0 * x / y, 479.5 + 500.0 * -z / y])


def world(door: bool = True, switch: bool = True, building: Building | None = None):
    return bim_world(building or wall_with_door(), "Ground", SiteTruth({"door": door, "switch": switch}))


def test_the_door_projects_where_a_pinhole_puts_it() -> None:
    views = {v.guid: v for v in project_components(world(), CAMERA, T_BUILDING_CAMERA)}
    # The door's leaf is midway through the 0.2 m wall (y = 3.1), x 2.0 to 2.9, 0 to 2.1 m high.
    top_left, bottom_right = pinhole(np.array([2.0, 3.1, 2.1])), pinhole(np.array([2.9, 3.1, 0.0]))
    assert np.allclose(views["door"].box_px, [*top_left, *bottom_right], atol=1.0)
    assert views["door"].visible_share == 1.0 and views["door"].installed and views["door"].in_bim
    # The switch's plate: 8 cm square on the wall's face (y = 3.0), its front 2 cm (+2 mm) before it.
    switch_tl = pinhole(np.array([3.2, 2.978, 1.13]))
    assert np.allclose(views["switch"].box_px[:2], switch_tl, atol=1.0)


def test_the_image_shows_the_door_where_it_projects() -> None:
    empty = render_view(world(door=False), CAMERA, T_BUILDING_CAMERA, imaging=NO_NOISE).astype(float)
    grey = empty.mean(axis=2)
    (u0, v0), (u1, v1) = pinhole(np.array([2.0, 3.1, 2.1])), pinhole(np.array([2.9, 3.1, 0.0]))
    # An empty opening is dark, the wall beside it is not: the edges are where the pinhole says (1.5 px).
    row = grey[470, 400:800]
    dark = np.flatnonzero(row < 0.5 * (row.max() + row.min())) + 400
    assert dark.min() == pytest.approx(u0, abs=1.5) and dark.max() == pytest.approx(u1, abs=1.5)
    column = grey[150:700, 590]
    dark = np.flatnonzero(column < 0.5 * (column.max() + column.min())) + 150
    assert dark.min() == pytest.approx(v0, abs=1.5)
    inside = grey[int(v0) + 5 : int(v1) - 5, int(u0) + 5 : int(u1) - 5]
    wall = grey[int(v0) + 5 : int(v1) - 5, int(u0) - 60 : int(u0) - 10]
    assert inside.mean() < 40 and wall.mean() > 120
    # Installed, the leaf is wood: red over blue (BGR), and bright; outside the door and switch nothing changes.
    fitted = render_view(world(door=True), CAMERA, T_BUILDING_CAMERA, imaging=NO_NOISE).astype(float)
    leaf = fitted[int(v0) + 10 : int(v1) - 10, int(u0) + 10 : int(u1) - 10]
    assert leaf[:, :, 2].mean() > leaf[:, :, 0].mean() + 40 and leaf.mean() > 80
    changed = np.abs(fitted - empty).max(axis=2) > 0
    ys, xs = np.nonzero(changed)
    assert xs.min() >= u0 - 2 and xs.max() <= u1 + 2 and ys.min() >= v0 - 2 and ys.max() <= v1 + 2


def test_a_missing_switch_is_a_bare_box_and_differs_from_the_plate() -> None:
    fitted, bare = world(switch=True), world(switch=False)
    box_px = {v.guid: v for v in project_components(fitted, CAMERA, T_BUILDING_CAMERA)}["switch"].box_px
    u0, v0, u1, v1 = (round(c) for c in box_px)
    a = render_view(fitted, CAMERA, T_BUILDING_CAMERA, imaging=NO_NOISE)[v0 : v1 + 1, u0 : u1 + 1].astype(float)
    b = render_view(bare, CAMERA, T_BUILDING_CAMERA, imaging=NO_NOISE)[v0 : v1 + 1, u0 : u1 + 1].astype(float)
    assert a.mean() > 200 and b.mean() < a.mean() - 40  # a white plate; a darker, smaller back box
    bare_view = {v.guid: v for v in project_components(bare, CAMERA, T_BUILDING_CAMERA)}["switch"]
    assert not bare_view.installed and bare_view.box_px[2] - bare_view.box_px[0] < u1 - u0


def test_views_are_deterministic_per_seed() -> None:
    site = world()
    imaging = Imaging(exposure=0.9, vignetting=0.2, defocus_sigma_px=0.8, noise_sigma=3.0)
    a = render_view(site, CAMERA, T_BUILDING_CAMERA, imaging=imaging, seed=4)
    b = render_view(world(), CAMERA, T_BUILDING_CAMERA, imaging=imaging, seed=4)
    c = render_view(site, CAMERA, T_BUILDING_CAMERA, imaging=imaging, seed=5)
    assert a.shape == (960, 1280, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_only_what_the_camera_sees_is_projected() -> None:
    site = world()
    # From behind the wall (y = 5, looking along -y): the door is seen (its leaf shows both ways), the
    # switch on the far face is not.
    behind = make_T(np.column_stack([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]), [2.7, 5.5, 1.0])
    assert {v.guid for v in project_components(site, CAMERA, behind)} == {"door"}
    # Turned away: nothing.
    away = make_T(np.column_stack([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]), EYE)
    assert project_components(site, CAMERA, away) == []
    # A column between the camera and the door hides part of it.
    building = wall_with_door()
    building.elements.append(box("column", (2.3, 1.5, 0.0), (2.5, 1.7, 2.7), "IfcColumn"))
    door = {v.guid: v for v in project_components(world(building=building), CAMERA, T_BUILDING_CAMERA)}["door"]
    assert 0.5 < door.visible_share < 0.95


def test_a_storey_draws_the_walls_of_the_storey_below_that_rise_into_it() -> None:
    """An IFC holds a wall in the storey it starts on (duplex's Level 1 holds two walls up to the roof, one the
    host of a Level 2 door): the upper storey's site draws it as the BIM's visibility sees it, and not the
    storey below's walls that end under its floor."""
    building = wall_with_door()  # Ground at 0 m (its walls 2.7 m high), Upper at 3 m
    building.elements.append(box("upper-wall", (0.0, 3.0, 3.0), (6.0, 3.2, 5.7), storey="Upper"))
    building.components.append(
        Component("upper-switch", "IfcSwitchingDevice", "upper-switch", "Upper", np.array([2.7, 2.99, 4.05]), 0.08,
                  0.08, 0.02, np.array([0.0, -1.0, 0.0]), "upper-wall")
    )  # fmt: skip
    above = T_BUILDING_CAMERA.copy()
    above[2, 3] += 3.0  # the camera 1 m over the Upper floor, looking at the switch
    assert [v.guid for v in project_components(bim_world(building, "Upper"), CAMERA, above)] == ["upper-switch"]
    building.elements.append(box("rising", (2.0, 1.5, 0.0), (3.5, 1.7, 6.0), storey="Ground"))
    site = bim_world(building, "Upper")
    drawn = {q.name for q in site.scene.quads}
    assert "rising" in drawn and not drawn & {"wall-left", "wall-right", "wall-head"}
    assert project_components(site, CAMERA, above) == []  # the Ground wall before it hides the switch


def test_the_site_truth_is_seeded_and_its_obstacles_reach_the_lidar_map() -> None:
    building = wall_with_door()
    truth = site_truth(building, "Ground", missing_share=0.5, distractors=2, obstacles=1, seed=7)
    again = site_truth(building, "Ground", missing_share=0.5, distractors=2, obstacles=1, seed=7)
    assert again.installed == truth.installed
    assert all(
        np.array_equal(a.position, b.position) for a, b in zip(again.distractors, truth.distractors, strict=True)
    )
    assert np.array_equal(again.obstacles[0].footprint_xy, truth.obstacles[0].footprint_xy)
    assert len(truth.missing) == 1 and set(truth.installed) == {"door", "switch"}
    assert len(truth.distractors) == 2
    for item in truth.distractors:
        # On one of the wall's faces (y = 3.0 facing -y, or y = 3.2 facing +y), away from the components.
        face_y = item.position[1] - item.normal[1] * item.depth_m / 2
        assert face_y == pytest.approx(3.0 if item.normal[1] < 0 else 3.2)
        assert min(np.linalg.norm(item.position[:2] - c.position[:2]) for c in building.components) > 0.5
    site = bim_world(building, "Ground", truth)
    views = project_components(site, CAMERA, T_BUILDING_CAMERA)
    assert all(v.in_bim == (v.guid in truth.installed) for v in views)
    grid = occupancy_grid(building, "Ground")
    lidar = obstacles_grid(site, grid)
    (pallet,) = truth.obstacles
    centre = grid.cell_of(pallet.footprint_xy.mean(axis=0))
    assert not grid.occupied[tuple(centre)] and lidar.occupied[tuple(centre)]
    added = lidar.occupied & ~grid.occupied
    assert added.sum() * grid.resolution_m**2 == pytest.approx(1.2 * 0.8, rel=0.35)
    assert not (grid.occupied & ~lidar.occupied).any()


def test_the_sample_flat_renders_each_component_seen_from_its_front() -> None:
    from app.bim.ifc import read_ifc

    building = read_ifc(Path(__file__).resolve().parents[2] / "examples" / "sample-flat.ifc")
    storey = building.storeys[0].name
    truth = site_truth(building, storey, seed=1)
    site = bim_world(building, storey, truth)
    # The flat's outer walls' inner faces bound x 0.15..9.85 and y 0.15..7.85: distractor and pallet are inside.
    (thermostat,), (pallet,) = truth.distractors, truth.obstacles
    for x, y in (thermostat.position[:2], *pallet.footprint_xy):
        assert 0.15 <= x <= 9.85 and 0.15 <= y <= 7.85
    targets = [(c.guid, c.position, c.normal, c.height_m) for c in building.components]
    targets.append((thermostat.name, thermostat.position, thermostat.normal, thermostat.height_m))
    for guid, position, normal, height_m in targets:
        # 1.5 m in front of the item's centre, at its centre's height, looking at it.
        target = position + np.array([0.0, 0.0, height_m / 2])
        eye = target + normal * 1.5
        forward = -normal
        right = np.cross(forward, [0.0, 0.0, 1.0])
        T = make_T(np.column_stack([right, np.cross(forward, right), forward]), eye)
        view = {v.guid: v for v in project_components(site, CAMERA, T)}.get(guid)
        assert view is not None and view.visible_share > 0.9, guid
        u0, v0, u1, v1 = view.box_px
        assert u0 < 639.5 < u1 and v0 < 479.5 < v1  # the box holds the image centre: the item's centre
    image = render_view(site, CAMERA, T)
    assert image.std() > 5  # something drawn, not a uniform background


def test_walls_are_drawn_exactly_over_their_faces_gables_and_openings_included() -> None:
    # A gable wall (a pentagon 4 m wide, 2.5 m to the eaves, 3.5 m at the ridge) 0.2 m thick, extruded
    # along y, fan-triangulated; and the door wall of the synthetic storey (three boxes around an opening).
    profile = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.5], [2.0, 3.5], [0.0, 2.5]])  # (x, z)
    vertices = np.r_[
        np.c_[profile[:, 0], np.zeros(5), profile[:, 1]], np.c_[profile[:, 0], np.full(5, 0.2), profile[:, 1]]
    ]
    k = np.arange(5)
    sides = np.r_[np.c_[k, (k + 1) % 5, 5 + (k + 1) % 5], np.c_[k, 5 + (k + 1) % 5, 5 + k]]
    caps = np.r_[np.c_[np.zeros(3), k[2:], k[1:-1]], np.c_[np.full(3, 5), 5 + k[1:-1], 5 + k[2:]]]
    gable = Element("gable", "IfcWall", "gable", None, "Ground", vertices, np.r_[sides, caps].astype(np.int32))
    building = wall_with_door()
    building.elements.append(gable)
    site = world(building=building)

    def drawn_area(guids: set[str]) -> float:
        quads = [q.corners_world for q in site.scene.quads if q.name in guids]
        return sum(0.5 * np.linalg.norm(np.cross(q[2] - q[0], q[3] - q[1])) for q in quads)

    mesh = trimesh.Trimesh(vertices, gable.faces)
    # Each gable face's apex strip (1 m high) is widened to 2 mm at its top: 1e-3 m2 more per face.
    assert drawn_area({"gable"}) == pytest.approx(mesh.area + 2e-3, abs=1e-4)  # heights kept to 0.1 mm
    door_wall = {"wall-left", "wall-right", "wall-head"}
    boxes = sum(trimesh.Trimesh(e.vertices, e.faces).area for e in building.elements if e.guid in door_wall)
    assert drawn_area(door_wall) == pytest.approx(boxes, abs=1e-6)


def test_cracks_are_seeded_drawn_last_and_lie_in_a_wall_face_beside_a_component_clear_of_it() -> None:
    building = wall_with_door()
    plain = site_truth(building, "Ground", missing_share=0.5, distractors=1, obstacles=0, seed=3)
    truth = site_truth(building, "Ground", missing_share=0.5, distractors=1, obstacles=0, cracks=3, seed=3)
    again = site_truth(building, "Ground", missing_share=0.5, distractors=1, obstacles=0, cracks=3, seed=3)
    assert plain.cracks == [] and truth.installed == plain.installed
    assert np.array_equal(truth.distractors[0].position, plain.distractors[0].position)  # drawn before the cracks
    assert len(truth.cracks) == 3
    for crack, same in zip(truth.cracks, again.cracks, strict=True):
        assert np.array_equal(crack.face, same.face) and crack.darkness == same.darkness
        # 1 mm before the wall's -y face (y = 3.0) or +y face (y = 3.2), upright, above the floor.
        face_y = crack.face[:, 1].mean() - crack.normal[1] * 0.001
        assert face_y == pytest.approx(3.0 if crack.normal[1] < 0 else 3.2, abs=1e-9)
        assert crack.face[:, 2].min() > 0.05 and crack.face[:, 2].max() <= 2.7
        x0, x1 = crack.face[:, 0].min(), crack.face[:, 0].max()
        z0, z1 = crack.face[:, 2].min(), crack.face[:, 2].max()
        # Clear of the door (x 2.0-2.9, up to 2.1 m) and of the switch (x 3.2-3.28, z 1.05-1.13) by 3 cm.
        for (a0, a1), (b0, b1) in (((2.0, 2.9), (0.0, 2.1)), ((3.2, 3.28), (1.05, 1.13))):
            assert x1 + 0.03 <= a0 or x0 - 0.03 >= a1 or z1 + 0.03 <= b0 or z0 - 0.03 >= b1
        # Its strokes lie in its rectangle, none wider than the widest crack, the thinnest a branch's tip.
        points = np.vstack([p for p, _ in crack.strokes])
        assert points.min() >= 0.0 and (points.max(axis=0) <= np.array(crack.size_m) + 1e-9).all()
        assert all(0.00015 <= w <= CRACK_WIDTH_M[1] for _, w in crack.strokes)
    # They start 5 to 40 cm beside a component.
    assert min(abs(x - c) for k in truth.cracks for x in k.face[:, 0] for c in (2.0, 2.9, 3.2, 3.28)) < 0.5


def test_a_crack_is_drawn_thin_and_dark_in_seamless_plaster_where_it_projects() -> None:
    building = wall_with_door()
    truth = site_truth(building, "Ground", missing_share=0.0, distractors=0, obstacles=0, cracks=3, seed=3)
    crack = next(k for k in truth.cracks if k.normal[1] < 0)  # on the face the camera looks at
    centre = crack.face.mean(axis=0)
    eye = np.array([centre[0], 2.0, centre[2]])  # 1 m before it
    T = make_T(np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]), eye)
    cracked = bim_world(building, "Ground", truth)
    plain = bim_world(building, "Ground", SiteTruth(truth.installed))
    a = render_view(cracked, CAMERA, T, imaging=NO_NOISE).astype(int).mean(axis=2)
    b = render_view(plain, CAMERA, T, imaging=NO_NOISE).astype(int).mean(axis=2)
    (view,) = [v for v in project_components(cracked, CAMERA, T) if v.guid == crack.name]
    assert view.kind == "wall_crack" and not view.in_bim and view.visible_share == 1.0
    u0, v0, u1, v1 = view.box_px
    diff = b - a
    ys, xs = np.nonzero(np.abs(diff) > 4)
    assert xs.min() >= u0 - 1 and xs.max() <= u1 + 1 and ys.min() >= v0 - 1 and ys.max() <= v1 + 1
    inside = diff[int(v0) : int(v1) + 1, int(u0) : int(u1) + 1]
    # Thin: the crack darkens a small share of its box; dark: its core takes a good share of the light;
    # seamless: the plaster around it is the wall's own (the rest of the box as without the crack).
    assert 0.01 < np.mean(inside > 8) < 0.25
    assert inside.max() > 0.3 * crack.darkness * b.mean()
    assert np.median(np.abs(inside)) <= 1.0
