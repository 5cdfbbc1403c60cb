"""The navigation model of a vehicle's autopilot, chosen by :attr:`VehicleProfile.autopilot`: ArduCopter's
(:mod:`.navigation`, fitted to ArduCopter 4.5.6 SITL) or PX4's (:mod:`.px4`, fitted to PX4 1.15.4 SITL).  Both fly
:class:`~.items.NavItem` lists the same way to the outside: a stepping navigator for the mock vehicle, and
:func:`fly` for the flight prediction behind the plan's flyable figures."""
from __future__ import annotations

import threading
from typing import Sequence

from . import navigation, px4
from .items import NavItem
from .profile import VehicleProfile

#: What the plan's flyable figures say flew them, per autopilot.
MODEL_NAMES = {"ardupilot": "ebtas_mav.vehicle.navigation (ArduCopter 4.5.6 fit)",
               "px4": "ebtas_mav.vehicle.px4 (PX4 1.15.4 fit)"}


def warm_up() -> None:
    """Load (or, on a fresh install, compile) every compiled function by flying a small mission with both
    autopilots' models: straight legs, a speed change and (ArduPilot) a spline run; the first flight of a process
    otherwise pays it (1-2 s)."""
    from .commands import DO_CHANGE_SPEED, NAV_SPLINE_WAYPOINT, NAV_TAKEOFF, NAV_WAYPOINT

    items = [NavItem(1, NAV_TAKEOFF, up=10.0), NavItem(2, NAV_WAYPOINT, east=60.0, north=0.0, up=10.0),
             NavItem(3, DO_CHANGE_SPEED, param1=1.0, param2=8.0),
             NavItem(4, NAV_WAYPOINT, east=120.0, north=40.0, up=10.0),
             NavItem(5, NAV_SPLINE_WAYPOINT, east=180.0, north=0.0, up=10.0),
             NavItem(6, NAV_SPLINE_WAYPOINT, east=240.0, north=60.0, up=10.0)]
    navigation.fly_mission(items)
    px4.fly_mission([it for it in items if it.command != NAV_SPLINE_WAYPOINT])


def warm_up_in_background() -> threading.Thread:
    """Start loading the compiled flight models (:func:`warm_up`) in a daemon thread, so that they
    are ready when the plan's missions are flown (here: a pool worker would pay numba's start, 1-2 s, more than
    the flights of a plan take).  Call it only once any process pool has forked its workers
    (:func:`ebtas_mav.executors.process_pool` forks them at once): a child forked while the thread is inside
    numba could inherit its locks held."""
    thread = threading.Thread(target=warm_up, name="ebtas-flight-model", daemon=True)
    thread.start()
    return thread


def navigator(items: Sequence[NavItem], profile: VehicleProfile, start: tuple[float, float, float],
              vertical_speed: float = 0.0, cruise_speed: float | None = None,
              home: tuple[float, float] = (0.0, 0.0)):
    """A stepping navigator of the profile's autopilot (``step(dt)`` -> the seqs reached; ``east``, ``north``,
    ``up``, ``speed``, ``climb``, ``cruise``, ``current_seq``, ``done``, ``landed``).  ``cruise_speed``: the speed
    flown before the first DO_CHANGE_SPEED (ArduPilot; PX4 starts at its own MPC_XY_CRUISE)."""
    if profile.autopilot == "px4":
        return px4.Px4Navigator(items, profile, start, vertical_speed, home=home)
    return navigation.Navigator(items, profile, start, vertical_speed=vertical_speed, cruise_speed=cruise_speed,
                                home=home)


def fly(items: Sequence[NavItem], profile: VehicleProfile, start: tuple[float, float, float] = (0.0, 0.0, 0.0),
        vertical_speed: float = 0.0, dt: float = 0.05) -> navigation.FlownTrack:
    """The whole flight of ``items`` by the profile's autopilot's model, from ``start`` to the end."""
    if profile.autopilot == "px4":
        return px4.fly_mission(items, profile, start=start, vertical_speed=vertical_speed, dt=dt)
    return navigation.fly_mission(items, profile, start=start, vertical_speed=vertical_speed, dt=dt)
