"""The dashboard in headless chromium: "Build the demo wall" creates a run of the demo plan on the demo
arm, and the "Assembly runs" table shows it (status, steps done / total), and its progress, live."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from pathlib import Path

import httpx
import pytest
import uvicorn

from app.assembly.demo import Demo, seed_demo
from app.auth.service import create_token
from app.core.context import ServiceContext
from app.core.settings import Settings
from app.main import create_app
from app.streaming.frame_bus import create_frame_bus
from tests.conftest import require_service

pytestmark = pytest.mark.browser  # a skip without chromium, a failure under INSITU_REQUIRE_SERVICES=1
CHROMIUM = Path("/usr/bin/chromium")


async def seeded(settings: Settings) -> tuple[Demo, str]:
    ctx = ServiceContext.open(settings, create_frame_bus)
    try:
        demo = await seed_demo(ctx.sessionmaker)
        async with ctx.sessionmaker() as session:
            secret, _ = await create_token(session, "supervisor", name="browser test")
            await session.commit()
        return demo, secret
    finally:
        await ctx.close()


@pytest.fixture
def served(settings: Settings):
    """The app (no workers: the run stays pending) on a free port, over real HTTP."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20.0
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    assert server.started
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(10.0)


def test_the_demo_button_creates_a_run_that_the_runs_table_shows(settings, served):
    require_service(str(CHROMIUM), CHROMIUM.exists())
    try:
        from playwright import sync_api
    except ImportError:
        require_service("playwright", False)
    demo, token = asyncio.run(seeded(settings))
    with sync_api.sync_playwright() as playwright:
        try:
            browser = playwright.chromium.launch(
                executable_path=str(CHROMIUM), args=["--no-sandbox", "--disable-gpu", "--disable-background-networking"]
            )
        except sync_api.Error as failed:  # installed but does not start (a broken package, missing libraries)
            require_service(f"{CHROMIUM} ({failed.message.splitlines()[0]})", False)
        try:
            page = browser.new_page()
            page.goto(served + "/")
            page.fill("#token", token)
            page.click("#save")
            page.wait_for_selector("#robots tbody tr")
            assert page.locator("#runs tbody tr").count() == 0
            page.click("#demo")
            page.wait_for_selector("#runs tbody tr", timeout=10_000)
            started = page.text_content("#demo-status")
            cells = page.locator("#runs tbody tr").first.locator("td").all_text_contents()
            # Pausing it is told live (run_progress over the WebSocket): the row shows the blocks placed.
            paused = httpx.post(f"{served}/api/v1/runs/{cells[0]}/pause", headers={"Authorization": f"Bearer {token}"})
            page.wait_for_function("document.querySelector('#runs tbody tr td:nth-child(6)').textContent === '0'")
            page.wait_for_function("document.querySelector('#runs tbody tr td:nth-child(4)').textContent === 'paused'")
            live_cells = page.locator("#runs tbody tr").first.locator("td").all_text_contents()
        finally:
            browser.close()
    assert started == f"run {cells[0]} started"
    assert cells[1:] == [str(demo.plan_id), str(demo.robot_id), "pending", "0 / 216", "", "", ""]
    assert paused.status_code == 200
    assert live_cells[1:] == [str(demo.plan_id), str(demo.robot_id), "paused", "0 / 216", "0", "", ""]
