"""The missions API: creation refused at its field (a checklist or robot of another site, a robot not a
Scout), a pending item row per checklist item, pause/resume/abort and their conflicts, no report before the end,
a checklist over several storeys as one mission telling the leg it is on."""

from __future__ import annotations

import dataclasses

from sqlalchemy import select

from app.bim.models import BimComponent
from app.inspection.mission import storey_legs
from app.inspection.missions import after_action, progress_event
from app.inspection.models import InspectionMission
from app.robots.models import Robot
from tests.bim.synthetic import wall_with_door
from tests.inspection.missions import create_mission, heard_events, sample_checklist


def test_transitions_and_progress_events():
    assert after_action("running", "pause") == "paused" and after_action("paused", "resume") == "running"
    event = progress_event(4, 1, "goal_done", "running", 3, 11, {"installed": 5, "pending": 9})
    assert (event["type"], event["goals_done"], event["goal_count"]) == ("mission_progress", 3, 11)


async def test_missions_are_refused_at_their_field(app, client, tokens):
    checklist_id, _ = await sample_checklist(app, client, tokens)
    async with app.state.sessionmaker() as session:
        arm = Robot(site_id=tokens.site_id, name="kr120", kind="kuka")
        session.add(arm)
        await session.commit()
        arm_id = arm.id
    supervisor, url = tokens.header("supervisor"), f"/api/v1/sites/{tokens.site_id}/missions"
    for body, field, words in [
        ({"checklist_id": 999, "robot_id": tokens.robot_id}, "checklist_id", "has no checklist 999"),
        ({"checklist_id": checklist_id, "robot_id": 999}, "robot_id", "has no robot 999"),
        ({"checklist_id": checklist_id, "robot_id": arm_id}, "robot_id", "is a kuka, not a scout"),
    ]:
        refused = await client.post(url, json=body, headers=supervisor)
        assert refused.status_code == 422, refused.text
        assert refused.json()["errors"][0]["loc"] == ["body", field] and words in refused.json()["detail"]
    assert (await client.post("/api/v1/sites/999/missions", json=body, headers=supervisor)).status_code == 404
    listed = await client.get(url, headers=tokens.header("viewer"))
    assert listed.json() == []


async def test_pause_resume_abort_and_no_report_before_the_end(app, client, tokens):
    checklist_id, guids = await sample_checklist(app, client, tokens)
    mission = await create_mission(client, tokens, checklist_id)
    assert mission["status"] == "pending" and mission["goal_count"] is None and mission["report_id"] is None
    assert [i["guid"] for i in mission["items"]] == guids and {i["status"] for i in mission["items"]} == {"pending"}
    supervisor, viewer, mid = tokens.header("supervisor"), tokens.header("viewer"), mission["id"]
    assert (await client.post(f"/api/v1/missions/{mid}/resume", headers=supervisor)).status_code == 409
    assert (await client.post(f"/api/v1/missions/{mid}/pause", headers=viewer)).status_code == 403
    assert (await client.post(f"/api/v1/missions/{mid}/pause", headers=supervisor)).json()["status"] == "paused"
    assert (await client.post(f"/api/v1/missions/{mid}/resume", headers=supervisor)).json()["status"] == "running"
    assert (await client.post(f"/api/v1/missions/{mid}/abort", headers=supervisor)).json()["status"] == "aborted"
    again = await client.post(f"/api/v1/missions/{mid}/abort", headers=supervisor)
    assert again.status_code == 409 and again.headers["content-type"] == "application/problem+json"
    report = await client.get(f"/api/v1/missions/{mid}/report", headers=viewer)
    assert report.status_code == 404 and "no report yet" in report.json()["detail"]
    assert (await client.get("/api/v1/missions/999", headers=viewer)).status_code == 404
    listed = await client.get(f"/api/v1/sites/{tokens.site_id}/missions", headers=viewer)
    assert [m["id"] for m in listed.json()] == [mid]


def test_items_on_several_storeys_are_one_leg_per_storey():
    door = wall_with_door().components[0]
    upper = dataclasses.replace(door, guid="upper", storey="Upper")
    legs = storey_legs([door, upper, wall_with_door().components[1]])
    expected = [("Ground", ["door", "switch"]), ("Upper", ["upper"])]
    assert [(name, [c.guid for c in leg]) for name, leg in legs] == expected


def _leg(storey: str, region: int, start_xy: list[float], first_goal: int, goals: int) -> dict:
    """A leg of a stored goal plan, as ``workers.mission.legs_plan`` writes it."""
    return {
        "storey": storey, "region": region, "start_xy": start_xy, "items": goals, "first_goal": first_goal,
        "goals": goals, "unreachable": [],
    }  # fmt: skip


async def test_a_checklist_spanning_storeys_is_one_mission_that_tells_where_to_set_the_scout_down(app, client, tokens):
    checklist_id, guids = await sample_checklist(app, client, tokens)
    async with app.state.sessionmaker() as session:
        component = await session.scalar(select(BimComponent).where(BimComponent.guid == guids[-1]))
        component.storey = "Attic"  # the sample flat has one storey: move one item up
        await session.commit()
    mission = await create_mission(client, tokens, checklist_id)
    assert [i["guid"] for i in mission["items"]] == guids and {i["status"] for i in mission["items"]} == {"pending"}
    assert mission["leg"] is None and mission["goal_count"] is None  # no plan yet
    mid, viewer = mission["id"], tokens.header("viewer")
    # The runner's plan: the flat's goals, then the attic's; the Scout carried up after the flat's three.
    legs = [_leg("Flat", 0, [1.25, 2.5], 0, 3), _leg("Attic", 0, [4.0, -0.75], 3, 1)]
    async with app.state.sessionmaker() as session:
        stored = await session.get(InspectionMission, mid)
        stored.goal_plan = {"goals": [{}] * 4, "unreachable": [], "travel_m": 0.0, "paper_goals": [], "legs": legs}
        stored.status, stored.goals_done = "running", 2
        await session.commit()
    on = (await client.get(f"/api/v1/missions/{mid}", headers=viewer)).json()["leg"]
    assert (on["index"], on["of"], on["storey"], on["first_goal"], on["goals"]) == (0, 2, "Flat", 0, 3)
    async with app.state.sessionmaker() as session:
        stored = await session.get(InspectionMission, mid)
        stored.status, stored.goals_done = "awaiting_placement", 3
        await session.commit()
    state = (await client.get(f"/api/v1/missions/{mid}", headers=viewer)).json()
    assert state["status"] == "awaiting_placement" and (state["goals_done"], state["goal_count"]) == (3, 4)
    assert state["leg"] == {**legs[1], "index": 1, "of": 2}  # where to set the Scout down: the attic's start
    async with heard_events(app) as heard:
        resumed = await client.post(f"/api/v1/missions/{mid}/resume", headers=tokens.header("supervisor"))
    assert resumed.json()["status"] == "running" and resumed.json()["leg"]["start_xy"] == [4.0, -0.75]
    (told,) = [e for e in heard if e["type"] == "mission_progress"]
    assert told["change"] == "resumed" and told["leg"] == {**legs[1], "index": 1, "of": 2}
