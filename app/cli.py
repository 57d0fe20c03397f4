"""The ``insitu`` command. Each domain adds its sub-commands through ``register(sub)`` in its ``cli.py``."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from typing import Any

from pydantic import ValidationError
from sqlalchemy.exc import ArgumentError

from app.core.database import SchemaNotMigratedError, is_missing_database
from app.core.errors import unavailable_service
from app.core.problems import InputError

COMMAND_MODULES = [
    "app.core.cli",
    "app.assembly.cli",
    "app.vision.cli",
    "app.detection.cli",
    "app.bim.cli",
    "sim.cli",
    "bench.cli",
]


def emit_json(value: Any) -> None:
    """Print one JSON document on stdout (the `--json` output of every command)."""
    json.dump(value, sys.stdout, indent=None, separators=(",", ":"))
    sys.stdout.write("\n")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="insitu", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMAND_MODULES:
        importlib.import_module(module).register(sub)
    return parser


def known_failure(exc: BaseException) -> str | None:
    """The one line a command answers a failure it knows with (bad input or setting, a file or the database
    missing, the database or the broker unreachable); None for a failure of the program itself."""
    if isinstance(exc, InputError | FileNotFoundError | SchemaNotMigratedError):
        return str(exc)
    if isinstance(exc, ValidationError) and exc.title == "Settings":
        return "; ".join(
            f"invalid setting INSITU_{'_'.join(map(str, e['loc'])).upper()}: {e['msg']}" for e in exc.errors()
        )
    if isinstance(exc, ArgumentError):
        return f"invalid setting INSITU_DATABASE_URL: {exc}"
    if is_missing_database(exc):
        return f"{getattr(exc, 'orig', exc)}: `insitu db upgrade` creates it"
    service = unavailable_service(exc)
    if service is not None:
        return f"the {service} is unreachable: {getattr(exc, 'orig', None) or exc}"
    return None


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except Exception as exc:
        message = known_failure(exc)
        if message is None:
            raise
        print(f"insitu: {' '.join(message.split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
