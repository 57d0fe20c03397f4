"""The BIM API through the ASGI app on the embedded SQLite: IFC upload and its import job, components, maps,
the 3D scene, checklists; refusals at their field, a failed import that leaves nothing and can be retried."""

from __future__ import annotations

import csv
import io
import json
from datetime import timedelta
from pathlib import Path

import cv2
import ifcopenshell
import numpy as np
import pytest
import trimesh
from sqlalchemy import func, select

from app.bim import jobs as bim_jobs
from app.bim.ifc import SHARED_IFC_DIR
from app.bim.maps import MAP_VERSION, read_ros_map
from app.bim.models import BimComponent
from app.bim.sample_flat import write_sample_flat
from app.core.models import utcnow
from app.jobs.service import MAX_ATTEMPTS, STALE_AFTER_S, claim_next, run_job
from tests.conftest import shared_data

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SAMPLE_FLAT = EXAMPLES / "sample-flat.ifc"
OPEN_HOUSE = SHARED_IFC_DIR / "IfcOpenHouse_IFC4.ifc"
DUPLEX = SHARED_IFC_DIR / "duplex.ifc"
INSPECTABLE = ("IfcDoor", "IfcWindow", "IfcSwitchingDevice", "IfcOutlet", "IfcElectricDistributionBoard")


async def upload(client, tokens, path: Path, site_id: int | None = None, name: str | None = None):
    files = {"file": (name or path.name, path.read_bytes(), "application/octet-stream")}
    return await client.post(
        f"/api/v1/sites/{site_id or tokens.site_id}/bim", files=files, headers=tokens.header("supervisor")
    )


async def run_jobs(app) -> int:
    """Run every queued job to its end, as the jobs worker would; how many ran."""
    ran = 0
    while True:
        async with app.state.sessionmaker() as session:
            job = await claim_next(session, "test-worker")
        if job is None:
            return ran
        await run_job(app.state.sessionmaker, job.id, "test-worker")
        ran += 1


async def imported(app, client, tokens, path: Path) -> dict:
    created = await upload(client, tokens, path)
    assert created.status_code == 201, created.text
    assert await run_jobs(app) == 1
    model = (await client.get(f"/api/v1/bim/{created.json()['id']}", headers=tokens.header("viewer"))).json()
    assert model["status"] == "imported", model["error"]
    return model


def counts_in_file(path: Path) -> dict[str, int]:
    """Doors, windows and wall-mounted items per class, counted by IfcOpenShell on the file itself."""
    model = ifcopenshell.open(str(path))
    counts = {c: len(model.by_type(c, include_subtypes=False)) for c in INSPECTABLE if _in_schema(model, c)}
    return {c: n for c, n in counts.items() if n}


def _in_schema(model, ifc_class: str) -> bool:
    try:
        model.by_type(ifc_class)
        return True
    except RuntimeError:
        return False


async def component_rows(app, model_id: int) -> int:
    async with app.state.sessionmaker() as session:
        return await session.scalar(
            select(func.count()).select_from(BimComponent).where(BimComponent.bim_model_id == model_id)
        )


async def all_components(client, tokens, model_id: int, **params) -> list[dict]:
    page = await client.get(
        f"/api/v1/bim/{model_id}/components", params={"limit": 1000, **params}, headers=tokens.header("viewer")
    )
    assert page.status_code == 200, page.text
    return page.json()["items"]


