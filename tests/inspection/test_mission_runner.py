"""The mission runner on the imported sample flat: the simulated site with 30 % of its components missing and
three thermostats, the Scout set at each goal (the gateway does not yet drive the flat), the simulated
detector. Every item's status right against the site's truth, the report in every format (the BCF validated
against the buildingSMART schemas), item_status events heard live, pause and abort, a restart resuming."""

from __future__ import annotations

import asyncio
import dataclasses
import io
import zipfile

import pytest

from app.detection.detector import Box
from app.inspection.models import InspectionMission
from app.inspection.stabilise import DetectedFrame
from sim.bim_world import bim_world, site_truth
from sim.inspection_data import scout_camera
from sim.inspection_mission import SimulatedDetector, SimulatedInspectionSite
from tests.inspection.missions import create_mission, heard_events, sample_checklist
from tests.inspection.test_bcf import schema_name, schemas  # noqa: F401  (the module's schema fixture)
from workers.achiever import RunLease
from workers.mission import MissionDriver, claim_mission

pytestmark = pytest.mark.slow


def truth_of(building, storey, mission_id):
    return site_truth(building, storey, missing_share=0.3, distractors=3, obstacles=0, seed=mission_id)


def placed_site(building, storey, start, mission_id):
    world = bim_world(building, storey, truth_of(building, storey, mission_id))
    return SimulatedInspectionSite(world, start, scout_camera(1.0), SimulatedDetector(), mission_id, "placed")


async def _claimed(app) -> tuple[int, RunLease]:
    lease = RunLease(RunLease.new_driver())
    mission_id = await claim_mission(app.state.sessionmaker, lease)
    assert mission_id is not None
    return mission_id, lease


async def test_a_mission_on_the_sample_flat_finds_every_status_and_reports_it(app, client, tokens, schemas):  # noqa: F811
    checklist_id, guids = await sample_checklist(app, client, tokens)
    mission = await create_mission(client, tokens, checklist_id)
    async with heard_events(app) as heard:
        mission_id, lease = await _claimed(app)
        assert await MissionDriver(app.state.ctx, mission_id, placed_site, lease).drive() == "completed"
    viewer = tokens.header("viewer")
    done = (await client.get(f"/api/v1/missions/{mission_id}", headers=viewer)).json()
    assert done["status"] == "completed" and done["goals_done"] == done["goal_count"] > 0
    from app.bim.ifc import read_ifc
    from tests.bim.test_api import SAMPLE_FLAT

    truth = truth_of(read_ifc(SAMPLE_FLAT), "Flat", mission_id)
    expected = {g: "installed" if truth.installed[g] else "not_installed" for g in guids}
    assert {i["guid"]: i["status"] for i in done["items"]} == expected
    assert sum(s == "not_installed" for s in expected.values()) == 4  # 30 % of 14

    statuses = {e["guid"]: e["status"] for e in heard if e["type"] == "item_status"}
    assert statuses == expected
    changes = [e["change"] for e in heard if e["type"] == "mission_progress"]
    assert changes[:2] == ["planned", "started"] and changes[-1] == "completed"

    report = await client.get(f"/api/v1/missions/{mission['id']}/report", headers=viewer)
    assert report.status_code == 200 and report.headers["content-type"] == "application/json"
    body = report.json()
    assert [i["guid"] for i in body["items"]] == guids and body["robot_name"] == "robot-1"
    assert all(i["evidence"]["frame_jpeg"] for i in body["items"])
    csv = await client.get(f"/api/v1/missions/{mission_id}/report", params={"format": "csv"}, headers=viewer)
    assert csv.headers["content-type"].startswith("text/csv") and csv.text.count("\r\n") >= 1 + len(guids)
    html = await client.get(f"/api/v1/missions/{mission_id}/report", params={"format": "html"}, headers=viewer)
    assert html.headers["content-type"].startswith("text/html") and "<html" in html.text
    bcf = await client.get(f"/api/v1/missions/{mission_id}/report", params={"format": "bcf"}, headers=viewer)
    assert bcf.headers["content-type"] == "application/octet-stream"
    bcfzip = zipfile.ZipFile(io.BytesIO(bcf.content))
    markups = [p for p in bcfzip.namelist() if p.endswith("markup.bcf")]
    assert len(markups) == 4  # a topic per missing item
    for path in bcfzip.namelist():
        if not path.endswith(".png"):
            schemas[schema_name(path)].validate(bcfzip.read(path))


