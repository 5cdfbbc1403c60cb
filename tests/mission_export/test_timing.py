"""Time parametrisation, simplification, commanded speeds and the kinematic mission time (mission_export.timing)."""
import math

import numpy as np
import pytest

from ebtas_mav.plan import SegmentPlan, UavPlan
from ebtas_mav.scenario import Origin
from mission_export.errors import ExportError
from ebtas_mav.geodesy import horizontal_to_geodetic
from ebtas_mav.vehicle.commands import (DO_CHANGE_SPEED, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_MISSION,
                                        NAV_LAND, NAV_TAKEOFF, NAV_WAYPOINT)
from mission_export.items import MissionItem
from mission_export.timing import (SpeedOptions, command_speeds, cross_track_error_m, mission_timing, simplify_path,
                                   timed_path_from_plan)

V_MAX = 20.0


def leg(wp, durations, from_id="a", to_id="b", hover=0.0):
    wp = np.asarray(wp, float)
    du = np.asarray(durations, float)
    m = len(du)
    return SegmentPlan(from_id, to_id, 0.0, 0.0, hover, float(du.sum()), 0.0, {}, wp, du, np.zeros(m), np.zeros(m),
                       np.zeros((m, 0)), ())


def uav(*segments):
    route = (segments[0].from_id, *[s.to_id for s in segments])
    t = sum(s.hover_s + s.duration_s for s in segments)
    return UavPlan("u", route, tuple(segments), t, 0.0, {}, 0.0, 0.0, 0.0, 0.0)


def straight(a, b, n, speed):
    wp = np.linspace(a, b, n + 1)
    return wp, np.linalg.norm(np.diff(wp, axis=0), axis=1) / speed


def test_timed_path_times_and_holds_from_the_plan():
    wp1, du1 = straight([0, 0], [100, 0], 4, 10.0)
    wp2, du2 = straight([100, 0], [100, 50], 2, 5.0)
    path = timed_path_from_plan(uav(leg(wp1, du1, "sI", "p1"), leg(wp2, du2, "p1", "sF", hover=7.0)))
    assert path.node_ids == ("sI", None, None, None, "p1", None, "sF")
    assert np.allclose(path.arrival_s, [0, 2.5, 5, 7.5, 10, 10 + 7 + 5, 10 + 7 + 10])
    assert np.allclose(path.planned_arrival_s, path.arrival_s)
    assert np.allclose(path.speed_mps, [10, 10, 10, 10, 5, 5])
    assert path.hold_s[4] == 7.0


def test_zero_length_pieces_become_holds_at_that_vertex():
    wp = [[0, 0], [50, 0], [50, 0], [100, 0]]
    path = timed_path_from_plan(uav(leg(wp, [5.0, 12.0, 5.0], "sI", "sF")))
    assert len(path.xy) == 3 and path.hold_s[1] == 12.0
    assert math.isclose(path.flight_time_s, 22.0)
    wp_end_wait = [[0, 0], [50, 0], [100, 0], [100, 0]]
    path = timed_path_from_plan(uav(leg(wp_end_wait, [5.0, 5.0, 3.0], "sI", "sF")))
    assert path.node_ids[-1] == "sF" and path.hold_s[-1] == 3.0 and math.isclose(path.flight_time_s, 13.0)


def test_plan_errors_name_the_uav_and_segment():
    with pytest.raises(ExportError, match=r"UAV 'u', segment 0 \(a -> b\): piece 0 .* duration 0"):
        timed_path_from_plan(uav(leg([[0, 0], [10, 0]], [0.0])))
    with pytest.raises(ExportError, match="does not start where segment 0 ends"):
        timed_path_from_plan(uav(leg([[0, 0], [10, 0]], [1.0], "a", "b"), leg([[11, 0], [20, 0]], [1.0], "b", "c")))


