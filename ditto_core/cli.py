"""The ``ditto`` command. Each feature registers its sub-commands from its own module."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Sequence

from ditto_core.errors import DittoError

__all__ = ["main", "build_parser"]

# Modules that define ``register(subparsers)``; a module not (yet) present is skipped.
COMMAND_MODULES = (
    "ditto_core.cli_pipeline",  # extract, warp
    "ditto_core.segment.cli",  # segment
    "ditto_core.bench.cli",  # bench make|eval|sim|speed
    "ditto_core.sim.cli",  # sim run
    "server.cli",  # serve, worker
    "server.cli_storage",  # storage gc
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ditto", description="DITTO Studio: one-shot imitation from a single RGB-D demonstration."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        if importlib.util.find_spec(name.rsplit(".", 1)[0]) is None or importlib.util.find_spec(name) is None:
            continue
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; typed errors become a one-line message and exit code 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except DittoError as exc:
        print(f"ditto {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
