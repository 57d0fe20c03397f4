"""Camera routes: create/list/read with intrinsics and extrinsics; intrinsic calibration as a job from
uploaded images (run here by the job runner), extrinsic calibration from a marker image and points."""

from __future__ import annotations

import json

import cv2
import numpy as np

from app.jobs.service import claim_next, run_job
from app.vision.camera import Camera
from tests.vision.conftest import FloorMarker

GUESS = {
    "K": [[1000.0, 0, 640.0], [0, 1000.0, 480.0], [0, 0, 1]],
    "dist": [0, 0, 0, 0, 0],
    "width": 1280,
    "height": 960,
}


async def test_create_list_read_and_refuse(client, tokens) -> None:
    admin = tokens.header("admin")
    created = await client.post(
        "/api/v1/cameras", json={"name": "boom", "robot_id": tokens.robot_id, **GUESS}, headers=admin
    )
    assert created.status_code == 201, created.text
    camera = created.json()
    assert camera["T_base_camera"] is None and camera["K"][0][0] == 1000.0
    assert (await client.post("/api/v1/cameras", json={"name": "boom", **GUESS}, headers=admin)).status_code == 409
    listed = await client.get("/api/v1/cameras", headers=tokens.header("viewer"))
    assert [c["name"] for c in listed.json()] == ["boom"]
    assert (await client.get(f"/api/v1/cameras/{camera['id']}", headers=admin)).json()["id"] == camera["id"]
    missing = await client.get("/api/v1/cameras/999", headers=admin)
    assert missing.status_code == 404 and missing.headers["content-type"] == "application/problem+json"
    bad_k = {**GUESS, "K": [[-1.0, 0, 640.0], [0, 1000.0, 480.0], [0, 0, 1]]}
    response = await client.post("/api/v1/cameras", json={"name": "bad", **bad_k}, headers=admin)
    assert response.status_code == 422
    response = await client.post("/api/v1/cameras", json={"name": "orphan", "robot_id": 999, **GUESS}, headers=admin)
    assert response.status_code == 422 and response.json()["errors"][0]["loc"][-1] == "robot_id"


async def test_intrinsic_calibration_job_stores_the_result(
    app, client, tokens, camera: Camera, rig_pngs: list[tuple[str, bytes]]
) -> None:
    admin = tokens.header("admin")
    camera_id = (await client.post("/api/v1/cameras", json={"name": "cal", **GUESS}, headers=admin)).json()["id"]
    files = [("images", (name, png, "image/png")) for name, png in rig_pngs]
    too_few = await client.post(f"/api/v1/cameras/{camera_id}/calibrations/intrinsics", files=files[:2], headers=admin)
    assert too_few.status_code == 422
    garbage = [("images", ("x.png", b"not an image", "image/png"))] * 3
    assert (
        await client.post(f"/api/v1/cameras/{camera_id}/calibrations/intrinsics", files=garbage, headers=admin)
    ).status_code == 422
    started = await client.post(f"/api/v1/cameras/{camera_id}/calibrations/intrinsics", files=files, headers=admin)
    assert started.status_code == 202, started.text
    job = started.json()
    assert job["status"] == "queued" and job["kind"] == "vision.calibrate_intrinsics"

    async with app.state.sessionmaker() as session:
        claimed = await claim_next(session, "test-worker")
    assert claimed is not None and claimed.id == job["id"]
    await run_job(app.state.sessionmaker, claimed.id, "test-worker")

    done = (await client.get(f"/api/v1/jobs/{job['id']}", headers=admin)).json()
    assert done["status"] == "succeeded", done["error"]
    assert done["progress"] == 1.0 and done["result"]["images_used"] == [f"rig{i}.png" for i in range(5)]
    stored = (await client.get(f"/api/v1/cameras/{camera_id}", headers=admin)).json()
    assert abs(stored["K"][0][0] / camera.fx - 1) < 0.005 and abs(stored["K"][1][2] - camera.cy) < 2.0
    assert stored["intrinsics_report"]["rms_px"] < 0.3 and stored["intrinsics_report"]["job_id"] == job["id"]


async def test_extrinsic_calibration_stores_T_base_camera(
    client, tokens, camera: Camera, floor_marker: FloorMarker
) -> None:
    admin = tokens.header("admin")
    body = {"name": "fixed", **camera.to_json()}
    camera_id = (await client.post("/api/v1/cameras", json=body, headers=admin)).json()["id"]
    T_base_marker = floor_marker.on_floor(1.5, -0.2)
    image = floor_marker.image(T_base_marker)
    points = floor_marker.points_json(floor_marker.pinpointed(T_base_marker, 0.0, seed=0))
    marker = floor_marker.marker
    T_base_camera = floor_marker.T_base_camera
    form = {"marker": json.dumps(marker.to_json()), "points": json.dumps(points)}
    upload = {"image": ("marker.png", cv2.imencode(".png", image)[1].tobytes(), "image/png")}
    response = await client.post(
        f"/api/v1/cameras/{camera_id}/calibrations/extrinsics", data=form, files=upload, headers=admin
    )
    assert response.status_code == 200, response.text
    stored = response.json()
    np.testing.assert_allclose(np.array(stored["T_base_camera"])[:3, 3], T_base_camera[:3, 3], atol=3e-3)
    assert stored["extrinsics_report"]["reprojection_rms_px"] < 0.2
    few = {**form, "points": json.dumps({"points": points["points"][:3]})}
    refused = await client.post(
        f"/api/v1/cameras/{camera_id}/calibrations/extrinsics", data=few, files=upload, headers=admin
    )
    assert refused.status_code == 422 and "at least 4" in refused.text