@pytest.mark.parametrize(("length_unit", "unit_scale_m"), [("MILLIMETRE", 0.001), ("FOOT", 0.3048)])
async def test_sample_flat_upload_imports_with_progress_and_counts(
    app, client, tokens, tmp_path, monkeypatch, length_unit: str, unit_scale_m: float
) -> None:
    flat = tmp_path / "sample-flat.ifc"
    truth = write_sample_flat(flat, length_unit=length_unit)
    if length_unit == "MILLIMETRE":
        assert flat.read_bytes() == SAMPLE_FLAT.read_bytes()  # the shipped file is this one
    created = await upload(client, tokens, flat)
    assert created.status_code == 201, created.text
    body = created.json()
    assert body["status"] == "queued" and body["progress"] == 0.0 and body["job_id"] is not None
    assert body["size_bytes"] == flat.stat().st_size and body["filename"] == "sample-flat.ifc"
    job = (await client.get(f"/api/v1/jobs/{body['job_id']}", headers=tokens.header("viewer"))).json()
    assert job["kind"] == "bim_import" and job["status"] == "queued"

    fractions: list[float] = []
    real_read = bim_jobs.read_ifc

    def read_watched(path, progress):
        return real_read(path, progress=lambda done, total: (fractions.append(done / total), progress(done, total)))

    monkeypatch.setattr(bim_jobs, "read_ifc", read_watched)
    assert await run_jobs(app) == 1
    assert fractions == sorted(fractions) and fractions[-1] == 1.0

    model = (await client.get(f"/api/v1/bim/{body['id']}", headers=tokens.header("viewer"))).json()
    assert model["status"] == "imported" and model["progress"] == 1.0 and model["error"] is None
    summary = model["summary"]
    assert model["ifc_schema"] == summary["schema"] == "IFC4" and summary["unit_scale_m"] == pytest.approx(unit_scale_m)
    assert [s["name"] for s in summary["storeys"]] == ["Flat"]
    assert summary["storeys"][0]["elevation_m"] == pytest.approx(3.0)
    assert summary["components"] == counts_in_file(flat)
    assert summary["components"] == {
        "IfcDoor": 4, "IfcElectricDistributionBoard": 1, "IfcOutlet": 3, "IfcSwitchingDevice": 3, "IfcWindow": 3,
    }  # fmt: skip
    assert sum(summary["counts"].values()) == summary["elements"] == await component_rows(app, body["id"])
    done = (await client.get(f"/api/v1/jobs/{body['job_id']}", headers=tokens.header("viewer"))).json()
    assert done["status"] == "succeeded" and done["progress"] == 1.0
    assert "components" not in done["result"] and done["result"]["summary"] == summary

    # Every measured component as stored: within 5 cm and 5 degrees of the flat's truth.
    measured = {c["guid"]: c for c in await all_components(client, tokens, body["id"]) if c["position"] is not None}
    assert measured.keys() == truth["components"].keys()
    for guid, expected in truth["components"].items():
        component = measured[guid]
        assert (component["ifc_class"], component["name"], component["storey"]) == (
            expected["ifc_class"], expected["name"], "Flat"
        )  # fmt: skip
        assert np.linalg.norm(np.subtract(component["position"], expected["position"])) < 0.05, component["name"]
        assert np.dot(component["normal"], expected["normal"]) > np.cos(np.radians(5)), component["name"]
        sizes = [component[k] for k in ("width_m", "height_m", "depth_m")]
        assert sizes == pytest.approx([expected[k] for k in ("width", "height", "depth")], abs=0.05)
        (outline,) = component["footprint"]
        lo, hi = np.min(outline, axis=0), np.max(outline, axis=0)
        assert np.all(lo - 0.01 <= component["position"][:2]) and np.all(component["position"][:2] <= hi + 0.01)
        half_extents = sorted(component["obb"]["half_extents_m"])
        assert 2 * half_extents[-1] == pytest.approx(max(sizes), abs=0.05)


async def test_the_same_file_twice_is_one_model(app, client, tokens) -> None:
    shared_data(OPEN_HOUSE, "the IfcOpenHouse model")
    first = await upload(client, tokens, OPEN_HOUSE)
    again = await upload(client, tokens, OPEN_HOUSE, name="renamed.ifc")
    assert (first.status_code, again.status_code) == (201, 200)
    assert again.json()["id"] == first.json()["id"] and again.json()["job_id"] == first.json()["job_id"]
    site = await client.post("/api/v1/sites", json={"name": "second site"}, headers=tokens.header("admin"))
    elsewhere = await upload(client, tokens, OPEN_HOUSE, site_id=site.json()["id"])
    assert elsewhere.status_code == 201 and elsewhere.json()["id"] != first.json()["id"]
    assert elsewhere.json()["sha256"] == first.json()["sha256"]
    listed = (await client.get(f"/api/v1/sites/{tokens.site_id}/bim", headers=tokens.header("viewer"))).json()
    assert [m["id"] for m in listed] == [first.json()["id"]]
    assert await run_jobs(app) == 2
    listed = (await client.get(f"/api/v1/sites/{tokens.site_id}/bim", headers=tokens.header("viewer"))).json()
    assert listed[0]["status"] == "imported"
    assert listed[0]["summary"]["components"] == counts_in_file(OPEN_HOUSE) == {"IfcDoor": 1, "IfcWindow": 5}


