"""What the vehicle will fly: mission items -> the navigation model's track and timing.

:func:`nav_items` turns exported or downloaded :class:`~mission_export.items.MissionItem` rows (item 0 is home)
into :class:`ebtas_mav.vehicle.navigation.NavItem` in metres about home; :func:`predict_flight` flies them with the
model of :mod:`ebtas_mav.vehicle.navigation` for a :class:`~ebtas_mav.vehicle.VehicleProfile`.
"""
from __future__ import annotations

from typing import Sequence

from ebtas_mav.scenario import Origin
from ebtas_mav.vehicle import VehicleProfile
from ebtas_mav.vehicle.items import AMSL_FRAMES, NavItem
from ebtas_mav.vehicle.items import nav_items as items_about
from ebtas_mav.vehicle.navigation import DEFAULT_FIT, Fit, FlownTrack, fly_mission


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
                   start_climb_mps: float = 0.0, fit: Fit = DEFAULT_FIT, dt: float = 0.05) -> FlownTrack:
    """The track and reach times the vehicle flies for ``items`` (item 0 home), from home at ``start_up_m``."""
    nav, _ = nav_items(items)
    return fly_mission(nav, profile or VehicleProfile(), start=(0.0, 0.0, start_up_m),
                       vertical_speed=start_climb_mps, fit=fit, dt=dt)