def test_collinear_points_merge_and_the_times_are_kept():
    wp, du = straight([0, 0], [1000, 0], 50, 18.4)
    path = timed_path_from_plan(uav(leg(wp, du, "sI", "sF")))
    simple = simplify_path(path, 2.0)
    assert len(simple.xy) == 2
    assert math.isclose(simple.flight_time_s, 1000 / 18.4) and math.isclose(simple.speed_mps[0], 18.4)


def test_simplification_keeps_bends_larger_than_the_tolerance():
    x = np.linspace(0, 400, 41)
    wp = np.column_stack([x, 10 * np.sin(x / 400 * 2 * np.pi)])
    du = np.full(40, 1.0)
    path = timed_path_from_plan(uav(leg(wp, du, "sI", "sF")))
    for tol in (0.5, 2.0, 5.0):
        simple = simplify_path(path, tol)
        assert 2 < len(simple.xy) < len(wp)
        assert cross_track_error_m(path, simple) <= tol + 1e-9
        # kept vertices are original vertices, reached at their original times
        idx = [int(np.nonzero((wp == v).all(axis=1))[0][0]) for v in simple.xy]
        assert np.allclose(simple.arrival_s, np.array(idx, float))


def test_constant_speed_gives_one_change_and_exact_time():
    wp = np.column_stack([np.linspace(0, 600, 31), 30 * np.sin(np.linspace(0, np.pi, 31))])
    du = np.linalg.norm(np.diff(wp, axis=0), axis=1) / 18.4
    path = simplify_path(timed_path_from_plan(uav(leg(wp, du, "sI", "sF"))), 0.5)
    flown = command_speeds(path, V_MAX)
    # one speed; chords are shorter than the arcs they replace, flown in the same time: a little slower
    assert len(np.unique(flown.speed_mps)) == 1 and 18.4 * 0.995 < flown.speed_mps[0] <= 18.4
    assert math.isclose(flown.flight_time_s, du.sum(), rel_tol=1e-12)


def test_small_speed_jitter_is_absorbed_large_steps_are_kept():
    rng = np.random.default_rng(0)
    wp, _ = straight([0, 0], [0, 0], 1, 1.0)
    x = np.linspace(0, 800, 41)
    wp = np.column_stack([x, 15 * np.sin(x / 50.0)])  # every vertex kept at tolerance 0.1
    lengths = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    jitter = 15 + rng.uniform(-0.2, 0.2, 40)
    flown = command_speeds(simplify_path(timed_path_from_plan(uav(leg(wp, lengths / jitter, "sI", "sF"))), 0.1),
                           V_MAX)
    assert len(np.unique(flown.speed_mps)) == 1
    assert math.isclose(flown.flight_time_s, (lengths / jitter).sum(), rel_tol=1e-12)
    steps = np.where(np.arange(40) < 20, 16.0, 9.0)
    flown = command_speeds(simplify_path(timed_path_from_plan(uav(leg(wp, lengths / steps, "sI", "sF"))), 0.1),
                           V_MAX)
    assert np.allclose(np.unique(flown.speed_mps), [9.0, 16.0])


def test_merging_across_a_cruise_point_respects_the_leg_time_tolerance():
    """Leg 1 at 10.0 m/s, leg 2 at 10.3 m/s: within the 0.5 m/s threshold, and one shared speed keeps both legs
    within 2 % (1.5 %), so no second change.  With a 1 % tolerance the legs keep their own speeds."""
    wp1, du1 = straight([0, 0], [500, 0], 5, 10.0)
    wp2, du2 = straight([500, 0], [1000, 0], 5, 10.3)
    path = simplify_path(timed_path_from_plan(uav(leg(wp1, du1, "sI", "p"), leg(wp2, du2, "p", "sF"))), 2.0)
    flown = command_speeds(path, V_MAX)
    assert len(np.unique(flown.speed_mps)) == 1
    assert np.all(np.abs(flown.leg_times_s() / path.leg_times_s() - 1) <= 0.02)
    flown = command_speeds(path, V_MAX, SpeedOptions(leg_time_tolerance=0.01))
    assert np.allclose(flown.speed_mps, [10.0, 10.3])