async def test_duplex_in_ifc2x3_pages_and_filters(app, client, tokens) -> None:
    shared_data(DUPLEX, "the duplex model")
    model = await imported(app, client, tokens, DUPLEX)
    model_id, summary = model["id"], model["summary"]
    assert summary["schema"] == "IFC2X3" and summary["components"] == counts_in_file(DUPLEX)
    assert [s["name"] for s in summary["storeys"]] == ["T/FDN", "Level 1", "Level 2", "Roof"]

    pages, offset = [], 0
    while True:
        page = (
            await client.get(
                f"/api/v1/bim/{model_id}/components",
                params={"limit": 50, "offset": offset},
                headers=tokens.header("viewer"),
            )
        ).json()
        assert page["total"] == summary["elements"] and page["limit"] == 50 and page["offset"] == offset
        if not page["items"]:
            break
        pages.append([c["id"] for c in page["items"]])
        offset += 50
    ids = [i for page in pages for i in page]
    assert len(ids) == len(set(ids)) == summary["elements"] and ids == sorted(ids)
    assert all(len(p) == 50 for p in pages[:-1])

    walls = await all_components(client, tokens, model_id, ifc_class="IfcWall")
    assert {w["ifc_class"] for w in walls} == {"IfcWallStandardCase", "IfcWall"} & set(summary["counts"])
    assert len(walls) == summary["counts"].get("IfcWall", 0) + summary["counts"]["IfcWallStandardCase"]
    level1_doors = await all_components(client, tokens, model_id, ifc_class="IfcDoor", storey="Level 1")
    every_door = await all_components(client, tokens, model_id, ifc_class="IfcDoor")
    assert 0 < len(level1_doors) < len(every_door) == summary["components"]["IfcDoor"]
    assert {d["storey"] for d in level1_doors} == {"Level 1"}
    one = every_door[3]
    found = await all_components(client, tokens, model_id, q=one["guid"][2:12].lower())
    assert one["id"] in [c["id"] for c in found]
    unknown = await client.get(
        f"/api/v1/bim/{model_id}/components", params={"ifc_class": "IfcUnicorn"}, headers=tokens.header("viewer")
    )
    assert unknown.status_code == 422 and unknown.json()["errors"][0]["loc"] == ["query", "ifc_class"]


