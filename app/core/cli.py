"""Service commands: ``serve``, ``worker``, ``db``, ``token``."""

from __future__ import annotations

import argparse
import asyncio
import gc
import logging
import socket
import sys
from collections.abc import Iterable

from alembic import command
from sqlalchemy import make_url

from app.core.problems import InputError
from app.core.settings import get_settings


def _db(args: argparse.Namespace) -> int:
    from app.core.database import alembic_config, reach_database

    settings = get_settings()
    if settings.is_sqlite:
        settings.data_dir.mkdir(parents=True, exist_ok=True)
    elif asyncio.run(reach_database(settings, create_missing=args.action == "upgrade")):
        print(f"insitu: created database {make_url(settings.resolved_database_url).database}", file=sys.stderr)
    cfg = alembic_config(settings.resolved_database_url)
    if args.action == "upgrade":
        command.upgrade(cfg, args.revision or "head")
    elif args.action == "downgrade":
        command.downgrade(cfg, args.revision or "base")
    else:
        command.current(cfg)
    return 0


async def _check_services() -> None:
    """Refuse to start (one line, exit 2: ``app.cli.known_failure``) unless the database is migrated and the
    broker answers."""
    from app.core.broker import BrokerUnreachableError
    from app.core.context import ServiceContext
    from app.core.database import ensure_migrated
    from app.streaming.frame_bus import create_frame_bus

    ctx = ServiceContext.open(get_settings(), create_frame_bus)
    try:
        await ensure_migrated(ctx.engine)
        if not await ctx.broker.ping():
            raise BrokerUnreachableError(f"the broker at {ctx.broker.url} does not answer")
    finally:
        await ctx.close()


def _check_port_free(host: str, port: int) -> None:
    with socket.socket() as probe:
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise InputError.at(
                "Cannot serve", f"{host}:{port} is in use or not ours ({exc.strerror})", "port"
            ) from None


async def _create_token(role: str, robot_id: int | None, name: str) -> str:
    from app.auth.service import create_token
    from app.core.context import ServiceContext
    from app.core.database import ensure_migrated
    from app.streaming.frame_bus import create_frame_bus

    ctx = ServiceContext.open(get_settings(), create_frame_bus)
    try:
        await ensure_migrated(ctx.engine)
        async with ctx.sessionmaker() as session:
            secret, _ = await create_token(session, role, robot_id=robot_id, name=name)
            await session.commit()
        return secret
    finally:
        await ctx.close()


def _token(args: argparse.Namespace) -> int:
    from app.cli import emit_json

    secret = asyncio.run(_create_token(args.role, args.robot, args.name))
    if args.json:
        emit_json({"token": secret, "role": args.role, "robot_id": args.robot})
    else:
        print(secret)
    return 0


def _freeze_startup_objects(worker_names: Iterable[str]) -> None:
    """Import the workers, then move every object alive now (modules, classes, routes: about 190k) out of
    the cycle collector's reach. Its full passes otherwise scan them all and, under the load benchmark,
    held the event loop for 100-150 ms each: the dashboards' slowest requests."""
    from workers import load_worker

    for name in worker_names:
        load_worker(name)
    gc.collect()
    gc.freeze()


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.main import create_app
    from workers import WORKERS

    settings = get_settings()
    logging.basicConfig(level=settings.log_level)
    _check_port_free(args.host, args.port)
    asyncio.run(_check_services())
    if not args.embedded:
        print(
            "insitu: the first admin token: `insitu token create --role admin` with this INSITU_DATABASE_URL"
            " (it prints the secret once)",
            flush=True,
        )
    if args.embedded:
        admin = asyncio.run(_create_token("admin", None, "make run"))
        host = "localhost" if args.host in ("127.0.0.1", "0.0.0.0") else args.host
        print(f"insitu: dashboard  http://{host}:{args.port}/", flush=True)
        print(f"insitu: API docs   http://{host}:{args.port}/docs", flush=True)
        print(f"insitu: admin token {admin}", flush=True)
        from app.assembly.demo import DEMO_SITE, announce_demo  # the demo wall (issue 6), and how to start it
        from app.bim.demo import announce_demo_building  # the second paper's building on the same site

        base_url = f"http://{host}:{args.port}"
        print(asyncio.run(announce_demo(settings, base_url, admin)), flush=True)
        print(asyncio.run(announce_demo_building(settings, DEMO_SITE, base_url)), flush=True)
    app = create_app(settings, in_process_workers=args.embedded)
    _freeze_startup_objects(WORKERS if args.embedded else ())
    uvicorn.run(app, host=args.host, port=args.port, log_level=settings.log_level.lower())
    return 0


def _worker(args: argparse.Namespace) -> int:
    from app.core.context import ServiceContext
    from app.core.database import ensure_migrated
    from app.streaming.frame_bus import create_frame_bus
    from workers import load_worker

    settings = get_settings()
    logging.basicConfig(level=settings.log_level)

    _freeze_startup_objects(args.names)
    asyncio.run(_check_services())

    async def main() -> None:
        ctx = ServiceContext.open(settings, create_frame_bus)
        try:
            await ensure_migrated(ctx.engine)
            await asyncio.gather(*(load_worker(name)(ctx) for name in args.names))
        finally:
            await ctx.close()

    asyncio.run(main())
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from workers import WORKERS

    serve = sub.add_parser("serve", help="run the API server")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument(
        "--embedded",
        action="store_true",
        help="also run every worker and simulator in this process; print an admin token",
    )
    serve.set_defaults(handler=_serve)

    worker = sub.add_parser("worker", help="run worker processes of the distributed mode")
    worker.add_argument(
        "names",
        nargs="+",
        choices=sorted(WORKERS),
        metavar="NAME",
        help=f"one or more of: {', '.join(sorted(WORKERS))}",
    )
    worker.set_defaults(handler=_worker)

    db = sub.add_parser("db", help="database migrations (Alembic)")
    db.add_argument("action", choices=["upgrade", "downgrade", "current"])
    db.add_argument("revision", nargs="?")
    db.set_defaults(handler=_db)

    token = sub.add_parser("token", help="API tokens")
    token_sub = token.add_subparsers(dest="token_command", required=True)
    create = token_sub.add_parser("create", help="issue a token and print its secret once")
    create.add_argument("--role", required=True, choices=["admin", "supervisor", "viewer", "robot"])
    create.add_argument("--robot", type=int, help="robot id (role robot only)")
    create.add_argument("--name", default="")
    create.add_argument("--json", action="store_true")
    create.set_defaults(handler=_token)