def test_slow_stretch_becomes_a_whole_second_hold_with_the_same_time():
    wp = [[0, 0], [100, 0], [103, 0], [200, 0]]
    du = [10.0, 30.0, 10.0]  # 0.1 m/s on the middle piece (offloading)
    path = simplify_path(timed_path_from_plan(uav(leg(wp, du, "sI", "sF"))), 0.5, speed_threshold_mps=0.5)
    assert len(path.xy) == 4  # collinear, but the slow-down is a speed breakpoint
    flown = command_speeds(path, V_MAX, SpeedOptions(min_speed_mps=1.0))
    assert flown.hold_s[1] == 27.0          # ceil(30 - 3 / 1) whole seconds
    assert math.isclose(flown.speed_mps[1], 1.0)
    assert math.isclose(flown.flight_time_s, 50.0, rel_tol=1e-12)
    assert np.all(flown.speed_mps > 0) and np.all(flown.speed_mps <= V_MAX)


def test_fractional_cruise_holds_are_rounded_up():
    wp1, du1 = straight([0, 0], [100, 0], 2, 10.0)
    wp2, du2 = straight([100, 0], [200, 0], 2, 10.0)
    path = simplify_path(timed_path_from_plan(uav(leg(wp1, du1, "sI", "p"), leg(wp2, du2, "p", "sF", hover=2.3))),
                         1.0)
    assert command_speeds(path, V_MAX).hold_s[1] == 3.0
    assert command_speeds(path, V_MAX, SpeedOptions(whole_second_holds=False)).hold_s[1] == 2.3


# ------------------------------------------------------------------------------------------ kinematic time
def items_from_enu(origin, legs, speed_changes, holds, alt=50.0):
    """A hand-built mission: takeoff at (0, 0), waypoints at ``legs`` east/north, speed changes before the
    waypoint with that index, land at the last position."""
    lat, lon = horizontal_to_geodetic(np.array([[0.0, 0.0], *legs]), origin)
    items = [MissionItem(0, FRAME_GLOBAL, NAV_WAYPOINT, 1, 1, 0, 0, 0, 0, lat[0], lon[0], origin.alt_m),
             MissionItem(1, FRAME_GLOBAL_RELATIVE_ALT, NAV_TAKEOFF, 0, 1, 0, 0, 0, 0, lat[0], lon[0], alt)]
    for k in range(len(legs)):
        if k in speed_changes:
            items.append(MissionItem(len(items), FRAME_MISSION, DO_CHANGE_SPEED, 0, 1, 1, speed_changes[k], -1, 0,
                                     0, 0, 0))
        command = NAV_LAND if k == len(legs) - 1 else NAV_WAYPOINT
        items.append(MissionItem(len(items), FRAME_GLOBAL_RELATIVE_ALT, command, 0, 1, holds.get(k, 0.0), 2, 0, 0,
                                 lat[k + 1], lon[k + 1], 0 if command == NAV_LAND else alt))
    return items


def test_mission_timing_of_a_hand_built_square():
    origin = Origin(-33.9, 151.2, 20.0)
    square = [[100, 0], [100, 100], [0, 100], [0, 0]]
    items = items_from_enu(origin, square, {0: 10.0, 2: 5.0}, {1: 5.0})
    timing = mission_timing(items)
    # 100 m at 10 + hold 5 + 100 m at 10 + 100 m at 5 + 100 m at 5
    assert math.isclose(timing.flight_time_s, 10 + 10 + 5 + 20 + 20, rel_tol=1e-6)
    assert math.isclose(timing.length_m, 400, rel_tol=1e-6)
    assert timing.speed_profile == ((2, 10.0), (5, 5.0))
    assert not timing.default_speed_used
    no_speed = items_from_enu(origin, square, {}, {})
    t = mission_timing(no_speed, default_speed_mps=8.0)
    assert t.default_speed_used and math.isclose(t.flight_time_s, 400 / 8.0, rel_tol=1e-6)
