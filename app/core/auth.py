"""FastAPI dependencies that authenticate the bearer token and enforce roles.

Anonymous calls get 401 (with ``WWW-Authenticate: Bearer``); a known token whose role may not call the
route gets 403; a robot token may touch only routes of its own robot (a ``robot_id`` path parameter).
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from app.auth.service import Principal, Role, authenticate
from app.core.database import SessionDep
from app.core.errors import Problem

_bearer = HTTPBearer(auto_error=False, description="An insitu API token: `insitu token create --role ROLE`.")


def unauthorized(detail: str) -> Problem:
    return Problem(401, "Unauthorized", detail, headers={"WWW-Authenticate": "Bearer"})


def require(*roles: Role) -> Callable[..., Awaitable[Principal]]:
    """A dependency admitting only the given roles."""
    allowed = frozenset(roles)

    async def dependency(
        request: Request,
        session: SessionDep,
        credentials: HTTPAuthorizationCredentials | None = Depends(_bearer),
    ) -> Principal:
        if credentials is None or credentials.scheme.lower() != "bearer":
            raise unauthorized("a bearer token is required")
        principal = await authenticate(session, credentials.credentials)
        if principal is None:
            raise unauthorized("unknown or revoked token")
        if principal.role not in allowed:
            raise Problem(403, "Forbidden", f"role {principal.role.value} may not call this route")
        robot_id = request.path_params.get("robot_id")
        if principal.role is Role.robot and robot_id is not None and str(principal.robot_id) != str(robot_id):
            raise Problem(403, "Forbidden", "a robot token may only act for its own robot")
        return principal

    return dependency


READ = require(Role.admin, Role.supervisor, Role.viewer)
WRITE = require(Role.admin, Role.supervisor)
ADMIN = require(Role.admin)
