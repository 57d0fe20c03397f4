"""Missions of several legs through the API: a storey of two regions no route joins (a closed room with a
switch inside, another switch on its outer wall: the duplex's two flats in small), the Scout set down in
each. Both regions' items visited with the simulated site's truth, a runner dying on the second leg taken
over there, a real Scout's mission waiting for an operator to carry it to the second leg, a leg the Scout
cannot be set down on, and a leg per storey (two storeys of one room)."""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest

from app.bim.building import Storey
from app.bim.cache import save_building
from app.bim.jobs import component_row
from app.bim.models import BimComponent, BimModel
from app.bim.service import building_dir
from app.core.models import utcnow
from app.core.problems import ConflictError
from app.inspection.mission import region_legs
from app.inspection.missions import after_action, leg_of
from app.inspection.models import InspectionMission
from sim.inspection_data import scout_camera
from tests.bim.synthetic import box
from tests.bim.test_goal_base_reach import room_past_the_bend
from tests.bim.test_goals import closed_room, switch
from tests.inspection.missions import create_mission, heard_events
from tests.inspection.test_mission_runner import _claimed, placed_site, truth_of
from workers.mission import MissionDriver


def two_regions():
    """The closed room (no door) with its switch inside, and a switch ``out`` on its outer west wall."""
    building = closed_room(door=False)
    building.components.append(switch("out", 4.0 - 0.01, 5.5, normal=(-1.0, 0.0)))
    building.elements.append(box("out", (3.98, 5.46, 1.1), (4.0, 5.54, 1.18), "IfcSwitchingDevice"))
    return building


def two_storeys():
    """The closed room with a door, and the same room above it (storey ``Upper``, 3 m up) with a switch ``up``
    where the room's is: a leg per storey."""
    building = closed_room(door=True)
    building.storeys.append(Storey("u", "Upper", 3.0))
    up = np.array([0.0, 0.0, 3.0])
    building.elements += [
        box(f"{e.guid}-up", e.vertices.min(axis=0) + up, e.vertices.max(axis=0) + up, e.ifc_class, "Upper")
        for e in building.elements
        if e.guid != "switch"
    ]
    building.elements.append(box("up", (4.2, 5.46, 4.1), (4.22, 5.54, 4.18), "IfcSwitchingDevice", "Upper"))
    building.components.append(dataclasses.replace(switch("up", 4.21, 5.5, z=4.1), storey="Upper"))
    return building


async def synthetic_checklist(app, client, tokens, building=None) -> tuple[int, list[str]]:
    """The building (default: :func:`two_regions`) stored as an imported model of the site (its cache and
    component rows, as an import leaves them) and a checklist of its components posted; its id and the
    GUIDs in order."""
    building = building or two_regions()
    sha = f"synthetic-{len(building.storeys)}"
    save_building(building, building_dir(app.state.ctx.settings.data_dir, sha))
    async with app.state.sessionmaker() as session:
        model = BimModel(site_id=tokens.site_id, filename=f"{sha}.ifc", sha256=sha, size_bytes=0,
                         ifc_schema="IFC4", imported_at=utcnow())  # fmt: skip
        session.add(model)
        await session.flush()
        by_guid = {c.guid: c for c in building.components}
        session.add_all(
            BimComponent(bim_model_id=model.id, **component_row(e, by_guid.get(e.guid))) for e in building.elements
        )
        await session.commit()
        model_id = model.id
    items = [{"guid": c.guid} for c in building.components]
    body = {"bim_model_id": model_id, "name": sha, "items": items}
    created = await client.post(
        f"/api/v1/sites/{tokens.site_id}/checklists", json=body, headers=tokens.header("supervisor")
    )
    assert created.status_code == 201, created.text
    return created.json()["id"], [i["guid"] for i in created.json()["items"]]


class Sites:
    """A site factory recording each leg's site made: (storey, start) each, and the poses driven to."""

    def __init__(self, make=placed_site, die_on_leg: int | None = None) -> None:
        self.make, self.die_on_leg = make, die_on_leg
        self.made: list[tuple[str, tuple[float, float]]] = []
        self.driven: list[tuple[float, ...]] = []

    def __call__(self, building, storey, start, mission_id):
        self.made.append((storey, (start[0], start[1])))
        site = self.make(building, storey, start, mission_id)
        drive_to = site.drive_to
        site.drive_to = lambda pose: self.driven.append(tuple(pose)) or drive_to(pose)
        if len(self.made) - 1 == self.die_on_leg:

            def die(count, look_at=()):
                raise SystemExit("the runner died")

            site.take_window = die
        return site


async def _plan(app, mission_id: int) -> dict:
    async with app.state.sessionmaker() as session:
        return (await session.get(InspectionMission, mission_id)).goal_plan


async def _state(client, tokens, mission_id: int) -> dict:
    return (await client.get(f"/api/v1/missions/{mission_id}", headers=tokens.header("viewer"))).json()


async def _stale(app, mission_id: int) -> None:
    async with app.state.sessionmaker() as session:
        mission = await session.get(InspectionMission, mission_id)
        mission.heartbeat_at = None
        await session.commit()


