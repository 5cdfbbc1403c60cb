"""Mission items -> the navigation model's :class:`~ebtas_mav.vehicle.navigation.NavItem`: the one conversion, used
by the flight prediction of an exported or downloaded mission (:mod:`mission_export.flown`) and by the mock
vehicle flying what it stores (:mod:`sitl_mock.vehicle`).

An item has the MAVLink fields (``seq, frame, command, param1..4, z``) and a latitude/longitude; ``latlon(item)``
reads it (degrees; ``(0, 0)`` means the item has no position, e.g. ``DO_CHANGE_SPEED`` or a LAND "here").
Positions become east/north metres about ``origin`` on its ground plane (:func:`ebtas_mav.geodesy
.geodetic_to_horizontal`, as the exporter wrote them); altitudes become metres above home: ``z`` less the
origin's altitude in the AMSL frames (0, 5), ``z`` itself in the others.
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

from ..geodesy import geodetic_to_horizontal
from .commands import FRAME_GLOBAL, FRAME_GLOBAL_INT, NAV_TAKEOFF
from .navigation import NavItem

#: Frames whose altitude is above mean sea level (the others used in a mission are relative to home).
AMSL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_INT})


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
