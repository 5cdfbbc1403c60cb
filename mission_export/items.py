"""MAVLink mission items for one UAV (MAVLINK.md).

Conventions of every mission this module builds:

* **seq 0 is home**: ``NAV_WAYPOINT`` in frame 0 (``MAV_FRAME_GLOBAL``, altitude AMSL) at the UAV's start point on
  the ground (the scenario origin's ground altitude).  ArduPilot keeps home in slot 0 and overwrites it with the
  vehicle's position at arming; QGC WPL files carry it as row 0, QGC ``.plan`` files as ``plannedHomePosition``.
* Every other positional item uses frame 3 (``MAV_FRAME_GLOBAL_RELATIVE_ALT``): altitude above home.
* ``NAV_TAKEOFF`` (22) to ``params.h_uav_m`` over home, then ``DO_CHANGE_SPEED`` (178, ground speed in param 2)
  before the first leg and wherever the commanded speed changes, ``NAV_WAYPOINT`` (16) for every vertex of the
  simplified path — always including one over the end point, where the planned part ends — then ``NAV_LAND``
  (21) at the end point, or (option) ``NAV_RETURN_TO_LAUNCH`` (20) instead of the landing.
* A ``DO_CHANGE_SPEED`` placed after waypoint *i* takes effect when waypoint *i* completes (after its hold), i.e.
  for the piece from *i* to *i+1* — the way ArduPilot and PX4 run DO commands between NAV commands.
* ``NAV_WAYPOINT`` param 1 is the hold time [s], param 2 the acceptance radius [m].  Cruise points use
  ``cruise_acceptance_m`` (default 2 m, ArduCopter's WPNAV_RADIUS); intermediate shape points use the larger
  ``shape_acceptance_m`` (default 5 m): they only bend the path, so the vehicle may pass them without a stop; the
  corner it cuts is bounded by that radius.

Coordinates stay float64 degrees (exact); the fly helper sends them as ``MISSION_ITEM_INT`` (degrees * 1e7).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from ebtas_mav.geodesy import horizontal_to_geodetic
from ebtas_mav.vehicle.items import MissionFields
from .timed_path import TimedPath

from ebtas_mav.vehicle.commands import (CONDITION_DELAY, DO_CHANGE_SPEED, DO_JUMP, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT,
                                       FRAME_MISSION, NAV_DELAY, NAV_LAND, NAV_LOITER_TIME, NAV_LOITER_TURNS,
                                       NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH, NAV_SPLINE_WAYPOINT, NAV_TAKEOFF,
                                       NAV_WAYPOINT)

#: Commands this package names in tables and understands when timing a mission.
COMMAND_NAMES: dict[int, str] = {
    NAV_WAYPOINT: "WAYPOINT", NAV_LOITER_UNLIM: "LOITER_UNLIM", NAV_LOITER_TURNS: "LOITER_TURNS",
    NAV_LOITER_TIME: "LOITER_TIME", NAV_RETURN_TO_LAUNCH: "RTL", NAV_LAND: "LAND", NAV_TAKEOFF: "TAKEOFF",
    NAV_SPLINE_WAYPOINT: "SPLINE_WAYPOINT", NAV_DELAY: "DELAY", CONDITION_DELAY: "CONDITION_DELAY",
    DO_JUMP: "DO_JUMP", DO_CHANGE_SPEED: "CHANGE_SPEED",
}
#: Frames a mission item may use (MAV_FRAME 0..21 are defined by MAVLink common.xml).
KNOWN_FRAMES = frozenset(range(0, 22))
#: Speed type of DO_CHANGE_SPEED param 1: ground speed.
SPEED_TYPE_GROUND = 1.0

_mav_cmd_ids: frozenset[int] | None = None


def is_known_command(command: int) -> bool:
    """Whether ``command`` is a MAV_CMD of MAVLink's common dialect (our own table first; pymavlink's enum,
    loaded only when needed, for the rest)."""
    global _mav_cmd_ids
    if command in COMMAND_NAMES:
        return True
    if _mav_cmd_ids is None:
        from pymavlink.dialects.v20 import common

        _mav_cmd_ids = frozenset(k for k in common.enums["MAV_CMD"] if k != common.MAV_CMD_ENUM_END)
    return command in _mav_cmd_ids


def command_name(command: int) -> str:
    return COMMAND_NAMES.get(command, str(command))


@dataclass(frozen=True)
class MissionItem(MissionFields):
    """One MAVLink mission item (:class:`~ebtas_mav.vehicle.items.MissionFields`) with ``x``/``y`` the latitude and
    longitude as float64 degrees (0 for items without a position) and ``z`` the altitude [m] (AMSL in frame 0,
    above home in frame 3)."""

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    def same_as(self, other: "MissionItem") -> bool:
        """Field-wise equality that treats NaN params as equal (QGC writes unused params as NaN)."""
        a = np.array([self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z], float)
        b = np.array([other.param1, other.param2, other.param3, other.param4, other.x, other.y, other.z], float)
        ints = (self.seq, self.frame, self.command, self.current, self.autocontinue)
        return ints == (other.seq, other.frame, other.command, other.current, other.autocontinue) and bool(
            np.all((a == b) | (np.isnan(a) & np.isnan(b))))


@dataclass(frozen=True)
class ItemOptions:
    """How a timed path becomes items (see the module docstring)."""

    cruise_acceptance_m: float = 2.0
    shape_acceptance_m: float = 5.0
    end_action: str = "land"        #: "land" (NAV_LAND at the end point) or "rtl" (waypoint, then RTL)
    waypoint_kind: str = "spline"   #: "spline" (NAV_SPLINE_WAYPOINT) or "waypoint" (NAV_WAYPOINT) for the path


def renumber(items: Sequence[MissionItem]) -> list[MissionItem]:
    """Items with ``seq`` = position and ``current`` = 1 only on seq 0."""
    return [replace(it, seq=i, current=1 if i == 0 else 0) for i, it in enumerate(items)]


def build_items(path: TimedPath, home_xy: np.ndarray, altitude_m: float, origin, options: ItemOptions,
                plain: Sequence[bool] | None = None) -> list[MissionItem]:
    """The mission for one timed path (flown from ``path.xy[0]``, which is the start point over home).

    ``altitude_m`` is the flight altitude above home (``params.h_uav_m``); ``origin`` the scenario origin, whose
    ``alt_m`` is the ground altitude AMSL of home.  ``plain`` (per vertex, with the spline kind): the vertices
    written as plain NAV_WAYPOINTs all the same (:mod:`mission_export.corridor`).
    """
    xy = np.vstack([np.asarray(home_xy, float).reshape(1, 2), path.xy])
    lat, lon = horizontal_to_geodetic(xy, origin)
    home_lat, home_lon = float(lat[0]), float(lon[0])
    lat, lon = lat[1:], lon[1:]
    items: list[MissionItem] = []

    def add(frame, command, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0.0, y=0.0, z=0.0):
        items.append(MissionItem(len(items), frame, command, 1 if not items else 0, 1, float(p1), float(p2),
                                 float(p3), float(p4), float(x), float(y), float(z)))

    add(FRAME_GLOBAL, NAV_WAYPOINT, x=home_lat, y=home_lon, z=float(origin.alt_m))
    add(FRAME_GLOBAL_RELATIVE_ALT, NAV_TAKEOFF, x=home_lat, y=home_lon, z=altitude_m)
    speeds = path.speed_mps
    last_index = len(path.xy) - 1
    path_command = NAV_SPLINE_WAYPOINT if options.waypoint_kind == "spline" else NAV_WAYPOINT
    for i in range(len(path.xy)):
        if i > 0:
            is_route_node = path.node_ids[i] is not None
            radius = options.cruise_acceptance_m if is_route_node else options.shape_acceptance_m
            command = NAV_WAYPOINT if plain is not None and plain[i] else path_command
            add(FRAME_GLOBAL_RELATIVE_ALT, command, p1=path.hold_s[i], p2=radius, x=lat[i], y=lon[i],
                z=altitude_m)
        elif path.hold_s[0] > 0:  # a hold over the start point before the first leg
            add(FRAME_GLOBAL_RELATIVE_ALT, NAV_WAYPOINT, p1=path.hold_s[0], p2=options.cruise_acceptance_m,
                x=lat[0], y=lon[0], z=altitude_m)
        if i < last_index and (i == 0 or speeds[i] != speeds[i - 1]):
            add(FRAME_MISSION, DO_CHANGE_SPEED, p1=SPEED_TYPE_GROUND, p2=speeds[i], p3=-1.0)
    if options.end_action == "rtl":
        add(FRAME_MISSION, NAV_RETURN_TO_LAUNCH)
    else:  # the mission ends with a waypoint over the end point (the planned part ends there), then lands there
        add(FRAME_GLOBAL_RELATIVE_ALT, NAV_LAND, x=lat[last_index], y=lon[last_index], z=0.0)
    return items