def test_a_leg_is_found_from_the_goals_done_and_resume_sets_down_a_mission_awaiting_placement():
    plan = {"legs": [{"first_goal": 0, "goals": 2}, {"first_goal": 2, "goals": 0}, {"first_goal": 2, "goals": 3}]}
    assert [leg_of(plan, done)["index"] for done in range(6)] == [0, 0, 2, 2, 2, 2]  # a leg of no goal skipped
    assert leg_of(plan, 2)["of"] == 3 and leg_of(None, 0) is None
    assert after_action("awaiting_placement", "resume") == "running"
    assert after_action("awaiting_placement", "abort") == "aborted"
    with pytest.raises(ConflictError):
        after_action("awaiting_placement", "pause")


async def test_a_mission_over_two_regions_sets_the_scout_down_in_each_and_visits_both(app, client, tokens):
    checklist_id, guids = await synthetic_checklist(app, client, tokens)
    await create_mission(client, tokens, checklist_id)
    mission_id, lease = await _claimed(app)
    sites = Sites()
    async with heard_events(app) as heard:
        assert await MissionDriver(app.state.ctx, mission_id, sites, lease).drive() == "completed"
    plan = await _plan(app, mission_id)
    inside, outside = plan["legs"]
    assert [(leg["storey"], leg["region"], leg["items"]) for leg in plan["legs"]] == [
        ("Ground", 0, 1),
        ("Ground", 1, 1),
    ]
    assert 4.2 < inside["start_xy"][0] < 6.8 and 4.2 < inside["start_xy"][1] < 6.8 and outside["start_xy"][0] < 4.0
    assert (inside["first_goal"], inside["goals"], outside["first_goal"], outside["goals"]) == (0, 1, 1, 1)
    assert [g["items"] for g in plan["goals"]] == [["switch"], ["out"]] and plan["unreachable"] == []
    # One site per leg, the Scout set down at the leg's start: no route joins the two regions.
    assert sites.made == [("Ground", pytest.approx(tuple(leg["start_xy"]), abs=1e-3)) for leg in plan["legs"]]
    state = await _state(client, tokens, mission_id)
    truth = truth_of(two_regions(), "Ground", mission_id)
    expected = {g: "installed" if truth.installed[g] else "not_installed" for g in guids}
    assert {i["guid"]: i["status"] for i in state["items"]} == expected
    assert state["goals_done"] == state["goal_count"] == 2
    progress = [e for e in heard if e["type"] == "mission_progress"]
    legs_started = [
        (e["leg"]["index"], e["leg"]["of"], e["goals_done"]) for e in progress if e["change"] == "leg_started"
    ]
    assert legs_started == [(0, 2, 0), (1, 2, 1)]
    assert progress[-1]["change"] == "completed" and progress[-1]["leg"]["index"] == 1


async def test_a_runner_dying_on_the_second_leg_is_taken_over_there(app, client, tokens):
    checklist_id, _ = await synthetic_checklist(app, client, tokens)
    await create_mission(client, tokens, checklist_id)
    mission_id, lease = await _claimed(app)
    with pytest.raises(SystemExit):
        await MissionDriver(app.state.ctx, mission_id, Sites(die_on_leg=1), lease).drive()
    state = await _state(client, tokens, mission_id)
    assert state["status"] == "running" and state["goals_done"] == 1
    assert [i["status"] != "pending" for i in state["items"]] == [True, False]  # the room's switch only
    await _stale(app, mission_id)
    taken, lease = await _claimed(app)
    assert taken == mission_id
    sites = Sites()
    assert await MissionDriver(app.state.ctx, mission_id, sites, lease).drive() == "completed"
    plan = await _plan(app, mission_id)
    second = plan["legs"][1]
    assert sites.made == [("Ground", pytest.approx(tuple(second["start_xy"]), abs=1e-3))]  # not the first leg again
    assert sites.driven[0] == pytest.approx(tuple(plan["goals"][1]["pose"]))
    state = await _state(client, tokens, mission_id)
    assert state["goals_done"] == 2 and "pending" not in {i["status"] for i in state["items"]}


async def _until(condition, timeout_s: float = 60.0) -> None:
    for _ in range(int(timeout_s / 0.05)):
        if await condition():
            return
        await asyncio.sleep(0.05)
    raise AssertionError("timed out")


