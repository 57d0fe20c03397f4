"""The designs and plans routes: layout on create, plans generated or uploaded, problems at the field."""

from __future__ import annotations

import json

from sqlalchemy import select

from app.assembly.models import PlanStep
from app.assembly.plan_format import parse

from .conftest import EXAMPLE
from .walls import arc_wall


async def create(client, tokens, design) -> dict:
    response = await client.post("/api/v1/designs", json=design, headers=tokens.header("supervisor"))
    assert response.status_code == 201, response.text
    return response.json()


async def test_create_design_returns_layout_and_warnings(client, tokens):
    body = await create(client, tokens, json.loads(EXAMPLE.read_text()))
    assert body["courses"] == 3 and len(body["blocks"]) == 24
    assert body["collisions"] == [] and body["unsupported"] == ["c1b7", "c2b0"]
    assert body["blocks"][0]["name"] == "c0b0" and body["blocks"][0]["position_m"][2] == 0.01
    again = await client.get(f"/api/v1/designs/{body['id']}", headers=tokens.header("viewer"))
    assert again.status_code == 200 and again.json()["blocks"] == body["blocks"]
    listed = await client.get("/api/v1/designs", headers=tokens.header("viewer"))
    assert [d["id"] for d in listed.json()] == [body["id"]]


async def test_invalid_design_is_422_problem_pointing_at_the_field(client, tokens):
    design = json.loads(EXAMPLE.read_text())
    design["surface"]["knots_u"] = [0, 0, 1, 1]
    response = await client.post("/api/v1/designs", json=design, headers=tokens.header("admin"))
    assert response.status_code == 422
    assert response.headers["content-type"] == "application/problem+json"
    (error,) = response.json()["errors"]
    assert error["loc"] == ["body", "surface", "knots_u"] and "needs 6 knots" in error["msg"]


async def test_generated_plan_text_round_trips_and_checks_clean(client, tokens):
    design = await create(client, tokens, json.loads(EXAMPLE.read_text()))
    response = await client.post(f"/api/v1/designs/{design['id']}/plan", json={}, headers=tokens.header("supervisor"))
    assert response.status_code == 201, response.text
    plan = response.json()
    assert plan["source"] == "generated" and plan["step_count"] == 216
    text = (await client.get(f"/api/v1/plans/{plan['id']}/text", headers=tokens.header("viewer"))).text
    assert text.startswith("# c0b0 from block100\nGripper 0\n") and len(parse(text).steps) == 216
    check = await client.post(f"/api/v1/plans/{plan['id']}/check", json={}, headers=tokens.header("viewer"))
    assert check.status_code == 200 and check.json()["ok"] and check.json()["placed"] == 24
    far = await client.post(
        f"/api/v1/plans/{plan['id']}/check", json={"base_pose": [-3000, 0, 0, 0, 0, 0]}, headers=tokens.header("viewer")
    )
    failures = far.json()["failures"]
    # The base camera stands on the robot's base: 3 m away it sees no staged block (reported first).
    assert [f["reason"] for f in failures[:24]] == ["staging"] * 24
    assert failures[0]["block"] and len(failures[24]["pose_mm_deg"]) == 6 and "staging" in far.json()["site"]
    assert not far.json()["ok"] and failures[24]["line"] == 3 and failures[24]["reason"] == "unreachable"


async def test_colliding_design_is_planned_only_when_asked(client, tokens):
    design = await create(client, tokens, arc_wall(0.5, 120))
    assert len(design["collisions"]) == 14
    url = f"/api/v1/designs/{design['id']}/plan"
    refused = await client.post(url, json={}, headers=tokens.header("supervisor"))
    assert refused.status_code == 409
    assert refused.json()["collisions"][0]["a"] == "c0b0" and len(refused.json()["collisions"]) == 14
    allowed = await client.post(url, json={"allow_collisions": True}, headers=tokens.header("supervisor"))
    assert allowed.status_code == 201


async def test_uploaded_plan_is_validated_with_line_and_column(app, client, tokens):
    bad = {"name": "by hand", "text": "Gripper 0\nGoto building 1 2 3 0 0 x\n"}
    response = await client.post("/api/v1/plans", json=bad, headers=tokens.header("supervisor"))
    assert response.status_code == 422
    (error,) = response.json()["errors"]
    assert (error["line"], error["column"], error["loc"]) == (2, 25, ["body", "text"])
    good = {"name": "by hand", "text": "# by hand\nGripper 0\nGoto building 1800 0 300 0 0 0\n"}
    stored = await client.post("/api/v1/plans", json=good, headers=tokens.header("supervisor"))
    assert stored.status_code == 201 and stored.json()["step_count"] == 2
    async with app.state.sessionmaker() as session:
        rows = (await session.scalars(select(PlanStep).where(PlanStep.plan_id == stored.json()["id"]))).all()
    assert [(r.index, r.line, r.kind, r.frame, r.values) for r in sorted(rows, key=lambda r: r.index)] == [
        (0, 2, "gripper", None, [0]),
        (1, 3, "goto", "building", [1800.0, 0.0, 300.0, 0.0, 0.0, 0.0]),
    ]
    listed = await client.get("/api/v1/plans", headers=tokens.header("viewer"))
    assert [(p["name"], p["step_count"]) for p in listed.json()] == [("by hand", 2)]
    bad_pose = await client.post(
        f"/api/v1/plans/{stored.json()['id']}/check",
        json={"staging": {"blocks": [{"marker_id": -1}]}},
        headers=tokens.header("viewer"),
    )
    assert bad_pose.status_code == 422
    assert bad_pose.json()["errors"][0]["loc"] == ["body", "staging", "blocks", 0, "marker_id"]


async def test_a_design_for_an_unknown_site_is_404(client, tokens):
    response = await client.post(
        "/api/v1/designs", params={"site_id": 999}, json=arc_wall(2.0, 40), headers=tokens.header("admin")
    )
    assert response.status_code == 404 and response.json()["detail"] == "no site 999"
    with_site = await client.post(
        "/api/v1/designs", params={"site_id": tokens.site_id}, json=arc_wall(2.0, 40), headers=tokens.header("admin")
    )
    assert with_site.status_code == 201 and with_site.json()["site_id"] == tokens.site_id
