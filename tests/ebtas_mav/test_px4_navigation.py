"""The PX4 navigation model (ebtas_mav.vehicle.px4): its fit to every flight recorded on PX4 1.15.4 SITL, and the
behaviour the recordings show (top speed, corners, take-off, speed changes, holds)."""
import math
from pathlib import Path

import numpy as np
import pytest

from ebtas_mav.vehicle.commands import DO_CHANGE_SPEED, NAV_LAND, NAV_SPLINE_WAYPOINT, NAV_TAKEOFF, NAV_WAYPOINT
from ebtas_mav.vehicle.navigation import NavItem
from ebtas_mav.vehicle.px4 import (DEFAULT_PX4_FIT, PX4_CAPABLE, PX4_DEFAULT, Px4MissionError, Px4Navigator,
                                   Px4Parameters, corner_speed, fly_mission)

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "px4-sitl"
UP = 100.0


def _mission(points, speed=None, hold=None, land=True, speeds_after=None):
    """PX4 numbering: take-off (seq 0), DO_CHANGE_SPEED, the waypoints, a landing on the last one."""
    items = [NavItem(0, NAV_TAKEOFF, up=UP)]
    if speed is not None:
        items.append(NavItem(len(items), DO_CHANGE_SPEED, 1, speed, -1))
    for k, (e, n) in enumerate(points):
        items.append(NavItem(len(items), NAV_WAYPOINT, (hold or {}).get(k, 0.0), 0, 0, 0, e, n, UP))
        if speeds_after and k in speeds_after:
            items.append(NavItem(len(items), DO_CHANGE_SPEED, 1, speeds_after[k], -1))
    if land:
        e, n = points[-1]
        items.append(NavItem(len(items), NAV_LAND, east=e, north=n, up=0.0))
    return items


def _corner(turn_deg, leg=400.0):
    a = math.radians(turn_deg)
    return [(leg, 0.0), (leg + leg * math.cos(a), leg * math.sin(a))]


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"no PX4 recordings at {SHARED}")
def test_px4_reach_times_match_every_recorded_flight_within_3_percent():
    from mission_export.recorded_flights import compare, load_px4_flights, model_px4_flight

    flights = load_px4_flights(SHARED)
    assert len(flights) == 42 and {f.profile for f in flights} == {"default", "capable"}
    rows = [compare(f, model_px4_flight(f).reached) for f in flights]
    assert all(r["n"] == len(f.reached) for r, f in zip(rows, flights))
    bad = [(r["flight"], round(r["worst_pct"], 2)) for r in rows if not abs(r["worst_pct"]) <= 3.0]
    assert not bad


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"no PX4 recordings at {SHARED}")
def test_px4_parameters_read_from_a_recording_are_the_recorded_profiles():
    import json

    for f in json.loads((SHARED / "flights.json").read_text()):
        params = Px4Parameters.from_params(f["params"])
        assert params == (PX4_DEFAULT if f["profile"] == "default" else PX4_CAPABLE)
        assert params.to_params() == {k: v for k, v in f["params"].items()}


def test_a_vehicle_profile_is_read_through_its_px4_parameter_names():
    from ebtas_mav.vehicle import VehicleProfile

    profile = VehicleProfile(autopilot="px4", wpnav_speed_cms=1500.0, angle_max_cdeg=4000.0, wpnav_accel_cmss=200.0)
    params = Px4Parameters.from_profile(profile)
    assert (params.mpc_xy_vel_max, params.mpc_xy_cruise, params.mpc_tiltmax_air, params.mpc_acc_hor) == (
        15.0, 15.0, 40.0, 2.0)
    assert params.mpc_z_v_auto_up == profile.climb_mps and params.mpc_land_speed == profile.land_mps
    items = _mission([(500.0, 0.0)], speed=8.0)
    assert fly_mission(items, profile).reached == fly_mission(items, params).reached


def test_take_off_from_the_ground_to_100_m_lasts_as_long_as_recorded():
    track = fly_mission(_mission([(400.0, 0.0)], speed=10.0), PX4_DEFAULT)
    assert 45.5 <= track.reached[0] <= 50.0
    assert track.up[0] < 0.5 and track.up[track.t <= track.reached[0]].max() == pytest.approx(UP, abs=1.0)
    moving = track.t[np.hypot(track.east, track.north) > 0.01]
    assert moving.min() >= track.reached[0]                   # horizontal motion only after the take-off


def test_top_speed_is_capped_by_mpc_xy_vel_max_and_the_tilt_limit():
    items = _mission([(2000.0, 0.0)], speed=18.0)
    default = fly_mission(items, PX4_DEFAULT).speed.max()
    capable = fly_mission(items, PX4_CAPABLE).speed.max()
    # recorded: held 9.6-9.8 m/s (peaks 10.1-10.4) at 45 deg whatever the mission commands, below MPC_XY_VEL_MAX;
    # 16.4-16.5 m/s (peaks 16.8-17.0) of 18 at 60 deg with MPC_XY_VEL_MAX 20
    assert 9.4 <= default <= 10.0 < PX4_DEFAULT.mpc_xy_vel_max
    assert 16.0 <= capable <= 17.0
    slow = Px4Parameters(mpc_xy_vel_max=8.0, mpc_tiltmax_air=60.0)
    assert fly_mission(items, slow).speed.max() == pytest.approx(8.0, abs=0.02)
    assert fly_mission(_mission([(2000.0, 0.0)], speed=6.0), PX4_CAPABLE).speed.max() < 6.01


#: px4-sitl/README.md: the lowest speed within 40 m of the corner of two 400 m legs, 8 m/s, default parameters
RECORDED_CORNER_MINIMA = {20.0: 4.39, 45.0: 2.40, 90.0: 1.74, 135.0: 0.98}


