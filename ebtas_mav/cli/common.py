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


def add_real_autopilot_options(p, note: str = "") -> None:
    """The mock's real-autopilot behaviours, for ``ebtas mock`` and ``ebtas fly --mock`` alike:
    the boot-time upload refusal and the navigation model.  ``note`` prefixes each help text (e.g. "mock only: ")."""
    p.add_argument("--refuse-uploads-s", type=float, default=None, metavar="S",
                   help=f"{note}ardupilot flavour: answer MISSION_COUNT with MAV_MISSION_NO_SPACE for the first S "
                        "simulated seconds after boot, as ArduCopter does (default: 5 s, at least one wall second "
                        "at the speed-up; 0: off)")
    p.add_argument("--nav-model", choices=["ardupilot", "point-mass"], default="ardupilot",
                   help=f"{note}how the vehicles fly: ardupilot (default; the navigation model fitted to "
                        "ArduCopter 4.5.6) or point-mass (the idealised kinematics, for comparison)")
