"""QGroundControl WPL 110 files (``.waypoints``): our own writer and a strict reader (MAVLINK.md, "QGC WPL 110").

Format: the header line ``QGC WPL 110``, then one row per item with 12 tab-separated fields
``INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE``; row 0 is home (frame 0, AMSL).

The writer prints every float as the shortest decimal that reads back to the same float64, padded to at least
7 decimals (1 cm in latitude), so reading a file we wrote gives identical items — pymavlink's own writer keeps
only 6.  The reader accepts what ground stations write (header ``QGC WPL 100`` or ``110``, fields separated by any
whitespace, ``nan`` params) and rejects everything else with a one-line :class:`MissionFileError` naming the file
and the line: bad header, wrong field count, non-numeric field, index out of sequence, unknown frame or command.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from .errors import MissionFileError, read_mission_text
from .items import KNOWN_FRAMES, MissionItem, is_known_command

HEADER = "QGC WPL 110"
ACCEPTED_HEADERS = ("QGC WPL 110", "QGC WPL 100")
FIELDS = ("index", "current", "frame", "command", "param1", "param2", "param3", "param4", "latitude", "longitude",
          "altitude", "autocontinue")
MIN_DECIMALS = 7


def format_float(value: float) -> str:
    """Shortest round-trip decimal of ``value`` with at least :data:`MIN_DECIMALS` decimals (``nan`` as is)."""
    value = float(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        raise ValueError(f"cannot write an infinite value ({value!r}) into a mission file")
    return np.format_float_positional(value, unique=True, trim="k", min_digits=MIN_DECIMALS)


def format_waypoints(items: Sequence[MissionItem]) -> str:
    lines = [HEADER]
    for it in items:
        fields = [str(int(it.seq)), str(int(it.current)), str(int(it.frame)), str(int(it.command))]
        fields += [format_float(v) for v in (it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)]
        fields.append(str(int(it.autocontinue)))
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename (never half-written)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_waypoints(items: Sequence[MissionItem], path: str | Path) -> Path:
    """Write ``items`` (seq 0 = home) as a QGC WPL 110 file, atomically."""
    return atomic_write_text(Path(path), format_waypoints(items))


def parse_waypoints(text: str, source: str = "<waypoints>") -> list[MissionItem]:
    """Parse the text of a ``.waypoints`` file (see the module docstring for what is rejected)."""
    lines = text.splitlines()

    def fail(lineno: int, message: str):
        raise MissionFileError(f"{source}: line {lineno}: {message}")

    if not lines or lines[0].strip() not in ACCEPTED_HEADERS:
        got = lines[0].strip() if lines else "an empty file"
        fail(1, f"bad header {got!r}, expected {HEADER!r}")
    items: list[MissionItem] = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split()
        if len(fields) != len(FIELDS):
            fail(lineno, f"{len(fields)} fields, expected {len(FIELDS)} "
                         f"({' '.join(FIELDS)})")
        values: dict[str, float | int] = {}
        for name, raw in zip(FIELDS, fields):
            if name in ("index", "current", "frame", "command", "autocontinue"):
                try:
                    values[name] = int(raw)
                except ValueError:
                    fail(lineno, f"{name}: expected an integer, got {raw!r}")
            else:
                try:
                    v = float(raw)
                except ValueError:
                    fail(lineno, f"{name}: expected a number, got {raw!r}")
                if math.isinf(v) or (math.isnan(v) and name in ("latitude", "longitude", "altitude")):
                    fail(lineno, f"{name}: must be finite, got {raw!r}")
                values[name] = v
        if values["index"] != len(items):
            fail(lineno, f"index {values['index']} out of sequence, expected {len(items)}")
        if values["current"] not in (0, 1) or values["autocontinue"] not in (0, 1):
            fail(lineno, f"current/autocontinue must be 0 or 1, got {values['current']}/{values['autocontinue']}")
        if values["frame"] not in KNOWN_FRAMES:
            fail(lineno, f"frame: unknown MAV_FRAME {values['frame']}")
        if not is_known_command(int(values["command"])):
            fail(lineno, f"command: unknown MAV_CMD {values['command']}")
        if values["frame"] != 2 and not (-90 <= values["latitude"] <= 90 and -180 <= values["longitude"] <= 180):
            fail(lineno, f"latitude/longitude out of range: {values['latitude']}, {values['longitude']}")
        items.append(MissionItem(seq=int(values["index"]), frame=int(values["frame"]), command=int(values["command"]),
                                 current=int(values["current"]), autocontinue=int(values["autocontinue"]),
                                 param1=values["param1"], param2=values["param2"], param3=values["param3"],
                                 param4=values["param4"], x=values["latitude"], y=values["longitude"],
                                 z=values["altitude"]))
    if not items:
        fail(len(lines) + 1, "no mission items (not even home)")
    return items


def read_waypoints(path: str | Path) -> list[MissionItem]:
    """Read a QGC WPL 100/110 file; errors are :class:`MissionFileError` with the line number."""
    return parse_waypoints(read_mission_text(path), str(path))
