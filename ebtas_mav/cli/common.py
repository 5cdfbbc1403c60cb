"""Helpers shared by the command modules."""
from __future__ import annotations

import json
import sys
from typing import Any

from ..tables import format_table, print_table  # noqa: F401 - re-exported for the command modules


def print_json(data: Any) -> None:
    json.dump(data, sys.stdout, indent=2)
    sys.stdout.write("\n")


def progress_enabled() -> bool:
    """Progress bars only on an interactive terminal (quiet in tests and pipes)."""
    return sys.stderr.isatty()
