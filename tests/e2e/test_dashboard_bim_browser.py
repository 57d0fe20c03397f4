"""The dashboard's BIM panels in headless chromium, against the service over real HTTP with the jobs worker
importing: a supervisor uploads the sample flat and duplex and sees their components, filters them by class,
picks three doors into a checklist the API then holds, and sees the goal points the API plans for them drawn
on the storey's map; a viewer sees the same and finds no control that changes anything. Every request stays
on loopback, the console stays clean, and screenshots (and the page's load times) are kept as artefacts
under ``$INSITU_ARTEFACTS_DIR`` (default: the system's tmp dir) in ``insitu-dashboard/<test>/``."""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from app.auth.service import create_token
from app.core.context import ServiceContext
from app.core.server_thread import ServerThread
from app.core.settings import Settings
from app.main import create_app
from app.streaming.frame_bus import create_frame_bus
from sim.robot_client import RobotClient
from tests.bim.test_api import DUPLEX, SAMPLE_FLAT
from tests.conftest import shared_data, site_with_robots
from tests.e2e.conftest import Watched, log_in, usable_ms
from workers import load_worker

pytestmark = pytest.mark.browser  # a skip without chromium, a failure under INSITU_REQUIRE_SERVICES=1
GOAL_RGB, ROBOT_RGB, PENDING_RGB = (230, 0, 126), (31, 95, 209), (140, 140, 140)  # web/map.js colours
IMPORT_TIMEOUT_MS = 300_000


@dataclass
class Service:
    url: str
    site_id: int
    tokens: dict[str, str]

    def api(self, method: str, path: str, role: str = "supervisor", **kwargs) -> httpx.Response:
        headers = {"Authorization": f"Bearer {self.tokens[role]}"}
        return httpx.request(method, self.url + path, headers=headers, timeout=120, **kwargs)


async def _seed(settings: Settings) -> tuple[int, dict[str, str]]:
    ctx = ServiceContext.open(settings, create_frame_bus)
    try:
        async with ctx.sessionmaker() as session:
            site, (scout,) = await site_with_robots(session, "scout", site_name="browser site")
            tokens = {role: (await create_token(session, role, name=role))[0] for role in ("supervisor", "viewer")}
            tokens["robot"], _ = await create_token(session, "robot", robot_id=scout.id, name="scout")
            await session.commit()
            return site.id, tokens
    finally:
        await ctx.close()


class JobsWorker(threading.Thread):
    """``insitu worker jobs`` beside the API (its own loop and context on the same database and data dir)."""

    def __init__(self, settings: Settings) -> None:
        super().__init__(name="jobs-worker", daemon=True)
        self.settings, self.loop, self.task = settings, asyncio.new_event_loop(), None

    def run(self) -> None:
        ctx = ServiceContext.open(self.settings, create_frame_bus)
        self.task = self.loop.create_task(load_worker("jobs")(ctx))
        try:
            self.loop.run_until_complete(asyncio.gather(self.task, return_exceptions=True))
            self.loop.run_until_complete(ctx.close())
        finally:
            self.loop.close()

    def stop(self) -> None:
        self.loop.call_soon_threadsafe(lambda: self.task and self.task.cancel())
        self.join(10)


@pytest.fixture
def settings(settings: Settings) -> Settings:
    return settings.model_copy(update={"job_stale_after_s": 0.4})  # import progress written every 0.1 s


@pytest.fixture
def seeded(settings: Settings) -> tuple[int, dict[str, str]]:
    """A site, and a supervisor's and a viewer's token (before the browser's loop runs in this thread)."""
    return asyncio.run(_seed(settings))


@pytest.fixture
def service(settings: Settings, seeded: tuple[int, dict[str, str]]) -> Iterator[Service]:
    site_id, tokens = seeded
    worker = JobsWorker(settings)
    worker.start()
    try:
        with ServerThread(create_app(settings)) as server:
            yield Service(server.url, site_id, tokens)
    finally:
        worker.stop()


