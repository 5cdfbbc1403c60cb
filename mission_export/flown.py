"""What the vehicle will fly: mission items -> the navigation model's track and timing.

:func:`nav_items` turns exported or downloaded :class:`~mission_export.items.MissionItem` rows (item 0 is home)
into :class:`ebtas_mav.vehicle.items.NavItem` in metres about home; :func:`predict_flight` flies them with the
navigation model of the autopilot of a :class:`~ebtas_mav.vehicle.VehicleProfile` (:mod:`ebtas_mav.vehicle.models`).
"""
from __future__ import annotations

from typing import Sequence

from ebtas_mav.scenario import Origin
from ebtas_mav.vehicle import VehicleProfile
from ebtas_mav.vehicle.items import AMSL_FRAMES, NavItem
from ebtas_mav.vehicle.items import nav_items as items_about
from ebtas_mav.vehicle.models import fly
from ebtas_mav.vehicle.navigation import FlownTrack


def nav_items(items: Sequence, home_index: int = 0) -> tuple[list[NavItem], Origin]:
    """NavItems (east/north about home, up above home) of every item after home, and home as an Origin.

    ``items``: objects with the MissionItem fields (``seq, frame, command, param1..4, x, y, z``; x, y in degrees).
    An item without a position (x = y = 0) gets ``east = north = None``.
    """
    if not items:
        raise ValueError("an empty mission has no items to fly")
    home = items[home_index]
    origin = Origin(float(home.x), float(home.y), float(home.z) if home.frame in AMSL_FRAMES else 0.0)
    return items_about(list(items[home_index + 1:]), origin), origin


def predict_flight(items: Sequence, profile: VehicleProfile | None = None, start_up_m: float = 0.0,
                   start_climb_mps: float = 0.0, dt: float = 0.05) -> FlownTrack:
    """The track and reach times the vehicle flies for ``items`` (item 0 home, not flown by either autopilot),
    from home at ``start_up_m``, by the navigation model of the profile's autopilot
    (:func:`ebtas_mav.vehicle.models.fly`); reach times are keyed by the items' ``seq``."""
    nav, _ = nav_items(items)
    return fly(nav, profile or VehicleProfile(), start=(0.0, 0.0, start_up_m), vertical_speed=start_climb_mps, dt=dt)
