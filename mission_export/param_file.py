"""Autopilot parameter files: Mission Planner's ``.parm`` (ArduPilot) and QGroundControl's ``.params`` (what QGC
loads for PX4): our writers and a strict reader of both.

Format (Mission Planner, ArduPilot's ``Tools/autotest/default_params/*.parm``): one parameter per line,
``NAME,VALUE``; ``#`` starts a comment (a whole line or the rest of one); blank lines are ignored.  The reader also
accepts what other tools write:

* ``NAME VALUE`` / ``NAME<TAB>VALUE`` (MAVProxy's ``param save``, pymavlink ``MAVParmDict.save``);
* QGroundControl's parameter export, ``SYSID<TAB>COMPID<TAB>NAME<TAB>VALUE<TAB>TYPE`` (five columns, the first two
  and the last integers).

Names are ArduPilot/PX4 parameter names: at most 16 characters of ``A-Z``, ``0-9`` and ``_`` (upper-cased on
reading, as the autopilots match them), each at most once per file.  Values are decimal numbers (or ``0x`` hex
integers), finite.  Anything else is a one-line :class:`ParamFileError` naming the file and the line.

QGroundControl's file (:func:`format_qgc_params`) has ``#`` header lines, then one
``VEHICLE_ID<TAB>COMPONENT_ID<TAB>NAME<TAB>VALUE<TAB>TYPE`` line per parameter, ``TYPE`` the ``MAV_PARAM_TYPE``
(9: REAL32, 6: INT32), as its Parameters page saves and loads them.

The writers print each value as the shortest decimal that reads back to the same float (integers without a
point: ``ANGLE_MAX,6000``), so reading a file we wrote gives identical values; pymavlink's reader
(``mavparm.MAVParmDict.load``) reads it too.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from .errors import MissionFileError, read_mission_text
from .qgc_wpl import atomic_write_text

#: ArduPilot's AP_MAX_NAME_SIZE (and the 16 characters of a MAVLink ``param_id``).
MAX_NAME_LENGTH = 16
_NAME = re.compile(r"^[A-Z0-9_]+$")


class ParamFileError(MissionFileError):
    """A malformed parameter file, or a parameter that cannot be written; the message names the file and the line."""


def format_value(value: float) -> str:
    """Shortest decimal that reads back to ``value``, positional (``6000``, ``0.5``, ``0.0000001``)."""
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"parameter value must be finite, got {value!r}")
    if v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    return np.format_float_positional(v, unique=True, trim="-")


def check_name(name: str) -> str | None:
    """Why ``name`` is not a valid parameter name, or None."""
    if not name:
        return "empty parameter name"
    if len(name) > MAX_NAME_LENGTH:
        return f"parameter name {name!r} is longer than {MAX_NAME_LENGTH} characters"
    if not _NAME.match(name):
        return f"parameter name {name!r}: only A-Z, 0-9 and _ are allowed"
    return None


def format_param_file(values: Mapping[str, float], comments: Iterable[str] = ()) -> str:
    """The text of a ``.parm`` file: ``# comment`` lines, then ``NAME,VALUE`` in the given order."""
    lines = []
    for comment in comments:
        for part in str(comment).splitlines() or [""]:
            lines.append(f"# {part}".rstrip())
    for name, value in values.items():
        problem = check_name(str(name))
        if problem:
            raise ParamFileError(f"cannot write {problem}")
        try:
            lines.append(f"{name},{format_value(value)}")
        except ValueError as exc:
            raise ParamFileError(f"cannot write {name}: {exc}") from None
    return "\n".join(lines) + "\n"


def write_param_file(values: Mapping[str, float], path: str | Path, comments: Iterable[str] = ()) -> Path:
    """Write ``values`` (name -> value) as a Mission Planner ``.parm`` file, atomically."""
    return atomic_write_text(Path(path), format_param_file(values, comments))


#: MAV_PARAM_TYPE of a QGroundControl parameter line.
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


def format_qgc_params(values: Mapping[str, float], comments: Iterable[str] = (), types: Mapping[str, int] = {},
                      vehicle_id: int = 1, component_id: int = 1) -> str:
    """The text of a QGroundControl ``.params`` file: ``# comment`` lines, QGC's column header, then one line per
    parameter (``types``: name -> MAV_PARAM_TYPE, default REAL32)."""
    lines = [f"# {part}".rstrip() for comment in comments for part in (str(comment).splitlines() or [""])]
    lines.append("# Vehicle-Id Component-Id Name Value Type")
    for name, value in values.items():
        problem = check_name(str(name))
        if problem:
            raise ParamFileError(f"cannot write {problem}")
        try:
            text = format_value(value)
        except ValueError as exc:
            raise ParamFileError(f"cannot write {name}: {exc}") from None
        lines.append(f"{vehicle_id}\t{component_id}\t{name}\t{text}\t{types.get(name, MAV_PARAM_TYPE_REAL32)}")
    return "\n".join(lines) + "\n"


def write_qgc_params(values: Mapping[str, float], path: str | Path, comments: Iterable[str] = ()) -> Path:
    """Write ``values`` as a QGroundControl ``.params`` file, atomically."""
    return atomic_write_text(Path(path), format_qgc_params(values, comments))


def _number(raw: str) -> float:
    text = raw.strip()
    if text.lower().startswith(("0x", "-0x")):
        return float(int(text, 16))
    return float(text)


def parse_param_file(text: str, source: str = "<parm>") -> dict[str, float]:
    """Parse the text of a parameter file (see the module docstring); returns name -> value in file order."""
    out: dict[str, float] = {}
    first_line: dict[str, int] = {}

    def fail(lineno: int, message: str):
        raise ParamFileError(f"{source}: line {lineno}: {message}")

    for lineno, raw_line in enumerate(text.splitlines(), start=1):
        line = raw_line.split("#", 1)[0].strip()
        if not line:
            continue
        if "," in line:
            fields = [f.strip() for f in line.split(",")]
            if len(fields) != 2:
                fail(lineno, f"{len(fields)} comma-separated fields, expected NAME,VALUE")
        else:
            fields = line.split()
            if len(fields) == 5 and all(re.fullmatch(r"-?\d+", fields[i]) for i in (0, 1, 4)):
                fields = fields[2:4]  # QGroundControl: SYSID COMPID NAME VALUE TYPE
            elif len(fields) != 2:
                fail(lineno, f"{len(fields)} fields, expected NAME,VALUE (or NAME VALUE)")
        name, raw_value = fields[0].upper(), fields[1]
        problem = check_name(name)
        if problem:
            fail(lineno, problem)
        try:
            value = _number(raw_value)
        except ValueError:
            fail(lineno, f"{name}: expected a number, got {raw_value!r}")
        if not math.isfinite(value):
            fail(lineno, f"{name}: must be finite, got {raw_value!r}")
        if name in out:
            fail(lineno, f"{name} given twice (first on line {first_line[name]})")
        out[name] = value
        first_line[name] = lineno
    return out


def read_param_file(path: str | Path) -> dict[str, float]:
    """Read a ``.parm`` file; errors are :class:`ParamFileError` naming the file and the line."""
    try:
        text = read_mission_text(path)
    except MissionFileError as exc:
        raise ParamFileError(str(exc)) from None
    return parse_param_file(text, str(path))
