"""Hostile request input (issue 14, HTTP): empty or undecodable uploads, values of the wrong JSON type, commands
and runs that mean nothing. Each is a 422 problem at its field, never a 500 and never a silent coercion."""

from __future__ import annotations

import json

import pytest

from app.core.problems import InputError
from app.vision.bundles import building_marker
from app.vision.pipeline import decode_image

CAMERA = {"K": [[1000, 0, 640], [0, 1000, 480], [0, 0, 1]], "dist": [0, 0, 0, 0, 0], "width": 1280, "height": 960}
NOT_AN_IMAGE = [b"", b"not an image", b"\xff\xd8\xff" + b"\0" * 16, b"\x89PNG\r\n\x1a\n"]


def loc_of(response) -> list:
    assert response.status_code == 422, response.text
    assert response.headers["content-type"] == "application/problem+json"
    return response.json()["errors"][0]["loc"]


@pytest.mark.parametrize("data", NOT_AN_IMAGE)
def test_the_decoder_refuses_empty_and_undecodable_bytes_at_the_field(data: bytes) -> None:
    with pytest.raises(InputError) as refused:
        decode_image(data, gray=False, loc=("images", 2))
    assert refused.value.problems[0].loc == ("images", 2)


async def _camera_id(client, tokens) -> int:
    response = await client.post("/api/v1/cameras", json={"name": "c", **CAMERA}, headers=tokens.header("admin"))
    assert response.status_code == 201, response.text
    return response.json()["id"]


@pytest.mark.parametrize("data", [b"", b"not an image"])
async def test_every_image_upload_refuses_an_empty_or_undecodable_image(client, tokens, data: bytes) -> None:
    admin = tokens.header("admin")
    camera_id = await _camera_id(client, tokens)
    url = f"/api/v1/cameras/{camera_id}/calibrations"
    form = {
        "marker": json.dumps(building_marker().to_json()),
        "points": json.dumps({"points": [{"X_base_m": [i, 0, 0], "X_marker_m": [0, i, 0]} for i in range(4)]}),
    }
    upload = {"image": ("marker.png", data, "image/png")}
    assert loc_of(await client.post(f"{url}/extrinsics", data=form, files=upload, headers=admin)) == ["image"]
    images = [("images", (f"rig{i}.png", data, "image/png")) for i in range(3)]
    assert loc_of(await client.post(f"{url}/intrinsics", files=images, headers=admin)) == ["images", 0]


async def test_false_is_not_a_number_and_zero_is_not_a_boolean(client, tokens) -> None:
    supervisor = tokens.header("supervisor")
    base_pose = {"base_pose": [False, 0, 0, 0, 0, 0]}
    response = await client.post("/api/v1/plans/1/check", json=base_pose, headers=supervisor)
    assert loc_of(response) == ["body", "base_pose", 0]
    response = await client.post("/api/v1/designs/1/plan", json={"allow_collisions": 0}, headers=supervisor)
    assert loc_of(response) == ["body", "allow_collisions"]
    gripper = {"command": "arm", "kind": "gripper", "values": [False]}
    response = await client.post(f"/api/v1/robots/{tokens.robot_id}/commands", json=gripper, headers=supervisor)
    assert loc_of(response) == ["body", "arm", "values", 0]
    robot = {"site_id": str(tokens.site_id), "name": "r", "kind": "kuka"}
    assert loc_of(await client.post("/api/v1/robots", json=robot, headers=supervisor)) == ["body", "site_id"]


async def test_json_integers_are_still_numbers_and_enum_values_still_enums(client, tokens) -> None:
    supervisor = tokens.header("supervisor")
    gripper = {"command": "arm", "kind": "gripper", "values": [1], "expires_in_s": 5}
    response = await client.post(f"/api/v1/robots/{tokens.robot_id}/commands", json=gripper, headers=supervisor)
    assert response.status_code == 202, response.text
    assert response.json()["body"]["values"] == [1.0]
    response = await client.post("/api/v1/tokens", json={"role": "viewer"}, headers=tokens.header("admin"))
    assert response.status_code == 201 and response.json()["role"] == "viewer"


@pytest.mark.parametrize(
    ("kind", "values"), [("goto", [100.0]), ("shift", [1, 2, 3]), ("gripper", [0, 1]), ("gripper", [0.5])]
)
async def test_an_arm_command_takes_the_values_its_kind_needs(client, tokens, kind: str, values: list) -> None:
    body = {"command": "arm", "kind": kind, "frame": "block100", "values": values}
    response = await client.post(
        f"/api/v1/robots/{tokens.robot_id}/commands", json=body, headers=tokens.header("supervisor")
    )
    assert loc_of(response) == ["body", "arm", "values"]


async def test_a_run_needs_an_arm_not_a_scout(client, tokens) -> None:
    supervisor = tokens.header("supervisor")
    plan = await client.post("/api/v1/plans", json={"name": "p", "text": "Gripper 0\n"}, headers=supervisor)
    assert plan.status_code == 201, plan.text
    body = {"plan_id": plan.json()["id"], "robot_id": tokens.robot_id}  # the fixture's robots are scouts
    response = await client.post("/api/v1/runs", json=body, headers=supervisor)
    assert loc_of(response) == ["body", "robot_id"]
    assert "scout" in response.json()["detail"]
    assert (await client.get("/api/v1/runs", headers=supervisor)).json() == []


async def test_an_image_route_takes_up_to_the_image_limit_and_answers_413_beyond(client, tokens, settings) -> None:
    admin = tokens.header("admin")
    url = f"/api/v1/cameras/{await _camera_id(client, tokens)}/calibrations/extrinsics"
    form = {"marker": json.dumps(building_marker().to_json()), "points": json.dumps({"points": []})}
    over_json = {"image": ("big.png", b"\0" * (settings.max_json_bytes * 2), "image/png")}
    response = await client.post(url, data=form, files=over_json, headers=admin)
    assert response.status_code == 422  # read and refused for what it is, not for its size
    too_big = {"image": ("huge.png", b"\0" * (settings.max_image_bytes + 1), "image/png")}
    response = await client.post(url, data=form, files=too_big, headers=admin)
    assert response.status_code == 413 and response.headers["content-type"] == "application/problem+json"
