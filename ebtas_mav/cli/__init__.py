"""The ``ebtas`` command line.  Each command group lives in its own module with a ``register(subparsers)``
function; this module only composes them, prints project errors in one line and sets the exit code.

This is the only place that composes the three packages (planner, exporter, mock vehicle).
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from ..errors import EbtasError

#: Command modules in help order.  A module is ``ebtas_mav.cli.<name>`` and defines ``register(subparsers)``.
COMMAND_MODULES = ["scenario", "assign", "route", "plan", "balance", "export", "mock", "fly", "sweep"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ebtas",
        description="Energy-efficient and balanced task assignment (EBTAS) for multi-UAV patrol inspection with "
                    "mobile edge computing: plan, export to MAVLink missions, fly on mock vehicles, report.")
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"ebtas-mav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:  # a command group not built yet
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except EbtasError as exc:
        print(f"ebtas: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:  # output piped into head & co.
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("ebtas: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