def upload(page, path: Path) -> list[float]:
    """Upload ``path`` through the page and wait for its components; the import progress the page showed."""
    page.set_input_files("#ifc-file", str(path))
    page.click("#upload")
    seen: list[float] = []
    deadline = time.monotonic() + IMPORT_TIMEOUT_MS / 1000
    imported = f"{path.name}: imported"
    while not (page.text_content("#import-status") or "").startswith(imported) and time.monotonic() < deadline:
        if page.is_visible("#import-progress"):
            seen.append(float(page.eval_on_selector("#import-progress", "bar => bar.value")))
        page.wait_for_timeout(50)
    page.wait_for_selector(f"#components-panel[data-model-file='{path.name}']")
    assert page.text_content("#model-name") == f"of {path.name}"
    return seen


def shown_total(page) -> int:
    return int(page.get_attribute("#components-panel", "data-total"))


def model_id(page) -> int:
    return int(page.get_attribute("#components-panel", "data-model-id"))


def drive_scout(service: Service, x_m: float, y_m: float, yaw_rad: float) -> None:
    """The Scout's stream tells its pose once (telemetry with odometry), from a thread of its own: this one
    runs the browser's loop."""

    async def tell() -> None:
        robot_id = service.api("GET", "/api/v1/robots").json()[0]["id"]
        camera = service.api("GET", "/scout-camera.json").json()
        camera = {key: camera[key] for key in ("K", "dist", "width", "height")}
        client = await RobotClient(service.url, robot_id, service.tokens["robot"], camera=camera).start()
        try:
            await client.send_telemetry({"x_m": x_m, "y_m": y_m, "yaw_rad": yaw_rad}, battery_pct=80.0)
            await asyncio.sleep(0.5)
        finally:
            await client.close()

    thread = threading.Thread(target=asyncio.run, args=(tell(),))
    thread.start()
    thread.join(30)


def canvas_pixels(page, points: list[list[int]]) -> list[list[int]]:
    return page.evaluate(
        """points => { const g = document.querySelector('#map').getContext('2d');
                       return points.map(([u, v]) => Array.from(g.getImageData(u, v, 1, 1).data.slice(0, 3))); }""",
        points,
    )


