"""Serves the site dashboard (``web/``: a page, its ES modules and style sheet, no build step) and the Scout's
default camera it plans goal points with; the page calls the same REST API with the viewer's token."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fastapi import APIRouter
from fastapi.responses import FileResponse

from app.bim.goals import SCOUT_CAMERA_FORWARD_M, SCOUT_CAMERA_HEIGHT_M

ROOT = Path(__file__).resolve().parents[2]
WEB_DIR = ROOT / "web"
SCOUT_CAMERA = ROOT / "examples" / "camera.json"  # the Scout's PTZ camera (camera JSON of CONVENTIONS.md)

# URL path -> (file, media type); ES modules need a JavaScript media type, whatever the host's mimetypes say.
DASHBOARD_FILES: dict[str, tuple[Path, str]] = {
    "/": (WEB_DIR / "index.html", "text/html"),
    **{f"/{name}": (WEB_DIR / name, "text/javascript") for name in ("api.js", "app.js", "bim.js", "map.js")},
    "/style.css": (WEB_DIR / "style.css", "text/css"),
}

router = APIRouter(tags=["dashboard"])


def _add_file_route(url: str, path: Path, media_type: str) -> None:
    async def dashboard_file() -> FileResponse:
        return FileResponse(path, media_type=media_type, headers={"Cache-Control": "no-cache"})

    router.add_api_route(url, dashboard_file, methods=["GET"], include_in_schema=False)


for url, (path, media_type) in DASHBOARD_FILES.items():
    _add_file_route(url, path, media_type)


@router.get("/scout-camera.json", include_in_schema=False)
async def scout_camera() -> dict[str, Any]:
    """The Scout's camera with where it sits on the robot (``ViewingCamera``'s ``height_m`` and ``forward_m``):
    what the dashboard plans goal points with and draws viewing cones from."""
    camera = json.loads(SCOUT_CAMERA.read_text())
    return {**camera, "height_m": SCOUT_CAMERA_HEIGHT_M, "forward_m": SCOUT_CAMERA_FORWARD_M}
