"""What a mission item means is decided once (ebtas_mav.vehicle.items) and the kinematic timing, the navigation
model and the mock's point-mass executive (tests/sitl_mock/test_autopilot.py) all fly by it: a DO_CHANGE_SPEED of
the climb-speed type leaves the cruise speed alone, a waypoint's param 1 is a hold, its param 2 an acceptance
radius."""
import numpy as np
import pytest

from ebtas_mav.geodesy import horizontal_to_geodetic
from ebtas_mav.scenario import Origin
from ebtas_mav.vehicle import VehicleProfile
from ebtas_mav.vehicle.commands import (DO_CHANGE_SPEED, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_MISSION, NAV_DELAY, NAV_LAND,
                                        NAV_LOITER_TIME, NAV_SPLINE_WAYPOINT, NAV_TAKEOFF, NAV_WAYPOINT)
from ebtas_mav.vehicle.items import (NavItem, acceptance_radius_m, commanded_speed, hold_time_s, is_stop,
                                     is_waypoint)
from ebtas_mav.vehicle.navigation import fly_mission
from mission_export.items import MissionItem
from mission_export.timing import mission_timing

ORIGIN = Origin(47.397742, 8.545594, 488.0)


def test_each_item_means_what_mavlink_says():
    speed = lambda p1, p2: NavItem(0, DO_CHANGE_SPEED, p1, p2)  # noqa: E731
    assert commanded_speed(speed(1, 12.0)) == 12.0 and commanded_speed(speed(0, 7.5)) == 7.5
    assert commanded_speed(speed(2, 3.0)) is None and commanded_speed(speed(3, 3.0)) is None  # climb, descent
    assert commanded_speed(speed(1, -1.0)) is None                                          # -1: no change
    assert commanded_speed(NavItem(0, NAV_WAYPOINT, 0, 12.0)) is None
    wp = NavItem(0, NAV_WAYPOINT, 4.0, 3.0)
    assert hold_time_s(wp) == 4.0 and is_stop(wp) and acceptance_radius_m(wp, 2.0) == 3.0
    spline = NavItem(0, NAV_SPLINE_WAYPOINT, 0.0, 0.0)
    assert hold_time_s(spline) == 0.0 and not is_stop(spline) and acceptance_radius_m(spline, 2.0) == 2.0
    assert is_stop(NavItem(0, NAV_LOITER_TIME, 0.0)) and is_waypoint(NavItem(0, NAV_LOITER_TIME))
    assert hold_time_s(NavItem(0, NAV_DELAY, 6.0)) == 6.0 and hold_time_s(NavItem(0, NAV_DELAY, -1.0)) == 0.0
    assert hold_time_s(NavItem(0, NAV_LAND, 6.0)) == 0.0 and not is_waypoint(NavItem(0, NAV_LAND))


def _mission(east_m):
    """home, take-off, 8 m/s ground speed, A (hold 5 s), a climb-speed change to 3 m/s, B, land at B."""
    lat, lon = horizontal_to_geodetic(np.column_stack([east_m, np.zeros(len(east_m))]), ORIGIN)
    rows = [(FRAME_GLOBAL, NAV_WAYPOINT, (0, 0), ORIGIN.lat, ORIGIN.lon, ORIGIN.alt_m),
            (FRAME_GLOBAL_RELATIVE_ALT, NAV_TAKEOFF, (0, 0), 0.0, 0.0, 30.0),
            (FRAME_MISSION, DO_CHANGE_SPEED, (1, 8.0), 0.0, 0.0, 0.0),
            (FRAME_GLOBAL_RELATIVE_ALT, NAV_WAYPOINT, (5.0, 0), lat[0], lon[0], 30.0),
            (FRAME_MISSION, DO_CHANGE_SPEED, (2, 3.0), 0.0, 0.0, 0.0),
            (FRAME_GLOBAL_RELATIVE_ALT, NAV_WAYPOINT, (0, 0), lat[1], lon[1], 30.0),
            (FRAME_GLOBAL_RELATIVE_ALT, NAV_LAND, (0, 0), lat[1], lon[1], 0.0)]
    return [MissionItem(k, frame, cmd, 0, 1, p[0], p[1], 0, 0, x, y, z) for k, (frame, cmd, p, x, y, z) in
            enumerate(rows)]


def test_the_timing_and_the_navigation_model_both_ignore_a_climb_speed_change():
    items = _mission([400.0, 1200.0])
    timing = mission_timing(items)
    assert timing.speed_profile == ((2, 8.0),)
    assert timing.flight_time_s == pytest.approx(400 / 8 + 5 + 800 / 8, rel=1e-6)

    from mission_export.flown import nav_items
    nav, _ = nav_items(items)
    track = fly_mission(nav, VehicleProfile(), start=(0.0, 0.0, 30.0))
    second_leg = (track.east > 700) & (track.east < 900)
    assert np.all(np.abs(track.speed[second_leg] - 8.0) < 0.05)     # still the 8 m/s of the first change
    stopped = track.t[np.abs(track.east - 400.0) < 0.01]
    assert stopped.max() - stopped.min() >= 5.0 - 0.1               # the 5 s hold at A