def test_a_supervisor_uploads_browses_picks_a_checklist_and_sees_its_goal_points(service, browser, artefacts):
    duplex = shared_data(DUPLEX, "the duplex model")
    watched = Watched()
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    watched.attach(page)
    started = time.perf_counter()
    page.goto(service.url + "/")
    load_s = time.perf_counter() - started
    first_usable_ms = usable_ms(page)
    navigation = page.evaluate("performance.getEntriesByType('navigation')[0].toJSON()")
    started = time.perf_counter()
    log_in(page, service.tokens["supervisor"], "supervisor")
    page.wait_for_selector("#sites tbody tr")
    logged_in_s = time.perf_counter() - started
    assert page.text_content("#role") == "supervisor"

    upload(page, SAMPLE_FLAT)
    flat = model_id(page)
    all_components = service.api("GET", f"/api/v1/bim/{flat}/components?limit=1").json()["total"]
    assert shown_total(page) == all_components
    assert page.locator("#components tbody tr").count() == min(25, all_components)

    doors = service.api("GET", f"/api/v1/bim/{flat}/components?ifc_class=IfcDoor&limit=1000").json()
    page.select_option("#ifc-class", "IfcDoor")
    page.wait_for_function(f"document.querySelector('#components-panel').dataset.total === '{doors['total']}'")
    classes = page.locator("#components tbody tr td:nth-child(2)").all_text_contents()
    assert doors["total"] >= 3 and classes == ["IfcDoor"] * doors["total"]

    rows = page.locator("#components tbody tr")
    picked = [rows.nth(i).get_attribute("data-guid") for i in range(3)]
    for i in range(3):
        rows.nth(i).locator("input[type=checkbox]").check()
    assert page.text_content("#picked-count") == "3 items picked"
    page.fill("#checklist-name", "doors from the dashboard")
    page.click("#save-checklist")
    page.wait_for_selector("#checklist-status[data-checklist-id]")
    checklist = service.api("GET", f"/api/v1/checklists/{page.get_attribute('#checklist-status', 'data-checklist-id')}")
    assert checklist.json()["name"] == "doors from the dashboard"
    assert [item["guid"] for item in checklist.json()["items"]] == picked

    page.click("#start-mission")  # the site's Scout inspects the checklist: pending until a runner takes it
    page.wait_for_selector("#missions tbody tr")
    (mission,) = service.api("GET", f"/api/v1/sites/{service.site_id}/missions").json()
    scout_id = int(page.eval_on_selector("#mission-robot", "select => select.value"))
    assert (mission["checklist_id"], mission["robot_id"]) == (checklist.json()["id"], scout_id)
    assert [i["guid"] for i in mission["items"]] == picked and mission["status"] == "pending"
    assert page.locator("#missions tbody tr td").all_text_contents()[2:5] == ["pending", "0 / ?", "3 pending"]
    page.click("#missions tbody tr button[data-action=pause]")
    page.wait_for_function("document.querySelector('#missions tbody tr td:nth-child(3)').textContent === 'paused'")
    assert service.api("GET", f"/api/v1/missions/{mission['id']}").json()["status"] == "paused"
    actions = page.locator("#missions tbody tr button").all_text_contents()
    assert actions == ["resume", "abort"]  # what a paused mission allows
    statuses = json.loads(page.get_attribute("#map", "data-status-pixels"))  # its items on the map, pending
    assert sorted(statuses) == sorted(picked) and {s for s, _, _ in statuses.values()} == {"pending"}
    for rgb in canvas_pixels(page, [[u, v] for _, u, v in statuses.values()]):
        assert all(abs(a - b) <= 8 for a, b in zip(rgb, PENDING_RGB, strict=True)), rgb

    page.click("#compute-goals")
    page.wait_for_function("!document.querySelector('#compute-goals').disabled", timeout=180_000)
    assert page.get_attribute("#map", "data-goals") != "0", page.text_content("#goals-status")
    camera = service.api("GET", "/scout-camera.json").json()
    plan = service.api("POST", f"/api/v1/bim/{flat}/goals", json={"items": picked, "camera": camera}).json()
    canvas = page.eval_on_selector("#map", "c => ({...c.dataset})")
    goal_pixels = json.loads(canvas["goalPixels"])
    assert int(canvas["goals"]) == len(plan["goals"]) == len(goal_pixels) == page.locator("#goals tbody tr").count()
    assert canvas["items"] == "3" and canvas["storey"] == plan["storey"]
    numbers = page.locator("#goals tbody tr td:first-child").all_text_contents()
    assert numbers == [str(i + 1) for i in range(len(plan["goals"]))]
    for rgb in canvas_pixels(page, goal_pixels):  # each goal's marker is drawn where the page says it is
        assert all(abs(a - b) <= 8 for a, b in zip(rgb, GOAL_RGB, strict=True)), rgb
    page.screenshot(path=artefacts / "sample-flat-goals.png", full_page=True)
    page.locator("#map").screenshot(path=artefacts / "sample-flat-map.png")

    progress = upload(page, duplex)
    duplex_id = model_id(page)
    assert duplex_id != flat
    assert shown_total(page) == service.api("GET", f"/api/v1/bim/{duplex_id}/components?limit=1").json()["total"]
    assert any(0 < p < 1 for p in progress), progress  # the import's progress was shown while it ran
    assert progress == sorted(progress)
    page.screenshot(path=artefacts / "duplex.png", full_page=True)

    page.set_viewport_size({"width": 820, "height": 1180})  # a tablet held upright
    page.wait_for_timeout(200)
    assert page.evaluate("document.documentElement.scrollWidth <= innerWidth")
    small = page.evaluate(
        """[...document.querySelectorAll('button, select, input:not([type=checkbox])')]
             .filter(c => c.offsetParent).map(c => [c.id, c.getBoundingClientRect().height])
             .filter(([, h]) => h < 44)"""
    )
    assert small == []
    page.screenshot(path=artefacts / "tablet.png", full_page=True)

    started = time.perf_counter()  # again, with the token kept for this tab: in at once, the newest model shown
    page.reload()
    reload_s = time.perf_counter() - started
    reload_usable_ms = usable_ms(page)
    page.wait_for_selector(f"#components-panel[data-model-file='{duplex.name}']")
    page.wait_for_function("document.querySelector('#map').dataset.storey")
    reload_with_data_s = time.perf_counter() - started
    page.close()

    assert watched.errors == []
    assert watched.urls and watched.off_loopback() == []
    timings = {
        "first_load_s": load_s,
        "first_load_event_ms": navigation["loadEventEnd"],
        "first_usable_ms": first_usable_ms,
        "reload_usable_ms": reload_usable_ms,
        "log_in_to_tables_s": logged_in_s,
        "reload_s": reload_s,
        "reload_to_components_and_map_s": reload_with_data_s,
    }
    (artefacts / "timings.json").write_text(json.dumps(timings, indent=2))
    print(f"dashboard artefacts in {artefacts}: {timings}")


