"""The one place ``pymavlink`` is imported: MAVLink 2 must be selected before ``mavutil`` loads (MAVLINK.md)."""
from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink
if mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # pragma: no cover - only if mavutil was imported earlier as MAVLink 1
    from pymavlink.dialects.v20 import ardupilotmega as mavlink  # type: ignore[no-redef]

__all__ = ["mavlink", "mavutil"]
