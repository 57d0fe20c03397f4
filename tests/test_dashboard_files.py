"""The dashboard's files as the service serves them: the page's modules, three.js at its stable /vendor/ URL
exactly as package-lock.json pins it (never a CDN), and the actions runs and missions allow per status."""

from __future__ import annotations

import json
import re

from app.assembly.runs import TRANSITIONS as RUN_TRANSITIONS
from app.core.dashboard import ROOT, THREE_BUILD
from app.inspection.missions import TRANSITIONS as MISSION_TRANSITIONS


async def test_three_js_is_served_at_its_stable_url_as_the_lock_file_pins_it(client):
    pinned = json.loads((ROOT / "package-lock.json").read_text())["packages"]["node_modules/three"]["version"]
    module = await client.get("/vendor/three.module.js")
    core = await client.get("/vendor/three.core.js")
    assert module.status_code == core.status_code == 200
    assert module.headers["content-type"].startswith("text/javascript")
    assert module.content == (THREE_BUILD / "three.module.js").read_bytes()
    assert set(re.findall(rb"from '([^']+)'", module.content)) == {b"./three.core.js"}  # beside it, nothing else
    assert re.search(rb"REVISION = '(\d+)'", core.content).group(1).decode() == pinned.split(".")[1]


async def test_every_page_module_is_served_as_javascript_and_imports_only_the_service(client):
    for path in sorted((ROOT / "web").glob("*.js")):
        served = await client.get(f"/{path.name}")
        assert served.status_code == 200 and served.headers["content-type"].startswith("text/javascript")
        imports = re.findall(r"""(?:from |import\()\s*["']([^"']+)["']""", served.text)
        assert all(i.startswith(("./", "/vendor/")) for i in imports), (path.name, imports)


async def test_the_actions_offered_are_the_domains_transitions(client):
    actions = (await client.get("/dashboard-actions.json")).json()
    assert actions["runs"] == {a: sorted(allowed) for a, (allowed, _) in RUN_TRANSITIONS.items()}
    assert actions["missions"] == {a: sorted(allowed) for a, (allowed, _) in MISSION_TRANSITIONS.items()}
    assert actions["runs"]["resume"] == ["paused"]