def test_a_viewer_sees_the_components_and_no_control_that_changes_anything(service, browser, artefacts):
    with SAMPLE_FLAT.open("rb") as ifc:
        model = service.api("POST", f"/api/v1/sites/{service.site_id}/bim", files={"file": ifc}).json()
    deadline = time.monotonic() + IMPORT_TIMEOUT_MS / 1000
    while model["status"] != "imported" and time.monotonic() < deadline:
        time.sleep(0.2)
        model = service.api("GET", f"/api/v1/bim/{model['id']}", role="viewer").json()
    assert model["status"] == "imported", model["error"]
    watched = Watched()
    page = browser.new_page(viewport={"width": 1024, "height": 768})
    watched.attach(page)
    page.goto(service.url + "/")
    log_in(page, service.tokens["viewer"], "viewer")
    page.wait_for_selector("#components tbody tr")
    assert page.text_content("#role") == "viewer: read only"
    page.locator("#components tbody tr").first.locator("input[type=checkbox]").check()
    doors = service.api("GET", f"/api/v1/bim/{model['id']}/components?ifc_class=IfcDoor", role="viewer").json()
    x_m, y_m, _ = doors["items"][0]["position"]  # the Scout stands in a doorway of the storey shown
    drive_scout(service, x_m, y_m, 0.5)
    page.wait_for_function("document.querySelector('#map').dataset.robots === '1'")
    for rgb in canvas_pixels(page, json.loads(page.get_attribute("#map", "data-robot-pixels"))):
        assert all(abs(a - b) <= 8 for a, b in zip(rgb, ROBOT_RGB, strict=True)), rgb

    writing = page.evaluate(
        """[...document.querySelectorAll('button, input, select')]
             .filter(c => c.offsetParent && !c.disabled).map(c => c.id || c.getAttribute('aria-label'))"""
    )
    for control in ("upload", "ifc-file", "save-checklist", "checklist-name", "demo"):
        assert control not in writing
        assert page.locator(f"#{control}").is_hidden()
    assert {"compute-goals", "storey", "ifc-class", "q"} <= set(writing)  # reading and planning stay offered
    page.screenshot(path=artefacts / "viewer.png", full_page=True)
    page.close()
    assert watched.errors == []
    assert watched.off_loopback() == []


def test_the_page_says_when_the_api_is_offline_and_reconnects_by_itself(settings, seeded, browser):
    site_id, tokens = seeded
    watched = Watched()
    with ServerThread(create_app(settings)) as server:
        port, service = server.port, Service(server.url, site_id, tokens)
        page = browser.new_page()
        watched.attach(page)
        page.goto(server.url + "/")
        log_in(page, service.tokens["viewer"], "viewer")
    page.wait_for_function(
        "document.querySelector('#connection').textContent.startsWith('API offline: reconnecting in')"
    )
    offline = page.get_attribute("#connection", "data-state")
    with ServerThread(create_app(settings), port=port):  # the API restarts where it was
        page.wait_for_function("document.querySelector('#connection').dataset.state === 'online'", timeout=30_000)
        page.wait_for_selector("#sites tbody tr")
    page.close()
    assert offline == "offline"
    assert watched.off_loopback() == []