async def test_maps_are_ros_maps_in_the_building_frame(app, client, tokens, tmp_path, settings) -> None:
    model = await imported(app, client, tokens, SAMPLE_FLAT)
    model_id = model["id"]
    url, viewer = f"/api/v1/bim/{model_id}/maps/Flat", tokens.header("viewer")
    files = {}
    for fmt in ("yaml", "pgm", "png"):
        response = await client.get(url, params={"format": fmt, "resolution": 0.05}, headers=viewer)
        assert response.status_code == 200, response.text
        name = response.headers["content-disposition"].split("filename=")[1].strip('"')
        files[fmt] = tmp_path / name
        files[fmt].write_bytes(response.content)
    assert files["pgm"].read_bytes().startswith(b"P5")
    assert files["yaml"].read_text().splitlines()[0] == f"image: {files['pgm'].name}"
    # Stored under the map rule's version: a map rendered under an older rule is never served again.
    stored = settings.data_dir / "bim" / model["sha256"] / f"maps-v{MAP_VERSION}"
    assert sorted(p.name for p in stored.iterdir()) == sorted(f.name for f in files.values())
    grid = read_ros_map(files["yaml"])
    assert grid.resolution_m == pytest.approx(0.05)
    png = cv2.imdecode(np.frombuffer(files["png"].read_bytes(), np.uint8), cv2.IMREAD_GRAYSCALE)
    assert png.shape == grid.shape
    # The flat's outline is 10 x 8 m of outer walls: the map covers it, walls occupied, the rooms free.
    ox, oy = grid.origin_xy
    assert ox <= -0.15 and oy <= -0.15
    assert ox + grid.shape[1] * 0.05 >= 10.15 and oy + grid.shape[0] * 0.05 >= 8.15
    assert 0.02 < grid.occupied.mean() < 0.5
    doors_closed = await client.get(url, params={"format": "yaml", "doors": "closed"}, headers=viewer)
    assert "doors-closed" in doors_closed.headers["content-disposition"]
    storey_guid = (await client.get(f"/api/v1/bim/{model_id}", headers=viewer)).json()["summary"]["storeys"][0]["guid"]
    by_guid = await client.get(f"/api/v1/bim/{model_id}/maps/{storey_guid}", headers=viewer)
    assert by_guid.status_code == 200 and by_guid.content == files["png"].read_bytes()
    missing = await client.get(f"/api/v1/bim/{model_id}/maps/Attic", headers=viewer)
    assert missing.status_code == 404 and "'Flat'" in missing.json()["detail"]


async def test_scene_is_a_gltf_binary_of_the_building(app, client, tokens) -> None:
    model = await imported(app, client, tokens, SAMPLE_FLAT)
    response = await client.get(f"/api/v1/bim/{model['id']}/scene.glb", headers=tokens.header("viewer"))
    assert response.status_code == 200 and response.headers["content-type"] == "model/gltf-binary"
    scene = trimesh.load(io.BytesIO(response.content), file_type="glb")
    assert len(scene.geometry) > 0
    lo, hi = scene.bounds
    # glTF is y up: (x, z, -y) of the building frame. The flat's 10 x 8 m outline (outer walls' centre lines,
    # 0.3 m thick) stands from its slab under the 3 m storey to the walls' tops at 5.7 m.
    assert (lo[1], hi[1]) == pytest.approx((2.8, 5.7), abs=0.01)
    assert (lo[0], hi[0], -hi[2], -lo[2]) == pytest.approx((-0.15, 10.15, -0.15, 8.15), abs=0.01)


async def test_checklists_by_guid_json_and_csv(app, client, tokens) -> None:
    model_id = (await imported(app, client, tokens, SAMPLE_FLAT))["id"]
    doors = await all_components(client, tokens, model_id, ifc_class="IfcDoor")
    switches = await all_components(client, tokens, model_id, ifc_class="IfcSwitchingDevice")
    supervisor, site = tokens.header("supervisor"), tokens.site_id
    body = {
        "bim_model_id": model_id,
        "name": "doors and a switch",
        "items": [{"guid": doors[0]["guid"]}, {"guid": switches[0]["guid"], "inspect_for": ["installation", "ppe"]}],
    }
    created = await client.post(f"/api/v1/sites/{site}/checklists", json=body, headers=supervisor)
    assert created.status_code == 201, created.text
    items = created.json()["items"]
    assert [(i["guid"], i["ifc_class"], i["inspect_for"]) for i in items] == [
        (doors[0]["guid"], "IfcDoor", ["installation"]),
        (switches[0]["guid"], "IfcSwitchingDevice", ["installation", "ppe"]),
    ]
    assert items[0]["component_id"] == doors[0]["id"]

    listed = json.dumps([d["guid"] for d in doors]).encode()
    from_json = await client.post(
        f"/api/v1/sites/{site}/checklists/file",
        files={"file": ("doors.json", listed, "application/json")},
        data={"bim_model_id": str(model_id)},
        headers=supervisor,
    )
    assert from_json.status_code == 201, from_json.text
    assert from_json.json()["name"] == "doors.json" and [i["guid"] for i in from_json.json()["items"]] == [
        d["guid"] for d in doors
    ]
    table = io.StringIO()
    writer = csv.writer(table)
    writer.writerow(["GUID", "inspect_for"])
    writer.writerow([switches[1]["guid"], "materials;wall_defects"])
    writer.writerow([doors[1]["guid"], ""])
    from_csv = await client.post(
        f"/api/v1/sites/{site}/checklists/file",
        files={"file": ("export.csv", table.getvalue().encode(), "text/csv")},
        data={"bim_model_id": str(model_id), "name": "from the BIM tool"},
        headers=supervisor,
    )
    assert from_csv.status_code == 201, from_csv.text
    assert [(i["guid"], i["inspect_for"]) for i in from_csv.json()["items"]] == [
        (switches[1]["guid"], ["materials", "wall_defects"]),
        (doors[1]["guid"], ["installation"]),
    ]

    viewer = tokens.header("viewer")
    summaries = (await client.get(f"/api/v1/sites/{site}/checklists", headers=viewer)).json()
    assert [c["name"] for c in summaries] == ["doors and a switch", "doors.json", "from the BIM tool"]
    read = (await client.get(f"/api/v1/checklists/{created.json()['id']}", headers=viewer)).json()
    assert read == created.json()