async def test_a_real_scout_waits_for_an_operator_to_set_it_down_on_the_next_leg(app, client, tokens):
    checklist_id, _ = await synthetic_checklist(app, client, tokens)
    await create_mission(client, tokens, checklist_id)
    mission_id, lease = await _claimed(app)
    sites = Sites()
    ctx = app.state.ctx

    async def awaiting() -> bool:
        return (await _state(client, tokens, mission_id))["status"] == "awaiting_placement"

    async with heard_events(app) as heard:
        driver = MissionDriver(ctx, mission_id, sites, lease, poll_s=0.01, placement="operator")
        task = asyncio.create_task(driver.drive())
        await _until(awaiting)
        await asyncio.sleep(0.3)
        assert not task.done() and len(sites.made) == 1  # the first leg done, the second not begun
        assert (await _state(client, tokens, mission_id))["goals_done"] == 1
        # The runner dies while it waits: the one taking over waits too, without asking again.
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await _stale(app, mission_id)
        taken, lease = await _claimed(app)
        assert taken == mission_id
        task = asyncio.create_task(
            MissionDriver(ctx, mission_id, sites, lease, poll_s=0.01, placement="operator").drive()
        )
        await asyncio.sleep(0.5)
        assert not task.done() and len(sites.made) == 1 and await awaiting()
        mission = f"/api/v1/missions/{mission_id}/resume"
        assert (await client.post(mission, headers=tokens.header("viewer"))).status_code == 403
        assert (await client.post(mission, headers=tokens.header("supervisor"))).status_code == 200
        assert await asyncio.wait_for(task, 60) == "completed"
    plan = await _plan(app, mission_id)
    second = plan["legs"][1]
    asked = [e for e in heard if e["type"] == "mission_progress" and e["change"] == "awaiting_placement"]
    assert len(asked) == 1 and asked[0]["status"] == "awaiting_placement"
    leg = asked[0]["leg"]
    assert (leg["index"], leg["storey"], leg["region"], leg["start_xy"]) == (1, "Ground", 1, second["start_xy"])
    assert sites.made[1] == ("Ground", pytest.approx(tuple(second["start_xy"]), abs=1e-3))
    assert (await _state(client, tokens, mission_id))["goals_done"] == 2


async def test_a_leg_whose_start_the_scout_cannot_be_set_down_at_leaves_its_items_unreachable(app, client, tokens):
    def refusing(building, storey, start, mission_id):  # the simulated site's refusal, outside the room
        if start[0] < 4.0:
            raise ValueError("no free cell to set the Scout down near its start")
        return placed_site(building, storey, start, mission_id)

    checklist_id, _ = await synthetic_checklist(app, client, tokens)
    await create_mission(client, tokens, checklist_id)
    mission_id, lease = await _claimed(app)
    sites = Sites(refusing)
    assert await MissionDriver(app.state.ctx, mission_id, sites, lease).drive() == "completed"
    assert len(sites.made) == 2 and len(sites.driven) >= 1  # the room's leg driven, the outside one refused
    report = (await client.get(f"/api/v1/missions/{mission_id}/report", headers=tokens.header("viewer"))).json()
    inside, outside = report["items"]
    assert inside["guid"] == "switch" and inside["status"] == "installed"
    assert outside["guid"] == "out" and outside["status"] == "unreachable"
    assert "could not be set down at the leg's start: no free cell" in outside["reason"]
    assert (await _state(client, tokens, mission_id))["goals_done"] == 2


async def test_a_mission_over_two_storeys_runs_a_leg_on_each_storeys_map(app, client, tokens):
    checklist_id, _ = await synthetic_checklist(app, client, tokens, two_storeys())
    await create_mission(client, tokens, checklist_id)  # one mission over both storeys
    mission_id, lease = await _claimed(app)
    sites = Sites()
    assert await MissionDriver(app.state.ctx, mission_id, sites, lease).drive() == "completed"
    plan = await _plan(app, mission_id)
    assert [(leg["storey"], leg["first_goal"], leg["goals"]) for leg in plan["legs"]] == [
        ("Ground", 0, 1),
        ("Upper", 1, 1),
    ]
    assert [storey for storey, _ in sites.made] == ["Ground", "Upper"]
    # Both switches seen (the site's truth has both installed), each on its own storey's floor.
    report = (await client.get(f"/api/v1/missions/{mission_id}/report", headers=tokens.header("viewer"))).json()
    assert [(i["guid"], i["status"]) for i in report["items"]] == [("switch", "installed"), ("up", "installed")]
    assert [truth_of(two_storeys(), s, mission_id).installed for s in ("Ground", "Upper")] == [
        {"switch": True},
        {"up": True},
    ]
    heights = [i["position_building_m"][2] for i in report["items"]]
    assert heights == [pytest.approx(1.14, abs=0.03), pytest.approx(4.14, abs=0.03)]


def test_a_room_only_a_disc_of_the_scouts_width_reaches_is_a_leg_of_its_own() -> None:
    """The rooms behind a passage the Scout's 0.93 x 0.70 m base cannot turn through (duplex's Level 1 in
    small: ``room_past_the_bend``) are a leg: the Scout is set down there and its items get goals."""
    building = room_past_the_bend()
    legs = region_legs(building, building.components, scout_camera(1.0))
    assert [(leg.planner.storey, leg.region, [c.guid for c in leg.items]) for leg in legs] == [
        ("Ground", 0, ["floor"]),
        ("Ground", 1, ["room"]),
    ]
    plan = legs[1].planner.plan(legs[1].items, legs[1].start_xy)
    assert plan.unreachable == [] and [g.items for g in plan.goals] == [["room"]]
