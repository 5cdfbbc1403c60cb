"""Mission items: what each one means, and their conversion to :class:`NavItem` (the local frame) — the one
interpreter of mission items, used by the navigation model (:mod:`ebtas_mav.vehicle.navigation`), the kinematic
timing of a mission (:func:`mission_export.timing.mission_timing`), the flight prediction of an exported or
downloaded mission (:mod:`mission_export.flown`) and the mock vehicle flying what it stores (:mod:`sitl_mock.vehicle`).

What an item means (MAVLink common.xml, as ArduCopter 4.5.6 flies it; a model adds only its own limits):

* ``DO_CHANGE_SPEED`` (178): param 2 is the new cruise speed [m/s] if it is > 0 (−1: no change) and param 1, the
  speed type, is air (0) or ground (1) speed; climb and descent speeds (2, 3) leave the cruise speed alone
  (:func:`commanded_speed`).  DO items run when the nav item before them completes.
* Waypoints (``NAV_WAYPOINT`` 16, ``NAV_SPLINE_WAYPOINT`` 82) and ``NAV_LOITER_TIME`` (19) are the legs
  (:func:`is_waypoint`); param 1 is a hold time [s] at the point (:func:`hold_time_s`), and a waypoint with one,
  or a LOITER_TIME, is a stop (:func:`is_stop`); a waypoint's param 2, if > 0, is its acceptance radius [m]
  (:func:`acceptance_radius_m`).
* ``NAV_DELAY`` (93): hold param 1 s where the vehicle is.  ``NAV_TAKEOFF`` (22): climb to its altitude.
  ``NAV_LAND`` (21): fly to its position if it has one, land.  ``NAV_RETURN_TO_LAUNCH`` (20): fly home, land.

An item has the MAVLink fields (``seq, frame, command, param1..4, z``) and a latitude/longitude; ``latlon(item)``
reads it (degrees; ``(0, 0)`` means the item has no position, e.g. ``DO_CHANGE_SPEED`` or a LAND "here").
Positions become east/north metres about ``origin`` on its ground plane (:func:`ebtas_mav.geodesy
.geodetic_to_horizontal`, as the exporter wrote them); altitudes become metres above home: ``z`` less the
origin's altitude in the AMSL frames (0, 5), ``z`` itself in the others.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

from ..geodesy import geodetic_to_horizontal
from .commands import (DO_CHANGE_SPEED, FRAME_GLOBAL, FRAME_GLOBAL_INT, NAV_DELAY, NAV_LOITER_TIME, NAV_TAKEOFF,
                       WAYPOINT_COMMANDS)

#: Frames whose altitude is above mean sea level (the others used in a mission are relative to home).
AMSL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_INT})
#: DO_CHANGE_SPEED speed types (param 1) that set the horizontal cruise speed: air and ground speed.
CRUISE_SPEED_TYPES = (0, 1)


@dataclass(frozen=True)
class MissionFields:
    """The fields of a MAVLink mission item (``MISSION_ITEM_INT``), whatever the unit of x/y: the exporter's and
    the file readers' ``mission_export.items.MissionItem`` (degrees) and the mock's stored
    ``sitl_mock.mission_service.StoredItem`` (degrees * 1e7) are these; the ground-station client uploads any."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float


@dataclass(frozen=True)
class NavItem:
    """One mission item in the local frame: east/north [m] about home, up [m] above home (``None`` where the
    item has no position, e.g. DO_CHANGE_SPEED, or a LAND "here")."""

    seq: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    east: float | None = None
    north: float | None = None
    up: float | None = None


# ------------------------------------------------------------------------------------ what an item means
# Each takes anything with the MAVLink fields ``command``, ``param1``, ``param2`` (a NavItem, a stored or an
# exported item).

def commanded_speed(item: Any) -> float | None:
    """The cruise speed [m/s] a DO_CHANGE_SPEED sets, or None (another item, no change, a climb/descent speed)."""
    if int(item.command) == DO_CHANGE_SPEED and int(item.param1) in CRUISE_SPEED_TYPES and item.param2 > 0:
        return float(item.param2)
    return None


def is_waypoint(item: Any) -> bool:
    """A leg's end: a waypoint, a spline waypoint or a LOITER_TIME."""
    return int(item.command) in WAYPOINT_COMMANDS or int(item.command) == NAV_LOITER_TIME


def hold_time_s(item: Any) -> float:
    """The time [s] held at a waypoint or LOITER_TIME, or by a NAV_DELAY (param 1, never negative); 0 otherwise."""
    if is_waypoint(item) or int(item.command) == NAV_DELAY:
        return max(0.0, float(item.param1))
    return 0.0


def is_stop(item: Any) -> bool:
    """A waypoint the vehicle stops at (a hold time, or a LOITER_TIME) rather than passing through."""
    return is_waypoint(item) and (int(item.command) == NAV_LOITER_TIME or hold_time_s(item) > 0)


def acceptance_radius_m(item: Any, default_m: float) -> float:
    """A waypoint's acceptance radius: param 2 if > 0, else ``default_m`` (the vehicle's WPNAV_RADIUS)."""
    if int(item.command) in WAYPOINT_COMMANDS and item.param2 > 0:
        return float(item.param2)
    return default_m


# ------------------------------------------------------------------------------------------- conversion


def xy_degrees(item: Any) -> tuple[float, float]:
    """Latitude/longitude of an item whose ``x``/``y`` are degrees (the exporter's and the file readers')."""
    return float(item.x), float(item.y)


def nav_items(items: Sequence[Any], origin: Any,
              latlon: Callable[[Any], tuple[float, float]] = xy_degrees) -> list[NavItem]:
    """NavItems of ``items`` about ``origin`` (anything with ``lat``, ``lon``, ``alt_m``; see the module
    docstring); a take-off keeps its altitude without a position."""
    where = [latlon(it) for it in items]
    placed = [k for k, (lat, lon) in enumerate(where) if not (lat == 0 and lon == 0)]
    xy = geodetic_to_horizontal([where[k][0] for k in placed], [where[k][1] for k in placed], origin) \
        if placed else []
    position = {k: xy[j] for j, k in enumerate(placed)}
    out = []
    for k, it in enumerate(items):
        p = position.get(k)
        up = float(it.z) - origin.alt_m if int(it.frame) in AMSL_FRAMES else float(it.z)
        out.append(NavItem(int(it.seq), int(it.command), float(it.param1), float(it.param2), float(it.param3),
                           float(it.param4), None if p is None else float(p[0]), None if p is None else float(p[1]),
                           up if (p is not None or int(it.command) == NAV_TAKEOFF) else None))
    return out
