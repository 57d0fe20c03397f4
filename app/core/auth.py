"""FastAPI dependencies that authenticate the bearer token and enforce roles.

Anonymous calls get 401 (with ``WWW-Authenticate: Bearer``); a known token whose role may not call the
route gets 403; a robot token may touch only routes of its own robot (a ``robot_id`` path parameter).
WebSockets follow the same rule (:func:`refusal`), answered with an error message and close code 4401 or 4403.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Awaitable, Callable

from fastapi import Depends, Request, WebSocket
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from app.auth.service import Principal, Role, authenticate, hash_token
from app.core.errors import Problem

# Tokens recently found valid, by hash, so that a dashboard polling every second costs no query. A revoked
# token is forgotten at once by the process that revoked it, and by every other process within this time.
RECENT_TOKEN_S = 2.0
_recent: dict[str, tuple[float, Principal]] = {}


async def known_principal(sessionmaker: async_sessionmaker[AsyncSession], secret: str) -> Principal | None:
    """:func:`authenticate`, answered from the recent tokens when it was asked less than RECENT_TOKEN_S ago
    (then without even a session: a dashboard's poll costs the database nothing)."""
    key, now = hash_token(secret), time.monotonic()
    recent = _recent.get(key)
    if recent is not None and now - recent[0] < RECENT_TOKEN_S:
        return recent[1]
    async with sessionmaker() as session:
        principal = await authenticate(session, secret)
    if len(_recent) > 10_000:
        _recent.clear()
    if principal is None:
        _recent.pop(key, None)
    else:
        _recent[key] = (now, principal)
    return principal


def forget_token(token_id: int) -> None:
    """Drop a revoked token from the recent tokens of this process."""
    for key in [k for k, (_, p) in _recent.items() if p.token_id == token_id]:
        _recent.pop(key, None)


_bearer = HTTPBearer(auto_error=False, description="An insitu API token: `insitu token create --role ROLE`.")


def unauthorized(detail: str) -> Problem:
    return Problem(401, "Unauthorized", detail, headers={"WWW-Authenticate": "Bearer"})


def refusal(principal: Principal, allowed: frozenset[Role], robot_id: object | None) -> str | None:
    """Why ``principal`` may not use a route open to the ``allowed`` roles, None when it may: the role is not
    allowed, or it is a robot's token and the route's ``robot_id`` path parameter names another robot."""
    if principal.role not in allowed:
        return f"role {principal.role.value} may not call this route"
    if principal.role is Role.robot and robot_id is not None and str(principal.robot_id) != str(robot_id):
        return "a robot token may only act for its own robot"
    return None


def require(*roles: Role) -> Callable[..., Awaitable[Principal]]:
    """A dependency admitting only the given roles."""
    allowed = frozenset(roles)

    async def dependency(
        request: Request, credentials: HTTPAuthorizationCredentials | None = Depends(_bearer)
    ) -> Principal:
        if credentials is None or credentials.scheme.lower() != "bearer":
            raise unauthorized("a bearer token is required")
        principal = await known_principal(request.app.state.sessionmaker, credentials.credentials)
        if principal is None:
            raise unauthorized("unknown or revoked token")
        reason = refusal(principal, allowed, request.path_params.get("robot_id"))
        if reason is not None:
            raise Problem(403, "Forbidden", reason)
        return principal

    return dependency


async def websocket_principal(websocket: WebSocket) -> Principal | None:
    """Who opened a WebSocket: its bearer token from the ``Authorization`` header, or from the ``token``
    query parameter (browsers cannot set headers on a WebSocket); None when absent, unknown or revoked."""
    scheme, _, secret = websocket.headers.get("authorization", "").partition(" ")
    if scheme.lower() != "bearer" or not secret:
        secret = websocket.query_params.get("token", "")
    if not secret:
        return None
    return await known_principal(websocket.app.state.sessionmaker, secret.strip())


async def websocket_admit(websocket: WebSocket, *roles: Role) -> Principal | None:
    """Who opened this accepted WebSocket, when :func:`refusal` lets them use it; else None, once an error
    message went down and the socket closed with 4401 (``unauthorized``: no, unknown or revoked token) or
    4403 (``forbidden``)."""
    principal = await websocket_principal(websocket)
    if principal is None:
        code, error, detail = 4401, "unauthorized", "a known bearer token is required"
    elif (reason := refusal(principal, frozenset(roles), websocket.path_params.get("robot_id"))) is not None:
        code, error, detail = 4403, "forbidden", reason
    else:
        return principal
    with contextlib.suppress(Exception):  # the client may be gone already
        await websocket.send_json({"type": "error", "code": error, "detail": detail})
        await websocket.close(code)
    return None


READ_ROLES = (Role.admin, Role.supervisor, Role.viewer)
READ = require(*READ_ROLES)
WRITE = require(Role.admin, Role.supervisor)
ADMIN = require(Role.admin)