async def test_checklist_refusals_name_the_item(app, client, tokens) -> None:
    shared_data(OPEN_HOUSE, "the IfcOpenHouse model")
    model_id = (await imported(app, client, tokens, OPEN_HOUSE))["id"]
    door = (await all_components(client, tokens, model_id, ifc_class="IfcDoor"))[0]["guid"]
    supervisor, url = tokens.header("supervisor"), f"/api/v1/sites/{tokens.site_id}/checklists"
    items = [{"guid": door}, {"guid": "0NoSuchGuid0000000000a"}]
    bad = await client.post(url, json={"bim_model_id": model_id, "name": "x", "items": items}, headers=supervisor)
    assert bad.status_code == 422 and bad.headers["content-type"] == "application/problem+json"
    assert [e["loc"] for e in bad.json()["errors"]] == [["body", "items", 1, "guid"]]
    assert "0NoSuchGuid0000000000a" in bad.json()["errors"][0]["msg"]
    twice = await client.post(
        url, json={"bim_model_id": model_id, "name": "x", "items": [{"guid": door}] * 2}, headers=supervisor
    )
    assert twice.status_code == 422 and twice.json()["errors"][0]["loc"] == ["body", "items", 1, "guid"]
    task = await client.post(
        url,
        json={"bim_model_id": model_id, "name": "x", "items": [{"guid": door, "inspect_for": ["painting"]}]},
        headers=supervisor,
    )
    assert task.status_code == 422 and task.json()["errors"][0]["loc"][:4] == ["body", "items", 0, "inspect_for"]
    other = await client.post(
        url, json={"bim_model_id": model_id + 99, "name": "x", "items": [{"guid": door}]}, headers=supervisor
    )
    assert other.status_code == 422 and other.json()["errors"][0]["loc"] == ["body", "bim_model_id"]
    csv_bad = await client.post(
        f"{url}/file",
        files={"file": ("x.csv", f"{door}\nnot-a-guid\n".encode(), "text/csv")},
        data={"bim_model_id": str(model_id)},
        headers=supervisor,
    )
    assert csv_bad.status_code == 422 and csv_bad.json()["errors"][0]["loc"] == ["body", "file", "items", 1, "guid"]
    json_bad = await client.post(
        f"{url}/file",
        files={"file": ("x.json", b'{"items": [{"guid": 5}]}', "application/json")},
        data={"bim_model_id": str(model_id)},
        headers=supervisor,
    )
    assert json_bad.status_code == 422 and json_bad.json()["errors"][0]["loc"][:5] == [
        "body",
        "file",
        "items",
        0,
        "guid",
    ]
    listed = (await client.get(f"/api/v1/sites/{tokens.site_id}/checklists", headers=supervisor)).json()
    assert listed == []


