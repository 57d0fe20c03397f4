"""Live updates for dashboards: the board over REST (polled), and the same events over SSE and WebSocket.

Polls are answered from the API process's in-memory board (rendered once per change), never from the
database; subscriptions get the board first, then every event that matches their filter.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, WebSocket
from fastapi.responses import Response, StreamingResponse

from app.core.auth import READ, READ_ROLES, websocket_admit
from app.core.errors import Problem, invalid_field
from app.core.schemas import RowId
from app.live.board import matches
from app.live.service import LiveFeed
from app.live.topics import EVENT_TYPES

router = APIRouter(prefix="/api/v1/live", tags=["live"])

KEEPALIVE_S = 15.0
TypesQuery = Annotated[
    str | None, Query(max_length=200, description=f"comma-separated event types of {', '.join(EVENT_TYPES)}")
]
RobotQuery = Annotated[int | None, Query(description="only events about this robot")]


def _types(types: str | None) -> set[str] | None:
    if types is None:
        return None
    wanted = {t.strip() for t in types.split(",") if t.strip()}
    unknown = wanted - set(EVENT_TYPES)
    if unknown:
        raise invalid_field(f"unknown event types {sorted(unknown)}", "query", "types")
    return wanted


def _feed(request: Request | WebSocket) -> LiveFeed:
    return request.app.state.live


@router.get("", dependencies=[Depends(READ)], summary="The live board: every robot, run and checklist item")
async def live_board(request: Request) -> Response:
    return Response(_feed(request).snapshot_json(), media_type="application/json")


@router.get("/robots/{robot_id}", dependencies=[Depends(READ)], summary="Latest pose, tag poses, detections")
async def live_robot(robot_id: RowId, request: Request) -> dict[str, Any]:
    return _feed(request).board.robot(robot_id)


@router.get(
    "/events",
    dependencies=[Depends(READ)],
    summary="Server-sent events: the board, then every matching live event",
    response_class=StreamingResponse,
    responses={406: {"description": "The client does not accept text/event-stream"}},
)
async def live_events(request: Request, types: TypesQuery = None, robot_id: RobotQuery = None) -> StreamingResponse:
    """Streams only to a client that accepts ``text/event-stream`` (as EventSource does); else 406."""
    if "text/event-stream" not in request.headers.get("accept", ""):
        raise Problem(406, "Not Acceptable", "this route streams text/event-stream: send that Accept header")
    wanted = _types(types)
    feed = _feed(request)

    async def stream() -> AsyncIterator[str]:
        async with feed.events() as events:
            yield f"event: snapshot\ndata: {feed.snapshot_json().decode()}\n\n"
            iterator = aiter(events)
            while True:
                try:
                    event = await asyncio.wait_for(anext(iterator), KEEPALIVE_S)
                except TimeoutError:
                    yield ": keepalive\n\n"
                    continue
                if matches(event, wanted, robot_id):
                    yield f"event: {event['type']}\ndata: {json.dumps(event)}\n\n"

    return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-store"})


@router.websocket("/ws")
async def live_socket(websocket: WebSocket, types: str | None = None, robot_id: int | None = None) -> None:
    """The same events over a WebSocket (token in the Authorization header or ``?token=``)."""
    await websocket.accept()
    if await websocket_admit(websocket, *READ_ROLES) is None:
        return
    wanted = {t for t in (types or "").split(",") if t} or None
    feed = _feed(websocket)

    async def forward() -> None:
        async with feed.events() as events:
            await websocket.send_json({"type": "snapshot", "board": json.loads(feed.snapshot_json())})
            async for event in events:
                if matches(event, wanted, robot_id):
                    await websocket.send_json(event)

    async def until_closed() -> None:
        while (await websocket.receive())["type"] != "websocket.disconnect":
            pass

    tasks = [asyncio.create_task(forward()), asyncio.create_task(until_closed())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