async def test_a_paused_mission_waits_and_an_aborted_one_stops(app, client, tokens):
    checklist_id, _ = await sample_checklist(app, client, tokens)
    await create_mission(client, tokens, checklist_id)
    ctx = app.state.ctx
    mission_id, lease = await _claimed(app)
    async with app.state.sessionmaker() as session:  # paused before the runner starts it
        mission = await session.get(InspectionMission, mission_id)
        mission.status = "paused"
        await session.commit()
    driver = MissionDriver(ctx, mission_id, placed_site, lease, poll_s=0.01)
    task = asyncio.create_task(driver.drive())
    await asyncio.sleep(3.0)  # planned, then held before its first goal
    assert not task.done()
    supervisor = tokens.header("supervisor")
    assert (await client.post(f"/api/v1/missions/{mission_id}/abort", headers=supervisor)).status_code == 200
    assert await asyncio.wait_for(task, 10) == "aborted"
    state = (await client.get(f"/api/v1/missions/{mission_id}", headers=supervisor)).json()
    assert state["goals_done"] == 0 and state["goal_count"] > 2 and state["report_id"] is None


async def test_a_restarted_runner_resumes_at_the_first_goal_not_done(app, client, tokens):
    checklist_id, guids = await sample_checklist(app, client, tokens)
    await create_mission(client, tokens, checklist_id)
    ctx = app.state.ctx
    mission_id, lease = await _claimed(app)

    def dying_site(*args):  # the runner's process dies during its third goal
        site = placed_site(*args)
        take_window, windows = site.take_window, []

        def take(count, look_at=()):
            windows.append(count)
            if len(windows) == 3:
                raise SystemExit("the runner died")
            return take_window(count, look_at)

        site.take_window = take
        return site

    with pytest.raises(SystemExit):
        await MissionDriver(ctx, mission_id, dying_site, lease).drive()
    supervisor = tokens.header("supervisor")
    state = (await client.get(f"/api/v1/missions/{mission_id}", headers=supervisor)).json()
    assert state["status"] == "running" and state["goals_done"] == 2
    decided = [i["status"] for i in state["items"] if i["status"] != "pending"]
    assert 2 <= len(decided) < len(guids)

    async with app.state.sessionmaker() as session:  # its heartbeat goes stale: another runner takes over
        mission = await session.get(InspectionMission, mission_id)
        mission.heartbeat_at = None
        await session.commit()
    taken, lease = await _claimed(app)
    assert taken == mission_id
    poses = []

    def counting_site(*args):
        site = placed_site(*args)
        drive_to = site.drive_to
        site.drive_to = lambda pose: poses.append(tuple(pose)) or drive_to(pose)
        return site

    assert await MissionDriver(ctx, mission_id, counting_site, lease).drive() == "completed"
    async with app.state.sessionmaker() as session:
        goals = (await session.get(InspectionMission, mission_id)).goal_plan["goals"]
    assert poses[0] == pytest.approx(tuple(goals[2]["pose"]))  # goals 0 and 1 are not driven again
    state = (await client.get(f"/api/v1/missions/{mission_id}", headers=supervisor)).json()
    assert state["goals_done"] == len(goals) and state["report_id"] is not None
    assert "pending" not in {i["status"] for i in state["items"]}


class _SiteWithTaskModels(SimulatedInspectionSite):
    """The placed site, whose wall-defect and PPE models see a crack and a worker without a helmet in every
    frame (the simulated site draws neither: the boxes stand for those models' output)."""

    def take_window(self, count, look_at=()):
        window = super().take_window(count, look_at)
        crack = [Box("crack", 0.8, (600.0, 500.0, 700.0, 512.0))]
        worker = [Box("no_helmet", 0.9, (300.0, 200.0, 360.0, 260.0)), Box("wear", 0.85, (280.0, 262.0, 380.0, 420.0))]
        seen = {"wall_defects": crack, "ppe": worker}
        frames = {task: [DetectedFrame(f.frame_seq, boxes) for f in window.frames] for task, boxes in seen.items()}
        return dataclasses.replace(window, task_frames=frames)


async def test_a_mission_reports_defects_and_ppe_when_its_checklist_asks(app, client, tokens):
    def site(building, storey, start, mission_id):
        world = bim_world(building, storey, truth_of(building, storey, mission_id))
        return _SiteWithTaskModels(world, start, scout_camera(1.0), SimulatedDetector(), mission_id, "placed")

    tasks = ["installation", "wall_defects", "ppe"]
    checklist_id, _ = await sample_checklist(app, client, tokens, count=2, tasks=tasks)
    await create_mission(client, tokens, checklist_id)
    mission_id, lease = await _claimed(app)
    assert await MissionDriver(app.state.ctx, mission_id, site, lease).drive() == "completed"
    report = (await client.get(f"/api/v1/missions/{mission_id}/report", headers=tokens.header("viewer"))).json()
    assert report["defects"] and {d["class_name"] for d in report["defects"]} == {"crack"}
    assert all(d["position_building_m"] and d["sightings"] >= 1 for d in report["defects"])
    assert report["workers"] and {(w["helmet"], w["vest"]) for w in report["workers"]} == {(False, True)}
    assert [w["person"] for w in report["workers"]] == list(range(1, len(report["workers"]) + 1))
    assert report["materials"] == []