async def test_empty_or_non_ifc_upload_is_refused_at_the_field(app, client, tokens, settings) -> None:
    for content in (b"", b"\x89PNG\r\n\x1a\n not a model"):
        files = {"file": ("x.ifc", content, "application/octet-stream")}
        response = await client.post(f"/api/v1/sites/{tokens.site_id}/bim", files=files, headers=tokens.header("admin"))
        assert response.status_code == 422 and response.headers["content-type"] == "application/problem+json"
        assert response.json()["errors"][0]["loc"] == ["body", "file"]
    missing = await client.post(f"/api/v1/sites/{tokens.site_id}/bim", headers=tokens.header("admin"))
    assert missing.status_code == 422
    nowhere = await upload(client, tokens, SAMPLE_FLAT, site_id=999)
    assert nowhere.status_code == 404
    assert [p for p in (settings.data_dir / "bim").rglob("*") if p.is_file()] == []  # nothing half-written
    assert (await client.get(f"/api/v1/sites/{tokens.site_id}/bim", headers=tokens.header("admin"))).json() == []


async def test_garbage_ifc_fails_cleanly_and_a_retry_imports_after_a_fix(
    app, client, tokens, tmp_path, monkeypatch
) -> None:
    garbage = tmp_path / "garbage.ifc"
    garbage.write_bytes(b"ISO-10303-21;\nHEADER;\nthis is no model at all\n")
    model_id = (await upload(client, tokens, garbage)).json()["id"]
    assert await run_jobs(app) == 1
    model = (await client.get(f"/api/v1/bim/{model_id}", headers=tokens.header("viewer"))).json()
    assert model["status"] == "failed" and "IFC" in model["error"] and model["summary"] == {}
    assert await component_rows(app, model_id) == 0
    not_yet = await client.get(f"/api/v1/bim/{model_id}/components", headers=tokens.header("viewer"))
    assert not_yet.status_code == 409
    checklist = {"bim_model_id": model_id, "name": "too early", "items": [{"guid": "0NoSuchGuid0000000000a"}]}
    refused = await client.post(
        f"/api/v1/sites/{tokens.site_id}/checklists", json=checklist, headers=tokens.header("supervisor")
    )
    assert refused.status_code == 409 and "not imported" in refused.json()["detail"]

    # A good file whose first import fails (a worker out of memory), retried once that is fixed.
    good = (await upload(client, tokens, shared_data(OPEN_HOUSE, "the IfcOpenHouse model"))).json()

    def out_of_memory(path, progress):
        progress(3, 10)
        raise MemoryError("no memory left for the geometry")

    with monkeypatch.context() as patched:
        patched.setattr(bim_jobs, "read_ifc", out_of_memory)
        assert await run_jobs(app) == 1
    failed = (await client.get(f"/api/v1/bim/{good['id']}", headers=tokens.header("viewer"))).json()
    assert failed["status"] == "failed" and "MemoryError" in failed["error"] and failed["progress"] < 1.0
    assert await component_rows(app, good["id"]) == 0 and failed["imported_at"] is None
    assert (await client.post(f"/api/v1/bim/{good['id']}/import", headers=tokens.header("viewer"))).status_code == 403
    retried = await client.post(f"/api/v1/bim/{good['id']}/import", headers=tokens.header("supervisor"))
    assert retried.status_code == 202 and retried.json()["status"] == "queued"
    assert retried.json()["job_id"] != good["job_id"]
    again = await client.post(f"/api/v1/bim/{good['id']}/import", headers=tokens.header("supervisor"))
    assert again.status_code == 409
    assert await run_jobs(app) == 1
    done = (await client.get(f"/api/v1/bim/{good['id']}", headers=tokens.header("viewer"))).json()
    assert done["status"] == "imported" and await component_rows(app, good["id"]) == done["summary"]["elements"] > 0
    assert (
        await client.post(f"/api/v1/bim/{good['id']}/import", headers=tokens.header("supervisor"))
    ).status_code == 409


