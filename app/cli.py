"""The ``insitu`` command. Each domain adds its sub-commands through ``register(sub)`` in its ``cli.py``."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from typing import Any

from app.core.database import SchemaNotMigratedError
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


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except InputError as exc:
        print(f"insitu: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, SchemaNotMigratedError) as exc:
        print(f"insitu: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