@pytest.mark.parametrize("params,speed", [(PX4_DEFAULT, 8.0), (PX4_CAPABLE, 15.0)], ids=["default-8", "capable-15"])
def test_corner_minimum_speed_falls_with_the_turn_angle_and_the_corner_is_passed_within_1_m(params, speed):
    mins = []
    for turn in RECORDED_CORNER_MINIMA:
        track = fly_mission(_mission(_corner(turn), speed=speed), params)
        near = np.hypot(track.east - 400.0, track.north) < 40.0
        mins.append(track.speed[near].min())
        assert np.hypot(track.east - 400.0, track.north).min() < 1.0
        assert 2 in track.reached and 3 in track.reached
    assert all(a > b for a, b in zip(mins, mins[1:])), mins
    if speed <= 10.0:  # the recorded minima of a vehicle that does not overshoot the turn
        assert mins == pytest.approx(list(RECORDED_CORNER_MINIMA.values()), abs=0.3)
    assert [corner_speed(math.radians(d)) for d in (20, 45, 90, 135)] == sorted(
        [corner_speed(math.radians(d)) for d in (20, 45, 90, 135)], reverse=True)


def test_a_speed_change_after_a_waypoint_takes_effect_when_it_is_reached():
    items = _mission([(800.0, 0.0), (1400.0, 0.0)], speed=15.0, speeds_after={0: 5.0})
    track = fly_mission(items, PX4_CAPABLE)
    at_wp = np.interp(track.reached[2], track.t, track.speed)
    assert at_wp > 13.0                                   # reached at the old speed
    late = track.speed[(track.east > 1000.0) & (track.east < 1300.0)]
    assert late.max() == pytest.approx(DEFAULT_PX4_FIT.speed_factor * 5.0, abs=0.05)


def test_a_hold_is_reported_when_it_is_over_and_the_vehicle_stays_put_meanwhile():
    items = _mission([(300.0, 0.0), (600.0, 0.0)], speed=10.0, hold={0: 5.0})
    track = fly_mission(items, PX4_DEFAULT)
    near = track.t[np.abs(track.east - 300.0) <= PX4_DEFAULT.nav_acc_rad]
    arrived = near.min()
    assert track.reached[2] == pytest.approx(arrived + 5.0, abs=0.15)
    still = (track.t > arrived + 3.0) & (track.t < track.reached[2])
    assert np.all(track.speed[still] < 1e-9)


def test_the_landing_ends_on_the_ground_after_the_last_waypoint():
    track = fly_mission(_mission([(300.0, 0.0)], speed=10.0), PX4_DEFAULT)
    assert track.landed_s is not None and track.up[-1] == 0.0
    assert track.landed_s > track.reached[2] + (UP - 10.0) / PX4_DEFAULT.mpc_z_v_auto_dn


def test_spline_waypoints_are_refused_as_px4_refuses_them():
    items = _mission([(300.0, 0.0)]) + [NavItem(9, NAV_SPLINE_WAYPOINT, east=10.0, north=0.0, up=UP)]
    with pytest.raises(Px4MissionError):
        fly_mission(items, PX4_DEFAULT)


def _fly_by_steps(items, params, dt=0.05, every=2):
    """The reference: fly_mission's loop written with nothing but Px4Navigator.step (the per-tick path)."""
    nav = Px4Navigator(items, params)
    rows, reached, n = [], {}, 0
    while not nav.done and nav.time < 36_000.0:
        for seq in nav.step(dt):
            reached.setdefault(seq, nav.time)
        n += 1
        if n % every == 0 or nav.done:
            rows.append((nav.time, nav.east, nav.north, nav.up, nav.speed, nav.climb))
    return np.array(rows), reached, (nav.time if nav.landed else None)


@pytest.mark.parametrize("params", [PX4_DEFAULT, PX4_CAPABLE], ids=["default", "capable"])
def test_fly_mission_is_the_per_tick_navigator(params):
    zig = [(60.0 * k, 30.0 * (k % 2)) for k in range(1, 8)]
    items = _mission(zig, speed=12.0, hold={3: 2.0}, speeds_after={1: 6.0})
    track = fly_mission(items, params)
    rows, reached, landed = _fly_by_steps(items, params)
    flown = np.column_stack([track.t, track.east, track.north, track.up, track.speed, track.climb])
    assert np.array_equal(flown, rows)
    assert track.reached == reached and track.landed_s == landed
    assert sorted(reached) == [it.seq for it in items if it.command != DO_CHANGE_SPEED]


def test_fly_mission_flies_exported_px4_plans_exactly_as_the_per_tick_navigator():
    """The compiled run (``run_kernel.fly_px4_run``) on what the exporter writes for PX4: many speed changes,
    corners of every angle, a hold at each point, a landing."""
    from dataclasses import replace

    from ebtas_mav.handmade import synthetic_plan
    from ebtas_mav.vehicle import VehicleProfile
    from mission_export.export import ExportOptions, build_missions
    from mission_export.flown import nav_items, predict_flight

    base = synthetic_plan(5, points=6, uavs=2, waits=True)
    px4 = VehicleProfile.for_autopilot("px4")
    plan = replace(base, scenario=replace(base.scenario, vehicle=px4))
    for mission in build_missions(plan, ExportOptions().for_autopilot("px4")).values():
        nav, _ = nav_items(mission.items)
        track = predict_flight(mission.items, px4)
        rows, reached, landed = _fly_by_steps(nav, px4)
        flown = np.column_stack([track.t, track.east, track.north, track.up, track.speed, track.climb])
        assert flown.shape == rows.shape and np.array_equal(flown, rows)
        assert track.reached == reached and track.landed_s == landed
