"""Request body limits per route, answered with 413 before the body is read whole.

A route declares what it takes with ``openapi_extra={"x-body-limit": KIND}`` (``json``, the default,
``ifc``, ``image`` or ``frame``); the limit for each kind comes from the settings. The check looks at
``Content-Length`` first and then counts the bytes actually received, so a chunked upload cannot slip by.
"""

from __future__ import annotations

from starlette.responses import Response
from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.core.errors import problem_response
from app.core.settings import Settings


def too_large(limit_bytes: int) -> Response:
    return problem_response(
        413, "Content Too Large", f"request body larger than {limit_bytes} bytes", kind="content-too-large"
    )


def limit_kind(scope: Scope) -> str:
    """The body-limit kind the matching route declares (``json`` when none)."""
    for route in getattr(scope.get("app"), "routes", []):
        match, _ = route.matches(scope)
        if match is Match.FULL:
            extra = getattr(route, "openapi_extra", None) or {}
            return str(extra.get("x-body-limit", "json"))
    return "json"


class BodyLimitMiddleware:
    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.limits = {
            "json": settings.max_json_bytes,
            "ifc": settings.max_ifc_bytes,
            "image": settings.max_image_bytes,
            "frame": settings.max_frame_bytes,
        }

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS", "DELETE"):
            await self.app(scope, receive, send)
            return
        limit = self.limits[limit_kind(scope)]
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            await too_large(limit)(scope, receive, send)
            return
        received = 0
        answered = False

        async def counting_receive() -> Message:
            nonlocal received, answered
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit and not answered:
                    answered = True
                    await too_large(limit)(scope, receive, send)
                    return {"type": "http.disconnect"}
            return message

        async def guarded_send(message: Message) -> None:
            if not answered:  # once the 413 is out, what the app still says is dropped
                await send(message)

        await self.app(scope, counting_receive, guarded_send)