async def test_goal_points_for_a_checklist_frame_every_item(app, client, tokens) -> None:
    model_id = (await imported(app, client, tokens, SAMPLE_FLAT))["id"]
    components = [c for c in await all_components(client, tokens, model_id) if c["position"] is not None]
    body = {"bim_model_id": model_id, "name": "all of the flat", "items": [{"guid": c["guid"]} for c in components]}
    checklist = await client.post(
        f"/api/v1/sites/{tokens.site_id}/checklists", json=body, headers=tokens.header("supervisor")
    )
    camera = json.loads((EXAMPLES / "camera.json").read_text())
    url, viewer = f"/api/v1/bim/{model_id}/goals", tokens.header("viewer")
    request = {"checklist_id": checklist.json()["id"], "camera": camera, "travel": "straight"}
    response = await client.post(url, json=request, headers=viewer)
    assert response.status_code == 200, response.text
    plan = response.json()
    assert plan["storey"] == "Flat" and len(plan["start_xy_m"]) == 2
    served = [guid for goal in plan["goals"] for guid in goal["items"]]
    assert sorted(served + [u["guid"] for u in plan["unreachable"]]) == sorted(c["guid"] for c in components)
    assert len(served) >= len(components) - 2
    detector_min_px = 64 * max(camera["width"], camera["height"]) / 416  # the detector's 64 px at its 416 px input
    for goal in plan["goals"]:
        assert all(goal["coverage"][guid] >= 0.95 for guid in goal["items"])
    assert plan["travel_m"] > 0 and plan["paper_goals"]
    # Without the detector's size preference goals are shared: the switches ride along on their doors' goals.
    unsized = {**request, "camera": {**camera, "detector_min_input_px": 0}}
    shared = (await client.post(url, json=unsized, headers=viewer)).json()
    assert sum(len(g["items"]) for g in shared["goals"]) == len(served) and len(shared["goals"]) < len(served)
    heights = [{guid: g["height_px"][guid] for g in p["goals"] for guid in g["items"]} for p in (plan, shared)]
    assert all(heights[0][guid] >= heights[1][guid] for guid in served)
    # The three switches get their own goals (249 px tall, 31.5 px from their doors'); no pose shows the three
    # low outlets so tall (42 px).
    assert [sum(h < detector_min_px for h in sized.values()) for sized in heights] == [3, 6]

    bad_camera = await client.post(url, json={**request, "camera": {**camera, "K": [[0, 0, 0]]}}, headers=viewer)
    assert bad_camera.status_code == 422 and bad_camera.json()["errors"][0]["loc"] == ["body", "camera", "K"]
    unknown = await client.post(
        url, json={"items": [served[0], "0NoSuchGuid0000000000a"], "camera": camera}, headers=viewer
    )
    assert unknown.status_code == 422 and unknown.json()["errors"][0]["loc"] == ["body", "items", 1]
    both = await client.post(url, json={**request, "items": [served[0]]}, headers=viewer)
    assert both.status_code == 422 and both.json()["errors"][0]["loc"] == ["body", "checklist_id"]


async def test_an_import_whose_worker_died_for_good_is_failed_and_retried(app, client, tokens) -> None:
    model = (await upload(client, tokens, SAMPLE_FLAT)).json()
    async with app.state.sessionmaker() as session:
        job = await claim_next(session, "a worker about to be killed")
        job.attempts, job.heartbeat_at = MAX_ATTEMPTS, utcnow() - timedelta(seconds=10 * STALE_AFTER_S)
        await session.commit()
    stuck = (await client.get(f"/api/v1/bim/{model['id']}", headers=tokens.header("viewer"))).json()
    assert stuck["status"] == "failed" and f"{MAX_ATTEMPTS} attempts" in stuck["error"]
    retried = await client.post(f"/api/v1/bim/{model['id']}/import", headers=tokens.header("supervisor"))
    assert retried.status_code == 202 and retried.json()["job_id"] != model["job_id"]
    assert await run_jobs(app) == 1
    done = (await client.get(f"/api/v1/bim/{model['id']}", headers=tokens.header("viewer"))).json()
    assert done["status"] == "imported"
