"""RFC 9457 problem details for every error the API answers.

Every 4xx/5xx is ``application/problem+json`` with ``type``, ``title``, ``status``, ``detail`` and, for invalid
input, ``errors``: a list of ``{"loc": [field path...], "msg", "line"?, "column"?}``. Bad input is a 4xx, never
a 500; an unreachable database or broker (and nothing else) is a 503 with ``Retry-After``; any other failure is a
500 that tells nothing of the program's internals.
"""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DBAPIError, IntegrityError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match, Route

from app.core.broker import BROKER_UNREACHABLE
from app.core.problems import ConflictError, InputError, NotFoundError

log = logging.getLogger(__name__)

PROBLEM_MEDIA_TYPE = "application/problem+json"
PROBLEM_BASE = "https://insitu.dev/problems/"

PROBLEM_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["type", "title", "status"],
    "properties": {
        "type": {"type": "string"},
        "title": {"type": "string"},
        "status": {"type": "integer"},
        "detail": {"type": "string"},
        "instance": {"type": "string"},
        "errors": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["loc", "msg"],
                "properties": {
                    "loc": {"type": "array", "items": {"anyOf": [{"type": "string"}, {"type": "integer"}]}},
                    "msg": {"type": "string"},
                    "line": {"type": "integer"},
                    "column": {"type": "integer"},
                },
            },
        },
    },
}


class Problem(Exception):
    """Raise from a view to answer with a problem document."""

    def __init__(
        self,
        status: int,
        title: str,
        detail: str = "",
        *,
        kind: str | None = None,
        headers: dict[str, str] | None = None,
        **extra: Any,
    ) -> None:
        super().__init__(detail or title)
        self.status, self.title, self.detail = status, title, detail
        self.kind = kind or title.lower().replace(" ", "-")
        self.headers = headers or {}
        self.extra = extra


def problem_response(
    status: int,
    title: str,
    detail: str = "",
    *,
    kind: str | None = None,
    instance: str | None = None,
    headers: dict[str, str] | None = None,
    **extra: Any,
) -> JSONResponse:
    body: dict[str, Any] = {
        "type": PROBLEM_BASE + (kind or title.lower().replace(" ", "-")),
        "title": title,
        "status": status,
        "detail": detail or title,
    }
    if instance:
        body["instance"] = instance
    body.update(extra)
    return JSONResponse(body, status_code=status, media_type=PROBLEM_MEDIA_TYPE, headers=headers)


def _loc(loc: tuple[Any, ...] | list[Any]) -> list[str | int]:
    return [x if isinstance(x, int) else str(x) for x in loc]


class DatabaseUnreachableError(ConnectionError):
    """The database server cannot be reached (refused, unknown host, timed out): what the engine raises for
    the driver's ``OSError`` on connect (``app.core.database``), so no other ``OSError`` passes for it."""


def unavailable_service(exc: BaseException) -> str | None:
    """``"database"`` or ``"broker"`` when ``exc`` is a failure to reach that service (then 503 and a retry,
    or one line from the CLI), else None: every other error is the program's own."""
    if isinstance(exc, DatabaseUnreachableError | OperationalError | PoolTimeoutError):
        return "database"
    if isinstance(exc, DBAPIError) and exc.connection_invalidated:
        return "database"
    if isinstance(exc, BROKER_UNREACHABLE):
        return "broker"
    return None


def allowed_methods(request: Request) -> list[str]:
    """Every method some route of the app serves at the request's path: the true ``Allow`` of its 405."""
    methods: set[str] = set()
    for route in request.app.router.routes:
        if isinstance(route, Route) and route.methods and route.matches(request.scope)[0] != Match.NONE:
            methods |= route.methods
    return sorted(methods)


def install_error_handlers(app: FastAPI, retry_after_s: int) -> None:
    """Route every exception the app can raise to a problem document."""

    @app.exception_handler(Problem)
    async def _problem(request: Request, exc: Problem) -> JSONResponse:
        return problem_response(
            exc.status,
            exc.title,
            exc.detail,
            kind=exc.kind,
            instance=request.url.path,
            headers=exc.headers,
            **exc.extra,
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        title = {401: "Unauthorized", 403: "Forbidden", 404: "Not Found", 405: "Method Not Allowed"}.get(
            exc.status_code, "HTTP Error"
        )
        headers = exc.headers
        if exc.status_code == 405:  # Starlette's names only the first route of the path
            headers = {**(headers or {}), "Allow": ", ".join(allowed_methods(request))}
        return problem_response(exc.status_code, title, str(exc.detail), instance=request.url.path, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [
            {"loc": _loc(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")} for e in exc.errors()
        ]
        first = errors[0] if errors else {"loc": [], "msg": "invalid"}
        detail = f"{'.'.join(str(x) for x in first['loc'])}: {first['msg']}"
        return problem_response(422, "Invalid input", detail, instance=request.url.path, errors=errors)

    @app.exception_handler(InputError)
    async def _input(request: Request, exc: InputError) -> JSONResponse:
        errors = [p.as_dict() for p in exc.problems]
        return problem_response(422, "Invalid input", str(exc), instance=request.url.path, errors=errors)

    @app.exception_handler(NotFoundError)
    async def _not_found(request: Request, exc: NotFoundError) -> JSONResponse:
        return problem_response(404, "Not Found", str(exc), instance=request.url.path)

    @app.exception_handler(ConflictError)
    async def _conflict(request: Request, exc: ConflictError) -> JSONResponse:
        return problem_response(409, "Conflict", str(exc), instance=request.url.path)

    @app.exception_handler(IntegrityError)
    async def _integrity(request: Request, exc: IntegrityError) -> JSONResponse:
        # A uniqueness or reference the views check first, lost to a concurrent request: nothing was stored.
        return problem_response(
            409,
            "Conflict",
            "the request conflicts with what is stored (a concurrent change); nothing was written",
            instance=request.url.path,
        )

    # The services' failures get their own handlers besides the catch-all: Starlette answers a handler of
    # ``Exception`` and then re-raises, which drops the client's keep-alive connection mid-outage.
    @app.exception_handler(DatabaseUnreachableError)
    @app.exception_handler(OperationalError)
    @app.exception_handler(DBAPIError)
    @app.exception_handler(PoolTimeoutError)
    @app.exception_handler(BROKER_UNREACHABLE[0])
    @app.exception_handler(BROKER_UNREACHABLE[1])
    @app.exception_handler(BROKER_UNREACHABLE[2])
    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        service = unavailable_service(exc)
        if service is not None:
            log.warning("%s unavailable: %s", service, exc)
            return problem_response(
                503,
                "Service Unavailable",
                f"the {service} is unreachable; retry later",
                kind=f"{service}-unavailable",
                instance=request.url.path,
                headers={"Retry-After": str(retry_after_s)},
            )
        log.exception("unhandled error on %s", request.url.path)
        return problem_response(500, "Internal Server Error", "unexpected error", instance=request.url.path)


def invalid_field(msg: str, *loc: str | int) -> Problem:
    """A 422 problem for one field of the request (``loc`` as FastAPI writes it: "body", "site_id")."""
    where = ".".join(str(x) for x in loc)
    return Problem(
        422, "Invalid input", f"{where}: {msg}", kind="invalid-input", errors=[{"loc": list(loc), "msg": msg}]
    )
